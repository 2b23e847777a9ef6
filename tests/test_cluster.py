"""The scale-out path on real engines (docs/cluster.md): a single-node SLURM cluster and a PostgreSQL server on
127.0.0.1, started by scripts/cluster.sh through the `cluster` fixture (tests/cluster.py; under CI=true a cluster
that cannot start fails these tests).

- the batched trial writer (`write_trials`) on PostgreSQL, against Optuna's public setters;
- the paper's ANN search (a small part of its grid, few epochs) through hydra/launcher=slurm on a PostgreSQL
  study, split by hydra.sweeper.population_size into SLURM jobs that run at the same time: the values equal
  those of the single-machine sweep of the same config; its report from the database alone;
- two sweeper processes on one study (grid and TPE): exactly n_trials, no grid point twice;
- faults: scancel of a running job, PostgreSQL restarted mid-sweep, a drained node, a killed sweeper.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import time
from pathlib import Path

import optuna
import pandas as pd
import pytest
from cluster import ROOT, Cluster, cluster_fixture, pg_ctl, slurm  # noqa: F401 - the fixture `cluster`
from conftest import BIN, run_cli
from optuna.trial import TrialState
from sqlalchemy import event
from test_trial_writes import _rows, _same, _stored

from retarget_lab.trial import open_storage, write_trials

pytestmark = pytest.mark.slow
optuna.logging.set_verbosity(optuna.logging.WARNING)

# A small part of sweeps/ann_search's grid (its `network` choice replaced by region x topology), few epochs.
SEARCH = (
    "+sweeps=ann_search",
    "~hydra.sweeper.params.network",
    "region=upper,eyes",
    "model.hidden=[5],[10]",
    "preprocess.pca_variance=0.85",
    "model.epochs=40",
    "trial.report_every=10",
    "trial.workers=1",
    "hydra.sweeper.n_trials=4",
    "hydra.sweeper.n_jobs=4",
)
CHEAP = (  # population jobs of one-region networks that train in milliseconds: sweeps cost their start-up
    "+sweeps=ann_search",
    "~hydra.sweeper.params.network",
    "region=upper",
    "model.epochs=20",
    "trial.report_every=10",
    "trial.workers=1",
)


def study_of(url: str, name: str) -> optuna.Study:
    return optuna.load_study(study_name=name, storage=open_storage(url))


def counted(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    """The trials that count toward n_trials (not discarded: _ledger)."""
    return [t for t in study.get_trials() if t.state.is_finished() and "discarded" not in t.user_attrs]


def point(trial: optuna.trial.FrozenTrial) -> str:
    return json.dumps(trial.params, sort_keys=True)


def by_point(study: optuna.Study) -> dict[str, float]:
    return {point(t): t.value for t in study.get_trials() if t.state == TrialState.COMPLETE}


def sweep_on(cl: Cluster, name: str, out: Path, *overrides: str, slurm_jobs: bool = True) -> list[str]:
    """The command line of a sweep on the cluster's database (and its SLURM, unless slurm_jobs=False)."""
    launcher = ("hydra/launcher=slurm",) if slurm_jobs else ()
    return [
        "retarget-lab",
        "-m",
        *overrides,
        *launcher,
        f"hydra.sweeper.storage={cl.url}",
        f"hydra.sweeper.study_name={name}",
        f"hydra.sweep.dir={out}",
    ]


def start(args: list[str], log: Path) -> subprocess.Popen:
    """A sweep in the background, as a user's second terminal (or login node) runs it."""
    env = {**os.environ, "PYTHONPATH": str(ROOT / "tests" / "fixtures")}
    env.pop("HYDRA_FULL_ERROR", None)
    with log.open("w") as f:
        return subprocess.Popen([str(BIN / args[0]), *args[1:]], cwd=ROOT, env=env, stdout=f, stderr=subprocess.STDOUT)


def wait_for(condition, timeout: float = 120, what: str = "") -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.5)


