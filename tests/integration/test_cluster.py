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
from ipaddress import ip_address
from pathlib import Path

import optuna
import pandas as pd
import pytest
from cluster import ROOT, Cluster, cluster_fixture, daemon_pids, listening, pg_ctl, slurm  # noqa: F401 - the fixture
from helpers import BIN, assert_same_trials, run_cli, stored_trials, trial_rows
from optuna.trial import TrialState
from sqlalchemy import event

from retarget_lab.sweep.trial import open_storage, write_trials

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


def n_counted(url: str, name: str) -> int:
    """How many trials of study `name` count so far (0 before the sweep created it)."""
    try:
        return len(counted(study_of(url, name)))
    except KeyError:
        return 0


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


RESUME = "re-run the same command to resume"


def last_line(text: str) -> str:
    return text.strip().splitlines()[-1]


# ---------------------------------------------------------------------------------------------- loopback only
def test_every_daemon_of_the_cluster_listens_on_loopback_only(cluster: Cluster) -> None:
    """Servers on 127.0.0.1 only: every TCP socket a daemon of the cluster listens on (and UDP socket it bound) is
    on a loopback address, slurmdbd's included (it has no bind option: scripts/cluster.sh, docs/cluster.md)."""
    pids = daemon_pids()
    assert set(pids) == {"slurmctld", "slurmd", "slurmdbd", "mariadbd", "postgres", "munged"}
    sockets = {name: listening(pid) for name, pid in pids.items()}
    ports = {name: {port for _, port in found} for name, found in sockets.items()}
    assert ports == {
        "slurmctld": {6817},
        "slurmd": {6818},
        "slurmdbd": {6819},
        "mariadbd": {int(os.environ.get("RETARGET_LAB_DB_PORT", 53306))},
        "postgres": {int(os.environ.get("RETARGET_LAB_PG_PORT", 55432))},
        "munged": set(),
    }
    wide = {name: found for name, found in sockets.items() if not all(ip_address(a).is_loopback for a, _ in found)}
    assert not wide, f"listening beyond loopback: {wide}"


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
    write_trials(storage, *trial_rows(ids[names[0]]))
    values, attrs = trial_rows(ids[names[1]])
    for row in values:
        storage.set_trial_intermediate_value(*row)
    for row in attrs:
        storage.set_trial_user_attr(*row)
    batched, single = (study_of(cluster.url, n) for n in names)
    assert_same_trials(stored_trials(batched), stored_trials(single))
    assert stored_trials(batched)[0][0][10] == 0.125 and stored_trials(batched)[0][1]["mse/val/overall"] == 0.02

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
        write_trials(storage, *trial_rows(ids))
    finally:
        event.remove(engine, "commit", listener)
    assert len(commits) == 1  # Optuna's setters: one per row (45 here)
    assert all(len(v) == 4 and len(u) == 3 for v, u in stored_trials(study))
    study.tell(study.trials[1].number, 1.0)  # a finished trial: its rows raise as Optuna's setter raises
    with pytest.raises(optuna.exceptions.UpdateFinishedTrialError):
        write_trials(storage, *trial_rows(ids))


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
    return {
        "local": study_of(journal, "ann_search"),
        "slurm": study_of(cluster.url, name),
        "name": name,
        "dir": base / "slurm",
        "stderr": result.stderr,
    }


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
        # each trial's resolved config, stored with it by its job (not the job folder's config.json)
        assert set(trials["config/model.name"]) == {"ann"} and set(trials["config/model.epochs"]) == {40}
        assert (trials["config/region"] == trials["region"]).all()
        assert (trials["config/model.hidden"] == trials["model.hidden"].map(lambda h: str(h).replace(" ", ""))).all()
        curves = pd.read_parquet(out / "curves.parquet")
        assert set(curves["source"]) == {"optuna"} and len(curves) == 4 * 4  # 4 trials x epochs 10..40
        assert (out / "summary.md").read_text().count("|") > 0
        assert "retarget-throwaway" not in result.stdout + result.stderr  # the password is never shown
    finally:
        shutil.move(elsewhere, search["dir"])


def test_population_size_splits_a_batch_into_near_equal_jobs(tmp_path: Path) -> None:
    """No cluster needed: with the basic launcher, 4 trials at population_size=3 are 2 jobs of 2 (not 3 + 1)."""
    out = tmp_path / "sweep"
    grid = ("model.hidden=[5],[10]", "preprocess.pca_variance=0.8,0.9")
    result = run_cli(
        "retarget-lab",
        "-m",
        *CHEAP,
        *grid,
        "hydra.sweeper.n_trials=4",
        "hydra.sweeper.n_jobs=4",
        "hydra.sweeper.population_size=3",
        f"hydra.sweep.dir={out}",
    )
    assert result.returncode == 0, result.stderr[-3000:]
    batches = sorted(p for p in out.iterdir() if p.name.startswith("batch_"))
    assert [len(list(b.glob("trial_*"))) for b in batches] == [2, 2]


