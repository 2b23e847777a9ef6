# @package _global_
# Data efficiency on the rig session (docs/beyond_paper.md): its 40 training frames (farthest apart in weight
# space, from the take's train blocks) cut to 8, 12, 16, 24 or all 40, chosen at random or greedy
# farthest-pose-first in marker space, 2 seeds each; every model family: 5 x 5 x 2 x 2 = 100 jobs. The
# every-frame metrics cover the take's val and test blocks.
#   retarget-lab -m +sweeps=data_efficiency_rig
#   retarget-lab-compare multirun/data_efficiency_rig --out compare
defaults:
  - override /hydra/sweeper: retarget_optuna
  - override /data: rig

hydra:
  mode: MULTIRUN               # a sweep even without -m
  sweep:
    dir: multirun/data_efficiency_rig
  sweeper:
    study_name: data_efficiency_rig
    n_trials: 100
    sampler:
      type: grid
    params:
      model: choice(rbfn, krr, gp, rbfi, ann)
      poses.n: choice(8, 12, 16, 24, 40)
      poses.selection: choice(random, farthest)
      poses.seed: choice(0, 1)
