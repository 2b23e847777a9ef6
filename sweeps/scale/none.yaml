# No range scaling. Swept as `+sweeps/scale@preprocess=none` (Hydra's choice() cannot hold a bare null).
scale: null