@pytest.mark.parametrize("size", ["0"])
def test_a_population_size_below_one_is_refused(tmp_path: Path, size: str) -> None:
    result = run_cli(
        "retarget-lab", "-m", *CHEAP, f"hydra.sweeper.population_size={size}", f"hydra.sweep.dir={tmp_path}"
    )
    assert result.returncode == 2
    expected = f"error: hydra.sweeper.population_size: must be an integer in [1, 10000], got {size}"
    assert last_line(result.stderr) == expected


# ---------------------------------------------------------------------------------------------- two login nodes
GRID = ("model.hidden=[5],[10],[15]", "preprocess.pca_variance=0.8,0.85,0.9")  # 9 points
# One trial per batch, each a few seconds: a fault can land in the middle of the sweep.
SLOW = ("model.epochs=3000", "trial.report_every=100", "hydra.sweeper.n_trials=5", "hydra.sweeper.n_jobs=1")


@pytest.mark.parametrize("sampler", ["grid", "tpe"])
def test_two_sweepers_on_one_study_end_with_exactly_n_trials(cluster: Cluster, tmp_path: Path, sampler: str) -> None:
    """Two sweeper processes (two login nodes) on one PostgreSQL study, each its own sampler seed: exactly
    n_trials trials count, no grid point twice; with TPE every trial has its own params too."""
    name = cluster.study(f"two_{sampler}")
    space = GRID if sampler == "grid" else ("model.learning_rate=interval(0.001, 0.05)",)
    common = (
        *CHEAP,
        *space,
        "hydra.sweeper.n_trials=6",
        "hydra.sweeper.n_jobs=3",
        "model.epochs=2000",  # batches of a few seconds: the two processes overlap whatever their start-up
        f"hydra.sweeper.sampler.type={sampler}",
    )
    procs = []
    for k in (1, 2):
        args = sweep_on(
            cluster, name, tmp_path / f"node{k}", *common, f"hydra.sweeper.sampler.seed={k}", slurm_jobs=False
        )
        procs.append(start(args, tmp_path / f"node{k}.log"))
    for proc in procs:
        assert proc.wait(timeout=300) == 0, (tmp_path / "node1.log").read_text()[-2000:]
    study = study_of(cluster.url, name)
    kept = counted(study)
    assert len(kept) == 6 and all(t.state == TrialState.COMPLETE for t in kept)
    assert len({point(t) for t in kept}) == 6  # no point twice
    assert not [t for t in study.get_trials() if t.state == TrialState.RUNNING]
    owners = {t.user_attrs["sweeper"] for t in kept}
    assert len(owners) == 2  # both processes ran trials


# ---------------------------------------------------------------------------------------------- faults
def test_scancel_fails_the_jobs_trials_and_a_rerun_trains_exactly_those(cluster: Cluster, tmp_path: Path) -> None:
    """The second SLURM job of the batch waits in its setup line until it is cancelled: its two trials end FAIL
    with the reason (not counted), the first job's are told, the sweep stops with one line; a re-run (without
    the setup line, which is launcher config, not the trials') trains exactly the cancelled trials."""
    name = cluster.study("scancel")
    stall = "hydra.launcher.setup=['if [ \"$SLURM_ARRAY_TASK_ID\" = 1 ]; then sleep 600; fi']"
    args = sweep_on(cluster, name, tmp_path / "sweep", *SEARCH, "hydra.sweeper.population_size=2")
    proc = start([*args, stall], tmp_path / "first.log")
    try:
        wait_for(lambda: any(j[0].endswith("_1") and j[1] == "RUNNING" for j in jobs()), 120, "the stalled job")
        stalled = next(j[0] for j in jobs() if j[0].endswith("_1"))
        wait_for(lambda: [j[0] for j in jobs()] == [stalled], 120, "the first job's end")
        slurm("scancel", stalled)
        assert proc.wait(timeout=120) == 2
    finally:
        if proc.poll() is None:
            proc.kill()
        for job in jobs():
            slurm("scancel", job[0])
    log = (tmp_path / "first.log").read_text()
    assert last_line(log).startswith(
        f"error: hydra.launcher: SLURM job {stalled} ended without a result (state: CANCELLED"
    )
    assert "Error executing job" not in log  # Hydra's line; the sweeper's lines name the trials and why
    study = study_of(cluster.url, name)
    cancelled = [t for t in study.get_trials() if "discarded" in t.user_attrs]
    assert len(cancelled) == 2 and all(t.state == TrialState.FAIL for t in cancelled)
    assert all("CANCELLED" in t.user_attrs["fail_reason"] for t in cancelled)
    done = {t.number: point(t) for t in counted(study)}
    assert len(done) == 2

    rerun = run_cli(*args)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert "2/4 trials done or running, 2 to go" in rerun.stderr
    study = study_of(cluster.url, name)
    kept = counted(study)
    new = [t for t in kept if t.number not in done]
    assert len(kept) == 4 and {point(t) for t in new} == {point(t) for t in cancelled}
    assert {point(t) for t in kept if t.number in done} == set(done.values())  # the first job's trials kept


