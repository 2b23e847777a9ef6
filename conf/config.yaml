# One run = one experiment: `retarget-lab` trains on the training poses and reports MSE per region.
defaults:
  - data: embedded
  - preprocess: paper
  - model: rbfn
  - postprocess: none  # after any model: none | clip | savgol | one_euro (conf/postprocess/)
  - _self_

seed: 0             # the ANN's initialisation seed (the data has its own: data.seed)
poses:              # training poses to fit on (docs/beyond_paper.md, data efficiency); n: null = all of them
  n: null
  selection: random # random | farthest (greedy farthest-pose-first in stabilised marker space, no labels)
  seed: 0           # random: the draw; farthest: 0 starts at the pose nearest the mean, k > 0 at a drawn one
objective: val      # split whose overall MSE the run returns and sweeps optimise: val | test | train
                    # or a list [val, smoothness | fit_seconds] for a sweep with several directions
region: null        # fit and evaluate one region only (upper | eyes | lower), as in the paper's ANN search
curves_format: parquet  # a run's ANN curves file: parquet (curves.parquet) | csv (curves.csv)
overwrite: false    # true: a run may replace a finished run in its hydra.run.dir (a running one always stops it)

# Filled in per job by the sweeper (hydra/sweeper=retarget_optuna); plain runs leave them null.
trial:
  storage: null
  study: null
  id: null
  report_every: 10  # write every k-th intermediate value to Optuna (plus the last): curves.csv keeps them all
  batch: null       # population sweeps (hydra.sweeper.population=true): the job's trials as JSON, see
                    # docs/population_sweeps.md
  workers: 1        # population jobs: threads that train buckets of networks side by side (same results)

hydra:
  # sweeps/ (the paper's experiments, `+sweeps=NAME`): relative to the working directory, so run from the
  # project root, or set RETARGET_LAB_ROOT to it (see docs/sweeps.md).
  searchpath:
    - file://${oc.env:RETARGET_LAB_ROOT,.}
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  callbacks:
    run_dir:  # claims hydra.run.dir (its lock, a finished run) before Hydra writes .hydra/ into it
      _target_: retarget_lab.cli.app.RunDirClaim
