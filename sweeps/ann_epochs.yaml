# @package _global_
# The epoch refinement (paper section 5.3, figure 12): the networks the search selected -- upper 10-10,
# eyes 15-10, lower 25 (model.region_hidden, conf/model/ann.yaml) -- retrained from 5000 epochs down in blocks
# of 500; each region on its own, 85 % variance, whitened, [0, 1], sigmoid, the paper's preset (PyBrain's
# per-sample backprop, conf/model/ann.yaml): 3 x 10 = 30 jobs. The paper found 1500 epochs. Other topologies: override model.region_hidden, e.g. model.region_hidden.upper=[15,10].
#   retarget-lab -m +sweeps=ann_epochs
#   retarget-lab-report multirun/ann_epochs
defaults:
  - override /hydra/sweeper: retarget_optuna
  - override /model: ann

model:
  hidden: null                 # one topology per region: model.region_hidden
  activation: sigmoid
preprocess:
  pca_variance: 0.85
  whiten: true
  scale: [0, 1]
trial:
  report_every: 250            # Optuna's copy of each val curve; curves.csv has every epoch
  workers: 2                   # two threads train the buckets side by side (~1.3x on 2 cores; same results)

hydra:
  mode: MULTIRUN               # a sweep even without -m
  sweep:
    dir: multirun/ann_epochs
  sweeper:
    study_name: ann_epochs
    n_trials: 30
    population: true           # all 30 networks as one population in one job
    n_jobs: 30
    sampler:
      type: grid
    params:
      region: choice(upper, eyes, lower)
      model.epochs: range(500, 5001, 500)      # 500, 1000, ..., 5000