def test_postgresql_restarted_mid_sweep_loses_no_trial_and_counts_none_twice(cluster: Cluster, tmp_path: Path) -> None:
    """The database server restarts while a sweep runs: the sweep either carries on or stops with one line; a
    re-run completes it. Exactly n_trials count, no grid point twice, every counted trial COMPLETE."""
    name = cluster.study("restart")
    args = sweep_on(cluster, name, tmp_path / "sweep", *CHEAP, *GRID, *SLOW, slurm_jobs=False)
    proc = start(args, tmp_path / "first.log")
    try:
        wait_for(lambda: n_counted(cluster.url, name) >= 2, 180, "two trials")
        pg_ctl("stop")
        time.sleep(3)  # down long enough for the sweeper and its job to notice
        pg_ctl("start")
        rc = proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    log = (tmp_path / "first.log").read_text()
    if rc != 0:
        assert rc == 2 and last_line(log).startswith("error: hydra.sweeper.storage: "), log[-3000:]
        assert "Traceback" not in log and "retarget-throwaway" not in log
        rerun = run_cli(*args)
        assert rerun.returncode == 0, rerun.stderr[-3000:]
    study = study_of(cluster.url, name)
    kept = counted(study)
    assert len(kept) == 5 and all(t.state == TrialState.COMPLETE for t in kept)
    assert len({point(t) for t in kept}) == 5
    assert not [t for t in study.get_trials() if t.state == TrialState.RUNNING]


def test_a_drained_node_makes_the_jobs_wait(cluster: Cluster, tmp_path: Path) -> None:
    """The only node is drained: the job stays PENDING with SLURM's reason and the sweep waits for it (its
    trials RUNNING); once the node is resumed, the job runs and the sweep completes."""
    node = slurm("sinfo", "-h", "-o", "%n").split()[0]
    name = cluster.study("drain")
    args = sweep_on(
        cluster,
        name,
        tmp_path / "sweep",
        *CHEAP,
        "model.hidden=[5],[10]",
        "hydra.sweeper.n_trials=2",
        "hydra.sweeper.n_jobs=2",
    )
    slurm("scontrol", "update", f"nodename={node}", "state=drain", "reason=retarget_lab test")
    proc = None
    try:
        proc = start(args, tmp_path / "sweep.log")
        wait_for(lambda: any(j[1] == "PENDING" for j in jobs()), 120, "a pending job")
        time.sleep(3)
        (job_id, state, reason) = jobs()[0]
        assert state == "PENDING" and ("ReqNodeNotAvail" in reason or "Nodes" in reason), reason
        assert proc.poll() is None  # the sweep waits
        trials = study_of(cluster.url, name).get_trials()
        assert len(trials) == 2 and all(t.state == TrialState.RUNNING for t in trials)
    finally:
        slurm("scontrol", "update", f"nodename={node}", "state=resume")
    assert proc.wait(timeout=180) == 0, (tmp_path / "sweep.log").read_text()[-3000:]
    assert len(counted(study_of(cluster.url, name))) == 2


def test_a_killed_sweeper_is_adopted_by_a_rerun(cluster: Cluster, tmp_path: Path) -> None:
    """SIGKILL to the sweeper (its login node rebooted): a re-run of the same command adopts the study: the
    finished trials stay, the trial it was running is freed (FAIL, discarded) and run again."""
    name = cluster.study("killed")
    args = sweep_on(cluster, name, tmp_path / "sweep", *CHEAP, *GRID, *SLOW, slurm_jobs=False)
    proc = start(args, tmp_path / "first.log")
    try:
        wait_for(lambda: n_counted(cluster.url, name) >= 2, 180, "two trials")
        proc.kill()
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    before = study_of(cluster.url, name).get_trials()
    done = {t.number for t in before if t.state == TrialState.COMPLETE}
    assert 2 <= len(done) < 5
    rerun = run_cli(*args)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    start_line = next(line for line in rerun.stderr.splitlines() if line.startswith("study "))
    assert f"{len(done)}/5 trials done or running, {5 - len(done)} to go" in start_line
    study = study_of(cluster.url, name)
    kept = counted(study)
    assert len(kept) == 5 and len({point(t) for t in kept}) == 5 and done <= {t.number for t in kept}
    freed = [t for t in study.get_trials() if "discarded" in t.user_attrs]
    assert all("its sweeper" in t.user_attrs["discarded"] for t in freed)


