# The one-euro filter (Casiez et al., CHI 2012) over each take's frames, at the take's rate, then clip to [0, 1].
name: one_euro
min_cutoff: 1.0  # Hz: the cutoff when the weight is still (lower: less jitter, more lag)
beta: 0.0        # how fast the cutoff rises with the weight's speed (higher: less lag on fast moves)
d_cutoff: 1.0    # Hz: the cutoff of the speed estimate
