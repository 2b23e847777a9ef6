# @package _global_
# The tanh half of the ANN search (paper sections 5.1 and 5.3, figure 9): sweeps/ann_search.yaml with tanh
# hidden layers on inputs scaled to [-1, 1], as the paper paired them. The same 344 jobs, in their own study.
#   retarget-lab -m +sweeps=ann_search_tanh
#   retarget-lab-report multirun/ann_search_tanh
# For figure 9 (sigmoid versus tanh) report both studies together:
#   retarget-lab-report multirun/ann_search multirun/ann_search_tanh --out reports/figure9
defaults:
  - ann_search
  - _self_

model:
  activation: tanh
preprocess:
  scale: [-1, 1]

hydra:
  mode: MULTIRUN               # a sweep even without -m
  sweep:
    dir: multirun/ann_search_tanh
  sweeper:
    study_name: ann_search_tanh
