# @package _global_
# How the paper's ANN was trained, varied one choice at a time: trainer (PyBrain's per-sample backprop, or one
# full-batch step per epoch on the summed loss) x initialisation (PyBrain's N(0, 1), or torch's U(+-1/sqrt(fan_in)))
# x activation with the scale the paper paired it with (sigmoid on [0, 1], tanh on [-1, 1]), for each region
# with Huang's topology, 85 % variance, whitened, 1500 epochs, learning rate 0.01: 3 x 2 x 2 x 2 = 24 jobs, one
# population. docs/ann_training.md has what it shows.
#   retarget-lab -m +sweeps=ann_trainers
#   retarget-lab-report multirun/ann_trainers
defaults:
  - override /hydra/sweeper: retarget_optuna
  - override /model: ann

# The activation and its input scale together: `pairing` is swept below, the two keys follow it.
pairing: {activation: sigmoid, scale: [0, 1]}
model:
  hidden: huang
  activation: ${pairing.activation}
  epochs: 1500
preprocess:
  pca_variance: 0.85
  whiten: true
  scale: ${pairing.scale}
trial:
  report_every: 250
  workers: 2

hydra:
  mode: MULTIRUN               # a sweep even without -m
  sweep:
    dir: multirun/ann_trainers
  sweeper:
    study_name: ann_trainers
    n_trials: 24
    population: true
    n_jobs: 24
    sampler:
      type: grid
    params:
      region: choice(upper, eyes, lower)
      model.trainer: choice(online, batch)
      model.init: choice(pybrain, uniform)
      pairing: 'choice({activation: sigmoid, scale: [0,1]}, {activation: tanh, scale: [-1,1]})'
