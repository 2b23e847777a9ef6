# @package _global_
# The ~360-network ANN search (paper section 5.3, figures 6 and 12): each region on its own (region=...) x PCA
# variance 80/85/90/95 % x 30 topologies, sigmoid hidden layers on inputs scaled to [0, 1], learning rate 0.01,
# 5000 epochs with full train/val/test curves (curves.csv in each job dir): 3 x 4 x 30 = 360 jobs.
# The paper picked the networks with the lowest *test* error; the sweep optimises val (objective=val, the
# project's default, so the test frames stay unbiased) and the report shows both.
# The tanh half (figure 9) is sweeps/ann_search_tanh.yaml; the epoch refinement is sweeps/ann_epochs.yaml.
#   retarget-lab -m +sweeps=ann_search
#   retarget-lab-report multirun/ann_search
defaults:
  - override /hydra/sweeper: retarget_optuna
  - override /model: ann

model:
  activation: sigmoid
  learning_rate: 0.01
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
    # An Optuna journal file, not SQLite: the sweeper asks and tells 360 trials at once, ~0.5 ms each here
    # against 7-10 ms through SQLite's ORM (5-8 s of the sweep; docs/population_sweeps.md). The report reads
    # it the same way: retarget-lab-report multirun/ann_search.
    storage: ${hydra.sweep.dir}/optuna.journal   # a journal file, as Optuna spells it
    n_trials: 360
    population: true           # the whole grid trains as one population in one job (docs/population_sweeps.md)
    n_jobs: 360
    sampler:
      type: grid
    params:
      region: choice(upper, eyes, lower)
      preprocess.pca_variance: range(0.80, 1.0, 0.05)
      # Huang's start shrunk in steps of 5, single-layer variants included (30 networks), generated with
      #   python -c "from retarget_lab.models.topology import shrink_topologies as s; \
      #     print(', '.join('[' + ','.join(map(str, t)) + ']' for t in s((25, 25))))"
      model.hidden: choice([25,25], [25,20], [25,15], [25,10], [25,5], [20,25], [20,20], [20,15], [20,10], [20,5], [15,25], [15,20], [15,15], [15,10], [15,5], [10,25], [10,20], [10,15], [10,10], [10,5], [5,25], [5,20], [5,15], [5,10], [5,5], [25], [20], [15], [10], [5])
