# @package _global_
# Data efficiency (docs/beyond_paper.md): how many labelled training poses does each model family need, and
# does choosing them (greedy farthest-pose-first in marker space, no labels looked at) beat choosing at random?
# Every model family x 8, 12, 16, 24, 33 of the 33 FACS poses x random and farthest selection x 4 seeds
# (random: 4 draws; farthest: 4 greedy starts, seed 0 = the pose nearest the mean) = 5 x 5 x 2 x 4 = 200 jobs.
# Every job also reports the every-frame MSE and smoothness on the six clips (metrics.json "every_frame").
#   retarget-lab -m +sweeps=data_efficiency
#   retarget-lab-compare multirun/data_efficiency --out compare   # tables + MSE-vs-poses figure
# One family only: add model=krr and hydra.sweeper.params.model=krr (and a smaller n_trials).
defaults:
  - override /hydra/sweeper: retarget_optuna

hydra:
  mode: MULTIRUN               # a sweep even without -m
  sweep:
    dir: multirun/data_efficiency
  sweeper:
    study_name: data_efficiency
    n_trials: 200
    sampler:
      type: grid
    params:
      model: choice(rbfn, krr, gp, rbfi, ann)
      poses.n: choice(8, 12, 16, 24, 33)
      poses.selection: choice(random, farthest)
      poses.seed: choice(0, 1, 2, 3)
