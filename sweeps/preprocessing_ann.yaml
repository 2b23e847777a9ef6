# @package _global_
# The preprocessing study, ANN half (paper section 5.1, figures 6-9): the ANN with Huang's two-layer topology
# for each region's size (model.hidden=huang), sigmoid, the paper's preset (PyBrain's per-sample backprop,
# learning rate 0.01, N(0, 1) weights: conf/model/ann.yaml), full per-epoch curves; with and
# without regions, whitening on/off, inputs scaled to [0, 1], [-1, 1] or not at all, PCA to 80/85/90/95 %
# variance: a grid of 2 x 2 x 3 x 4 = 48 jobs of 3000 epochs (the paper looked at 1000-1500).
#   retarget-lab -m +sweeps=preprocessing_ann
#   retarget-lab-report multirun/preprocessing_ann
defaults:
  - override /hydra/sweeper: retarget_optuna
  - override /model: ann

model:
  hidden: huang
  activation: sigmoid
  epochs: 3000
trial:
  report_every: 250            # Optuna's copy of each val curve; curves.csv has every epoch
  workers: 2                   # two threads train the buckets side by side (~1.3x on 2 cores; same results)

hydra:
  mode: MULTIRUN               # a sweep even without -m
  sweep:
    dir: multirun/preprocessing_ann
  sweeper:
    study_name: preprocessing_ann
    n_trials: 48
    population: true           # one population job per scale choice (a config group: composed by Hydra)
    n_jobs: 48
    sampler:
      type: grid
    params:
      preprocess.regions: choice(true, false)
      preprocess.whiten: choice(true, false)
      +sweeps/scale@preprocess: choice(unit, symmetric, none)
      preprocess.pca_variance: range(0.80, 1.0, 0.05)
