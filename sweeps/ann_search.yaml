# @package _global_
# The paper's ANN search (section 5.3, figures 6 and 12), as the library's `paper_ann_search` defines it: each
# region from its own Huang topology, rounded to multiples of 5 (upper 20-10, eyes 25-20, lower 35-30 on the
# embedded session), shrunk in steps of 5, single-layer variants included (`search_topologies`), x PCA variance
# 80/85/90/95 %: 86 (region, topology) pairs x 4 = 344 jobs, not the paper's "about 360" -- the count follows
# from the regions' sizes (12 + 25 + 49 topologies). Sigmoid hidden layers on inputs scaled to [0, 1], the
# paper's preset (conf/model/ann.yaml: PyBrain's per-sample backprop, learning rate 0.01, N(0, 1) weights),
# 5000 epochs with full train/val/test curves (curves.csv in each job dir).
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
    n_trials: 344
    population: true           # the whole grid trains as one population in one job (docs/population_sweeps.md)
    n_jobs: 344
    sampler:
      type: grid
    params:
      preprocess.pca_variance: range(0.80, 1.0, 0.05)
      # The embedded session's grid, printed by (tests/sweeps/test_sweeps.py keeps it equal to paper_ann_search's):
      #   python -c "from retarget_lab.experiments.search import ann_search_choice; print(ann_search_choice())"
      # Data with other region sizes or another number of training frames: print ann_search_choice(session).
      network: 'choice({region: upper, hidden: [20,10]}, {region: upper, hidden: [20,5]}, {region: upper, hidden: [15,10]}, {region: upper, hidden: [15,5]}, {region: upper, hidden: [10,10]}, {region: upper, hidden: [10,5]}, {region: upper, hidden: [5,10]}, {region: upper, hidden: [5,5]}, {region: upper, hidden: [20]}, {region: upper, hidden: [15]}, {region: upper, hidden: [10]}, {region: upper, hidden: [5]}, {region: eyes, hidden: [25,20]}, {region: eyes, hidden: [25,15]}, {region: eyes, hidden: [25,10]}, {region: eyes, hidden: [25,5]}, {region: eyes, hidden: [20,20]}, {region: eyes, hidden: [20,15]}, {region: eyes, hidden: [20,10]}, {region: eyes, hidden: [20,5]}, {region: eyes, hidden: [15,20]}, {region: eyes, hidden: [15,15]}, {region: eyes, hidden: [15,10]}, {region: eyes, hidden: [15,5]}, {region: eyes, hidden: [10,20]}, {region: eyes, hidden: [10,15]}, {region: eyes, hidden: [10,10]}, {region: eyes, hidden: [10,5]}, {region: eyes, hidden: [5,20]}, {region: eyes, hidden: [5,15]}, {region: eyes, hidden: [5,10]}, {region: eyes, hidden: [5,5]}, {region: eyes, hidden: [25]}, {region: eyes, hidden: [20]}, {region: eyes, hidden: [15]}, {region: eyes, hidden: [10]}, {region: eyes, hidden: [5]}, {region: lower, hidden: [35,30]}, {region: lower, hidden: [35,25]}, {region: lower, hidden: [35,20]}, {region: lower, hidden: [35,15]}, {region: lower, hidden: [35,10]}, {region: lower, hidden: [35,5]}, {region: lower, hidden: [30,30]}, {region: lower, hidden: [30,25]}, {region: lower, hidden: [30,20]}, {region: lower, hidden: [30,15]}, {region: lower, hidden: [30,10]}, {region: lower, hidden: [30,5]}, {region: lower, hidden: [25,30]}, {region: lower, hidden: [25,25]}, {region: lower, hidden: [25,20]}, {region: lower, hidden: [25,15]}, {region: lower, hidden: [25,10]}, {region: lower, hidden: [25,5]}, {region: lower, hidden: [20,30]}, {region: lower, hidden: [20,25]}, {region: lower, hidden: [20,20]}, {region: lower, hidden: [20,15]}, {region: lower, hidden: [20,10]}, {region: lower, hidden: [20,5]}, {region: lower, hidden: [15,30]}, {region: lower, hidden: [15,25]}, {region: lower, hidden: [15,20]}, {region: lower, hidden: [15,15]}, {region: lower, hidden: [15,10]}, {region: lower, hidden: [15,5]}, {region: lower, hidden: [10,30]}, {region: lower, hidden: [10,25]}, {region: lower, hidden: [10,20]}, {region: lower, hidden: [10,15]}, {region: lower, hidden: [10,10]}, {region: lower, hidden: [10,5]}, {region: lower, hidden: [5,30]}, {region: lower, hidden: [5,25]}, {region: lower, hidden: [5,20]}, {region: lower, hidden: [5,15]}, {region: lower, hidden: [5,10]}, {region: lower, hidden: [5,5]}, {region: lower, hidden: [35]}, {region: lower, hidden: [30]}, {region: lower, hidden: [25]}, {region: lower, hidden: [20]}, {region: lower, hidden: [15]}, {region: lower, hidden: [10]}, {region: lower, hidden: [5]})'
