# @package _global_
# What the paper could not afford: a TPE search over the ANN of one region -- topology (30 networks shrinking
# from (25, 25)), activation, learning rate (log scale), trainer (PyBrain's per-sample backprop or full batch),
# initialisation and epoch count -- with the median
# pruner stopping hopeless trials early (each job reports its val MSE every trial.report_every epochs).
# 100 trials per region; one study per region:
#   retarget-lab -m +sweeps=ann_tpe region=upper      # and region=eyes, region=lower
#   retarget-lab-report multirun/ann_tpe_upper
defaults:
  - override /hydra/sweeper: retarget_optuna
  - override /model: ann

region: upper
model:
  hidden: huang
preprocess:
  scale: [0, 1]
trial:
  report_every: 50             # the pruner's granularity, in epochs: each report is a database write

hydra:
  mode: MULTIRUN               # a sweep even without -m
  sweep:
    dir: multirun/ann_tpe_${region}
  sweeper:
    study_name: ann_tpe_${region}
    n_trials: 100
    max_failure_rate: 0.8      # a large learning rate can diverge (a FAIL trial); the search goes on
    sampler:
      type: tpe
      n_startup_trials: 10
    pruner:
      type: median
      n_startup_trials: 5      # trials that finish before any is pruned
      n_warmup_steps: 200      # epochs of each trial that are never pruned
    params:
      # generated with retarget_lab.models.topology.shrink_topologies((25, 25)) (tests/sweeps/test_sweeps.py checks it)
      model.hidden: choice([25,25], [25,20], [25,15], [25,10], [25,5], [20,25], [20,20], [20,15], [20,10], [20,5], [15,25], [15,20], [15,15], [15,10], [15,5], [10,25], [10,20], [10,15], [10,10], [10,5], [5,25], [5,20], [5,15], [5,10], [5,5], [25], [20], [15], [10], [5])
      model.activation: choice(sigmoid, tanh)
      model.learning_rate: tag(log, interval(1e-3, 1))
      model.trainer: choice(online, batch)   # plain SGD either way (online is PyBrain's: SGD only)
      model.init: choice(pybrain, uniform)
      model.epochs: range(500, 5001, 500)
