# @package _global_
# The paper's ANN search (section 5.3, figures 6 and 12), as the library's `paper_ann_search` defines it: each
# region of the session the sweep runs on from its own Huang topology, rounded to multiples of 5 (upper 20-10,
# eyes 25-20, lower 35-30 on the embedded session), shrunk in steps of 5, single-layer variants included
# (`search_topologies`), x PCA variance 80/85/90/95 %: on the embedded session 86 (region, topology) pairs x 4 =
# 344 jobs, not the paper's "about 360" -- the count follows from the regions' sizes (12 + 25 + 49 topologies).
# On other data the grid is that session's (`+sweeps=ann_search data=rig`, `data=session data.path=DIR`).
# Sigmoid hidden layers on inputs scaled to [0, 1], the paper's preset (conf/model/ann.yaml: PyBrain's
# per-sample backprop, learning rate 0.01, N(0, 1) weights), 5000 epochs with full train/val/test curves
# (curves.csv in each job dir).
# The paper picked the networks with the lowest *test* error; the sweep optimises val (objective=val, the
# project's default, so the test frames stay unbiased) and the report shows both.
# The tanh half (figure 9) is sweeps/ann_search_tanh.yaml; the epoch refinement is sweeps/ann_epochs.yaml.
#   retarget-lab -m +sweeps=ann_search
#   retarget-lab-report multirun/ann_search
defaults:
  - override /hydra/sweeper: retarget_optuna
  - override /model: ann

# One (region, topology) pair of the search per job: `network` is swept below, region and model.hidden follow it.
network: {region: upper, hidden: [20, 10]}
region: ${network.region}
model:
  hidden: ${network.hidden}
  activation: sigmoid
  epochs: 5000
preprocess:
  scale: [0, 1]
trial:
  report_every: 250            # Optuna gets 21 points of each val curve (each one a database write); curves.csv has all
  workers: 2                   # two threads train the buckets side by side (~1.3x on 2 cores; same results)

hydra:
  mode: MULTIRUN               # a sweep even without -m
  sweep:
    dir: multirun/ann_search
  sweeper:
    study_name: ann_search
    # An Optuna journal file, not SQLite: the sweeper asks and tells 344 trials at once, ~0.5 ms each here
    # against 7-10 ms through SQLite's ORM (5-8 s of the sweep; docs/population_sweeps.md). The report reads
    # it the same way: retarget-lab-report multirun/ann_search.
    storage: ${hydra.sweep.dir}/optuna.journal   # a journal file, as Optuna spells it
    n_trials: ${ann_grid_trials:4}   # 4 PCA variances x the session's networks: 344 on the embedded session
    population: true           # the whole grid trains as one population in one job (docs/population_sweeps.md)
    n_jobs: ${ann_grid_trials:4}
    sampler:
      type: grid
    params:
      preprocess.pca_variance: range(0.80, 1.0, 0.05)
      # The (region, topology) pairs of the session this sweep runs on (data=..., poses.*, preprocess.*), built
      # at sweep start by the sweeper's resolver (hydra_plugins/retarget_lab_sweeper/_grid.py, calling
      # retarget_lab.experiments.search.ann_search_grid): 86 on the embedded session, others on yours; the
      # sweep's first line says how many and from which session.
      network: ${ann_grid:}
