# Inputs scaled to [-1, 1] (the tanh's range). Swept as `+sweeps/scale@preprocess=symmetric`.
scale: [-1, 1]
