# @package _global_
# The preprocessing study, RBFN half (paper section 5.1, figures 5 and 7): the multiquadric RBFN with and
# without regions, whitening on/off, inputs scaled to [0, 1], [-1, 1] or not at all, PCA to 80/85/90/95 %
# variance: a grid of 2 x 2 x 3 x 4 = 48 jobs. The shape parameter is searched per job (selected on val).
#   retarget-lab -m +sweeps=preprocessing_rbfn
#   retarget-lab-report multirun/preprocessing_rbfn
# Re-running the command resumes the study: the sweep dir and the study name are fixed.
defaults:
  - override /hydra/sweeper: retarget_optuna
  - override /model: rbfn

model:
  kernel: multiquadric

hydra:
  mode: MULTIRUN               # a sweep even without -m
  sweep:
    dir: multirun/preprocessing_rbfn
  sweeper:
    study_name: preprocessing_rbfn
    n_trials: 48                 # the whole grid
    sampler:
      type: grid
    params:
      preprocess.regions: choice(true, false)
      preprocess.whiten: choice(true, false)
      # sweeps/scale/{unit,symmetric,none}.yaml: [0, 1], [-1, 1], null (a choice() cannot hold a bare null)
      +sweeps/scale@preprocess: choice(unit, symmetric, none)
      preprocess.pca_variance: range(0.80, 1.0, 0.05)   # exactly 0.8, 0.85, 0.9, 0.95
