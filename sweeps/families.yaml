# @package _global_
# The model families side by side on both sessions (docs/beyond_paper.md): the paper's RBFN and ANN, kernel
# ridge, the Gaussian process and scipy's RBFInterpolator, each with its own hyper-parameter fitting, on the
# embedded session (33 FACS poses, 9 test frames) and the rig session (40 training frames, 80 test frames).
# Every job also measures every frame of the performance (metrics.json "every_frame"). 5 x 2 = 10 jobs.
#   retarget-lab -m +sweeps=families
#   retarget-lab-compare multirun/families --out compare
defaults:
  - override /hydra/sweeper: retarget_optuna

hydra:
  mode: MULTIRUN               # a sweep even without -m
  sweep:
    dir: multirun/families
  sweeper:
    study_name: families
    n_trials: 10
    sampler:
      type: grid
    params:
      model: choice(rbfn, ann, krr, gp, rbfi)
      data: choice(embedded, rig)