def jobs(name: str = "app") -> list[tuple[str, str, str]]:
    """(job id, state, reason) of the queue's jobs."""
    rows = slurm("squeue", "-h", "-n", name, "-o", "%i|%T|%r").split()
    return [tuple(r.split("|")) for r in rows]


def last_line(text: str) -> str:
    return text.strip().splitlines()[-1]


# ---------------------------------------------------------------------------------------------- write_trials
def test_batched_writes_on_postgresql_store_what_optunas_setters_store(cluster: Cluster) -> None:
    """write_trials' SQL on PostgreSQL: the stored trials equal those of Optuna's setters (NaN, inf and replaced
    rows included), the raw rows too, in one transaction."""
    names = cluster.study("batched"), cluster.study("single")
    storage = open_storage(cluster.url)
    ids = {}
    for name in names:
        study = optuna.create_study(study_name=name, storage=storage)
        ids[name] = [study.ask()._trial_id for _ in range(3)]
        storage.set_trial_intermediate_value(ids[name][0], 10, 9.0)  # rows already there are replaced
        storage.set_trial_user_attr(ids[name][1], "regions", "old")
    write_trials(storage, *_rows(ids[names[0]]))
    values, attrs = _rows(ids[names[1]])
    for row in values:
        storage.set_trial_intermediate_value(*row)
    for row in attrs:
        storage.set_trial_user_attr(*row)
    batched, single = (study_of(cluster.url, n) for n in names)
    _same(_stored(batched), _stored(single))
    assert _stored(batched)[0][0][10] == 0.125 and _stored(batched)[0][1]["mse/val/overall"] == 0.02

    def raw(name: str) -> tuple[list, list]:
        where = {t: k for k, t in enumerate(ids[name])}
        sql = ",".join(map(str, ids[name]))
        values = cluster.psql(
            "SELECT trial_id, step, intermediate_value, intermediate_value_type FROM trial_intermediate_values "
            f"WHERE trial_id IN ({sql}) ORDER BY trial_id, step"
        )
        attrs = cluster.psql(
            f"SELECT trial_id, key, value_json FROM trial_user_attributes WHERE trial_id IN ({sql}) ORDER BY 1, 2"
        )

        def swap(text: str) -> list:  # trial ids -> positions in ids[name]
            return sorted((where[int(r.split("|")[0])], *r.split("|")[1:]) for r in text.splitlines())

        return swap(values), swap(attrs)

    ours, theirs = raw(names[0]), raw(names[1])
    assert ours == theirs and len(ours[0]) == 3 * 4 and len(ours[1]) == 3 * 3
    assert "FINITE" in {r[3] for r in ours[0]} and "INF_POS" in {r[3] for r in ours[0]}


def test_batched_writes_on_postgresql_are_one_transaction(cluster: Cluster) -> None:
    name = cluster.study("tx")
    storage = open_storage(cluster.url)
    study = optuna.create_study(study_name=name, storage=storage)
    ids = [study.ask()._trial_id for _ in range(3)]
    commits = []
    engine = storage.engine

    def listener(conn) -> None:
        commits.append(1)

    event.listen(engine, "commit", listener)
    try:
        write_trials(storage, *_rows(ids))
    finally:
        event.remove(engine, "commit", listener)
    assert len(commits) == 1  # Optuna's setters: one per row (45 here)
    assert all(len(v) == 4 and len(u) == 3 for v, u in _stored(study))
    study.tell(study.trials[1].number, 1.0)  # a finished trial: its rows raise as Optuna's setter raises
    with pytest.raises(optuna.exceptions.UpdateFinishedTrialError):
        write_trials(storage, *_rows(ids))


