# @package _global_
# The RBF kernel study (paper section 5.2, figures 5, 10 and 11): all seven basis functions x PCA variance,
# with the paper's preprocessing (whitened, scaled to [0, 1], three regions). Every job searches the shape
# parameter over the paper's grid (mean input distance +- 2 in steps of 0.01) for each region and writes the
# MSE of every grid point on every labelled split to shape_search.csv (the report's test-MSE-versus-shape
# curve). select_on=test is the paper's choice (optimistic: it selects on the frames it reports);
# select_on=val is the honest one.
# 7 x 4 x 2 = 56 jobs. (linear, cubic, quintic and thin_plate have no shape parameter: no search, one point.)
#   retarget-lab -m +sweeps=rbf_kernels
#   retarget-lab-report multirun/rbf_kernels
defaults:
  - override /hydra/sweeper: retarget_optuna
  - override /model: rbfn

hydra:
  mode: MULTIRUN               # a sweep even without -m
  sweep:
    dir: multirun/rbf_kernels
  sweeper:
    study_name: rbf_kernels
    n_trials: 56
    sampler:
      type: grid
    params:
      model.kernel: choice(multiquadric, inverse, gaussian, linear, cubic, quintic, thin_plate)
      preprocess.pca_variance: range(0.80, 1.0, 0.05)
      model.select_on: choice(test, val)
