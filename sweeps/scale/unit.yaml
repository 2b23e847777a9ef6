# Inputs scaled to [0, 1] (the sigmoid's range). Swept as `+sweeps/scale@preprocess=unit`.
scale: [0, 1]
