"""The HPC site without a database server (docs/cluster.md, "A site without a database", "The sweeper as a
job"), on the throwaway SLURM of scripts/cluster.sh (tests/cluster.py; under CI=true a cluster that cannot start
fails these tests):

- the ANN search (a small part of its grid) as 2 SLURM jobs writing one Optuna journal on a shared folder with the
  lock chosen by hydra.sweeper.journal_lock, one job killed with SIGKILL while it appends epochs: no trial lost,
  doubled or torn, and a re-run trains exactly the killed job's trials;
- the sweeper as a SLURM job (scripts/sweep_job.sh): SIGKILL to its whole job leaves none of its trial jobs
  running, and the one scancel command the docs give ends exactly this sweep's jobs, not another job named `app`.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import optuna
import pytest
from cluster import ROOT, Cluster, cluster_fixture, slurm  # noqa: F401 - the fixture
from helpers import BIN, run_cli
from optuna.storages import JournalStorage
from optuna.storages.journal import JournalFileBackend
from optuna.trial import TrialState

from retarget_lab.sweep.journal import _good_length

pytestmark = pytest.mark.slow
optuna.logging.set_verbosity(optuna.logging.WARNING)

SEARCH = (  # 4 points of sweeps/ann_search's grid, 2 per SLURM job
    "+sweeps=ann_search",
    "~hydra.sweeper.params.network",
    "region=upper,eyes",
    "model.hidden=[5],[10]",
    "preprocess.pca_variance=0.85",
    "trial.report_every=1",  # every epoch an append to the journal, from each job
    "trial.workers=1",
    "hydra.sweeper.n_trials=4",
    "hydra.sweeper.n_jobs=4",
    "hydra.sweeper.population_size=2",
    "hydra/launcher=slurm",
)


def jobs(name: str) -> list[tuple[str, str]]:
    """(job id, state) of the queue's jobs named `name`."""
    return [tuple(r.split("|")) for r in slurm("squeue", "-h", "-n", name, "-o", "%i|%T").split()]


def wait_for(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.5)


def cancel(*ids: str) -> None:
    """scancel what a failed test left (a job that already ended is no error)."""
    if ids:
        subprocess.run(["scancel", *ids], capture_output=True, timeout=60, check=False)


def journal_study(path: Path, name: str) -> optuna.Study:
    """The study as Optuna itself reads the file (no repair of ours in between)."""
    return optuna.load_study(study_name=name, storage=JournalStorage(JournalFileBackend(str(path))))


def counted(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    return [t for t in study.get_trials() if t.state.is_finished() and "discarded" not in t.user_attrs]


def point(trial: optuna.trial.FrozenTrial) -> str:
    return json.dumps(trial.params, sort_keys=True)


# ---------------------------------------------------------------------------------------------- journal
def test_two_slurm_jobs_on_one_journal_one_killed_mid_write_lose_no_trial(cluster: Cluster, tmp_path: Path) -> None:
    shared = tmp_path / "shared"  # the shared folder every node mounts (here one node's disk)
    journal = shared / "ann.journal"
    marks = tmp_path / "marks"
    marks.mkdir()
    # Job 1 trains long (its epochs from the environment its setup line sets), so that it is killed while it
    # appends an epoch per step; job 0 finishes. Each job writes down the journal lock it got.
    setup = (
        "hydra.launcher.setup=['echo $RETARGET_LAB_JOURNAL_LOCK > "
        f"{marks}/lock.$SLURM_ARRAY_TASK_ID', 'if [ $SLURM_ARRAY_TASK_ID = 1 ]; then export RL_EPOCHS=1000000; fi']"
    )
    args = [
        "retarget-lab",
        "-m",
        *SEARCH,
        "model.epochs=\"${oc.decode:${oc.env:RL_EPOCHS,'30'}}\"",
        f"hydra.sweeper.storage={journal}",
        "hydra.sweeper.journal_lock=open",
        setup,
        "hydra.sweeper.study_name=shared",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT / "tests" / "fixtures")}
    log = (tmp_path / "first.log").open("w")
    proc = subprocess.Popen([str(BIN / args[0]), *args[1:]], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)

    def killed_job_writing() -> str | None:  # job 0 done, job 1 appending epochs of its trials
        queued = jobs("app")
        if len(queued) != 1 or not queued[0][0].endswith("_1") or queued[0][1] != "RUNNING":
            return None
        steps = [len(t.intermediate_values) for t in journal_study(journal, "shared").get_trials()]
        return queued[0][0] if max(steps, default=0) > 40 else None  # past job 0's 30 epochs: job 1's trials

    try:
        wait_for(lambda: journal.exists() and killed_job_writing(), 240, "job 1 appending, job 0 done")
        victim = killed_job_writing()
        slurm("scancel", "--signal=KILL", "--full", victim)  # its processes die wherever they are
        rc = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        cancel(*(job for job, _ in jobs("app")))
        log.close()
    text = (tmp_path / "first.log").read_text()
    assert rc == 2 and f"SLURM job {victim} ended without a result" in text, text[-3000:]
    assert {p.read_text().strip() for p in marks.iterdir()} == {"open"}  # both jobs took the lock the key chose

    keep, size = _good_length(journal)  # what the kill left: a torn tail, a stale lock (for the docs' table)
    print(f"after SIGKILL: {size - keep} torn bytes of {size}; lock file left: {os.path.lexists(f'{journal}.lock')}")
    rerun = run_cli(*args, timeout=400)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert "2/4 trials done or running, 2 to go" in rerun.stderr
    keep, size = _good_length(journal)
    assert keep == size  # every record of the file whole: nothing torn (a torn tail would have been cut)
    study = journal_study(journal, "shared")
    trials = study.get_trials()
    kept = counted(study)
    freed = [t for t in trials if "discarded" in t.user_attrs]
    assert len(kept) == 4 and all(t.state == TrialState.COMPLETE for t in kept)
    assert len({point(t) for t in kept}) == 4  # no point twice, none lost
    assert len(freed) == 2 and {point(t) for t in freed} <= {point(t) for t in kept}
    assert all(t.state == TrialState.FAIL and "without a result" in t.user_attrs["fail_reason"] for t in freed)
    assert len({t.number for t in trials}) == len(trials) == 6  # no trial doubled in the journal
    assert {len(t.intermediate_values) for t in kept} == {30}  # every epoch of every kept trial, once


