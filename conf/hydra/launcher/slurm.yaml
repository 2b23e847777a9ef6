# @package hydra.launcher
# Run sweep jobs as SLURM jobs: `retarget-lab -m +sweeps=ann_search hydra/launcher=slurm` (docs/cluster.md).
# Needs `pip install "retarget-lab[cluster]"` (hydra-submitit-launcher; not installed by default). retarget_slurm is
# Hydra's submitit_slurm launcher that also reads the results of the jobs after one that did not finish
# (hydra_plugins/retarget_lab_sweeper/slurm_launcher.py).
# Every job reaches its Optuna trial through the storage, so the study must be on storage every node can
# open: a shared filesystem path for SQLite/journal, or better a PostgreSQL URL (docs/sweeps.md).
# Set hydra.sweeper.n_jobs to the number of jobs to keep in flight (one launcher call = one batch).
defaults:
  - retarget_slurm

partition: null            # your cluster's partition, e.g. cpu
account: null
timeout_min: 60            # one job; a 5000-epoch ANN takes ~10-20 s on one CPU core
cpus_per_task: 1           # the ANN trains on one thread
mem_gb: 4
gpus_per_node: 0
tasks_per_node: 1
nodes: 1
array_parallelism: 64      # at most this many of a batch's jobs run at once
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
setup: []                  # shell lines run before each job, e.g. ["source ~/venvs/retarget/bin/activate"]