# ---------------------------------------------------------------------------------------------- the search
@pytest.fixture(scope="module")
def search(cluster: Cluster, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The small search once on this machine (basic launcher, the sweep file's journal) and once on SLURM with
    a PostgreSQL study, 2 trials per SLURM job."""
    base = tmp_path_factory.mktemp("search")
    local = run_cli("retarget-lab", "-m", *SEARCH, f"hydra.sweep.dir={base / 'local'}")
    assert local.returncode == 0, local.stderr[-3000:]
    name = cluster.study("ann_search")
    args = sweep_on(cluster, name, base / "slurm", *SEARCH, "hydra.sweeper.population_size=2")
    result = run_cli(*args)
    assert result.returncode == 0, result.stderr[-3000:]
    journal = f"{base / 'local' / 'optuna.journal'}"
    return {"local": study_of(journal, "ann_search"), "slurm": study_of(cluster.url, name), "name": name,
            "dir": base / "slurm", "stderr": result.stderr}  # fmt: skip


def test_the_search_on_slurm_and_postgresql_equals_the_single_machine_run(search: dict) -> None:
    local, remote = by_point(search["local"]), by_point(search["slurm"])
    assert len(local) == 4 and local.keys() == remote.keys()
    for key, value in local.items():
        assert math.isclose(remote[key], value, rel_tol=1e-9), key
    for trial in search["slurm"].get_trials():
        assert len(trial.intermediate_values) == 4  # epochs 10..40, written from the SLURM job
    assert "trials 4/4 done" in search["stderr"] and "sacct" not in search["stderr"]


def test_population_size_splits_the_grid_into_slurm_jobs_in_flight_together(search: dict) -> None:
    trials = search["slurm"].get_trials()
    batches = {Path(t.user_attrs["job_dir"]).parent.name for t in trials}
    assert len(batches) == 2  # 4 trials, population_size=2: two jobs of 2
    submitted = sorted(
        p.name for p in (search["dir"] / ".submitit").iterdir() if "_" in p.name and not p.name.startswith(".")
    )
    assert len(submitted) == 2 and submitted[0].split("_")[0] == submitted[1].split("_")[0]  # one array
    array = submitted[0].split("_")[0]

    def accounted() -> list[str]:  # slurmdbd records a job's end a moment after its result is there
        rows = slurm("sacct", "-n", "-X", "-P", "-j", array, "-o", "JobID,State,Start,End").split()
        return rows if all("Unknown" not in r for r in rows) else []

    wait_for(accounted, 60, "the jobs' accounting")
    rows = accounted()
    spans = [tuple(pd.Timestamp(x) for x in r.split("|")[2:]) for r in rows]
    assert len(spans) == 2 and all(r.split("|")[1] == "COMPLETED" for r in rows)
    (s0, e0), (s1, e1) = spans
    assert s0 < e1 and s1 < e0  # both jobs ran at the same time (one CPU each)


def test_report_from_the_database_with_the_job_folders_elsewhere(
    search: dict, cluster: Cluster, tmp_path: Path
) -> None:
    """The job folders live on "another machine": the report reads trials, metrics and the curves the jobs
    reported from the PostgreSQL study alone."""
    elsewhere = tmp_path / "other_machine"
    shutil.move(search["dir"], elsewhere)  # no job_dir the trials name exists any more
    try:
        out = tmp_path / "report"
        result = run_cli("retarget-lab-report", "--storage", cluster.url, "--study", search["name"], "--out", str(out))
        assert result.returncode == 0, result.stderr[-3000:]
        trials = pd.read_parquet(out / "trials.parquet")
        assert len(trials) == 4 and set(trials["state"]) == {"COMPLETE"}
        assert sorted(trials["value"]) == sorted(by_point(search["local"]).values())
        curves = pd.read_parquet(out / "curves.parquet")
        assert set(curves["source"]) == {"optuna"} and len(curves) == 4 * 4  # 4 trials x epochs 10..40
        assert (out / "summary.md").read_text().count("|") > 0
        assert "retarget-throwaway" not in result.stdout + result.stderr  # the password is never shown
    finally:
        shutil.move(elsewhere, search["dir"])