# ---------------------------------------------------------------------------------------------- sweeper job
SWEEP_JOB = ROOT / "scripts" / "sweep_job.sh"
CHEAP = (
    "+sweeps=ann_search",
    "~hydra.sweeper.params.network",
    "region=upper",
    "model.hidden=[5],[10]",
    "model.epochs=20",
    "trial.workers=1",
    "hydra.sweeper.n_trials=2",
    "hydra.sweeper.n_jobs=2",
)


def submit_sweep(tmp_path: Path, *overrides: str) -> str:
    """scripts/sweep_job.sh submitted with sbatch, its trial jobs stalled in their setup; the sweeper's job id
    once one of its trial jobs runs."""
    stall = "hydra.launcher.setup=['sleep 600']"
    args = [*CHEAP, stall, f"hydra.sweep.dir={tmp_path / 'sweep'}", *overrides]
    env = {**os.environ, "RETARGET_LAB_SWEEP_WATCH_S": "2", "PATH": f"{BIN}:{os.environ['PATH']}"}
    out = subprocess.run(
        ["sbatch", "--parsable", f"--output={tmp_path}/sweeper-%j.out", str(SWEEP_JOB), *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=60,
        check=True,
    )
    sweeper = out.stdout.strip().split(";")[0]
    name = f"rl-sweep-{sweeper}"
    wait_for(lambda: any(j[0] != sweeper and j[1] == "RUNNING" for j in jobs(name)), 180, "a trial job running")
    return sweeper


def test_a_killed_sweeper_job_leaves_none_of_its_trial_jobs_running(cluster: Cluster, tmp_path: Path) -> None:
    sweeper = submit_sweep(tmp_path, "hydra.sweeper.study_name=killed")
    name = f"rl-sweep-{sweeper}"
    trials = [j for j, _ in jobs(name) if j != sweeper]
    comment = slurm("squeue", "-h", "-j", trials[0], "-o", "%k").strip()
    assert comment == f"retarget-lab sweep {sweeper}"
    try:
        slurm("scancel", "--signal=KILL", "--full", sweeper)  # no handler runs: the node was lost, say
        wait_for(lambda: not jobs(name), 60, "the trial jobs to cancel themselves")
    finally:
        cancel(*(job for job, _ in jobs(name)))
    states = slurm("sacct", "-n", "-X", "-P", "-j", ",".join(trials), "-o", "State").splitlines()
    assert states and all(s.startswith("CANCELLED") for s in states), states


def test_the_docs_scancel_ends_exactly_this_sweeps_jobs(cluster: Cluster, tmp_path: Path) -> None:
    sweeper = submit_sweep(tmp_path, "hydra.sweeper.study_name=cancelled")
    name = f"rl-sweep-{sweeper}"
    other = slurm("sbatch", "--parsable", "-J", "app", "--wrap", "sleep 300", f"--output={tmp_path}/other.out")
    other = other.strip().split(";")[0]
    try:
        assert len(jobs(name)) == 2  # the sweeper's job and its trial job (the other trial waits in the array)
        slurm("scancel", f"--name={name}")  # docs/cluster.md
        wait_for(lambda: not jobs(name), 60, "the sweep's jobs to end")
        assert [j for j, _ in jobs("app")] == [other]  # another job, named as Hydra names jobs, untouched
    finally:
        cancel(other, *(job for job, _ in jobs(name)))