def test_a_sweeper_stopped_by_sigterm_cancels_its_slurm_jobs(cluster: Cluster, tmp_path: Path) -> None:
    """SIGTERM to the sweeper while its two SLURM jobs run (one training and reporting to the study, one in its
    setup line): it cancels both (squeue holds none of them within seconds, sacct says CANCELLED, the study gets
    no more epochs), marks their 4 trials FAIL (interrupted, not counted) and exits 143 with one line."""
    name = cluster.study("sigterm")
    stall = "hydra.launcher.setup=['if [ \"$SLURM_ARRAY_TASK_ID\" = 1 ]; then sleep 600; fi']"
    args = sweep_on(cluster, name, tmp_path / "sweep", *SEARCH, "hydra.sweeper.population_size=2")
    proc = start([*args, "model.epochs=200000", stall], tmp_path / "first.log")

    def training() -> bool:  # both jobs RUNNING, the first one's trials reporting epochs from the compute node
        try:
            reported = any(t.intermediate_values for t in study_of(cluster.url, name).get_trials())
        except KeyError:
            return False
        return reported and len(jobs()) == 2 and all(j[1] == "RUNNING" for j in jobs())

    try:
        wait_for(training, 180, "both jobs running, one training")
        submitted = [j[0] for j in jobs()]
        proc.terminate()  # SIGTERM
        rc = proc.wait(timeout=60)
        wait_for(lambda: not jobs(), 20, "the jobs to leave the queue")
    finally:
        if proc.poll() is None:
            proc.kill()
        for job in jobs():
            slurm("scancel", job[0])
    log = (tmp_path / "first.log").read_text()
    assert rc == 143, log[-3000:]
    assert last_line(log).startswith(f"interrupted: 4 running trials marked FAIL (interrupted); {RESUME}; ")
    assert "still missing" in last_line(log)  # the grid is incomplete: how much, said
    assert "Traceback" not in log

    def states() -> list[str]:  # slurmdbd records the cancel a moment later
        rows = slurm("sacct", "-n", "-X", "-P", "-j", ",".join(submitted), "-o", "State").splitlines()
        return rows if len(rows) == 2 and all(r.startswith("CANCELLED") for r in rows) else []

    wait_for(states, 30, "the jobs' accounting")
    study = study_of(cluster.url, name)
    trials = study.get_trials()
    assert len(trials) == 4 and all(t.state == TrialState.FAIL and "discarded" in t.user_attrs for t in trials)
    assert {t.user_attrs["fail_reason"] for t in trials} == {
        "interrupted: the sweep was stopped (SIGTERM) while the trial ran"
    }

    reported = sum(len(t.intermediate_values) for t in trials)
    time.sleep(3)  # the training job is gone: nothing more reaches the study
    assert sum(len(t.intermediate_values) for t in study_of(cluster.url, name).get_trials()) == reported
    assert n_counted(cluster.url, name) == 0  # a re-run trains all 4 (as after Ctrl-C: docs/sweeps.md)


def test_sigterm_stops_a_sweep_on_this_machine_as_ctrl_c_does(tmp_path: Path) -> None:
    """No cluster needed: SIGTERM to a sweep of the basic launcher (its job runs in the sweeper's process) marks
    the running trial FAIL (interrupted: SIGTERM), keeps the finished ones, exits 143 with one line."""
    out = tmp_path / "sweep"
    args = ["retarget-lab", "-m", *CHEAP, *GRID, *SLOW, "hydra.sweeper.study_name=local", f"hydra.sweep.dir={out}"]
    proc = start(args, tmp_path / "sweep.log")
    journal = str(out / "optuna.journal")
    try:
        wait_for(lambda: (out / "optuna.journal").exists() and n_counted(journal, "local") >= 1, 180, "a trial")
        proc.terminate()
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    log = (tmp_path / "sweep.log").read_text()
    assert rc == 143, log
    assert last_line(log).startswith(f"interrupted: 1 running trial marked FAIL (interrupted); {RESUME}"), log
    trials = study_of(journal, "local").get_trials()
    stopped = [t for t in trials if "discarded" in t.user_attrs]
    assert len(stopped) == 1 and stopped[0].state == TrialState.FAIL
    assert stopped[0].user_attrs["fail_reason"] == "interrupted: the sweep was stopped (SIGTERM) while the trial ran"
    assert all(t.state == TrialState.COMPLETE for t in trials if t not in stopped)
