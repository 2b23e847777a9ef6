"""Reliability, sweeps: the real `retarget-lab -m hydra/sweeper=retarget_optuna` killed mid-trial and resumed, two
and three workers on one storage, an output folder that cannot be written, a storage that goes away mid-sweep,
and a diverging network. Each test counts the trials it expected against those the study holds (lost = 0).

Small ANN grids on one region (eyes) keep every trial around a second.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import optuna
import pytest
from hydra.core.override_parser.overrides_parser import OverridesParser
from optuna.trial import FrozenTrial, TrialState

from hydra_plugins.retarget_lab_sweeper._params import parse_search_space

BIN = Path(sys.executable).parent
STUDY = "app"  # the default study name: ${hydra.job.name}
ANN = ["model=ann", "region=eyes"]
GRID = ["hydra.sweeper.sampler.type=grid"]
COUNTS: dict[str, int] = {}

optuna.logging.set_verbosity(optuna.logging.WARNING)


def reliability_counts(**counts: int) -> None:
    """Add measured counts (printed with -s, and summed into $TMP/retarget_lab_reliability/sweeps.json)."""
    for key, value in counts.items():
        COUNTS[key] = COUNTS.get(key, 0) + value
    out = Path(tempfile.gettempdir()) / "retarget_lab_reliability" / "sweeps.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(COUNTS, indent=2, sort_keys=True) + "\n")
    print(f"reliability counts: {counts}")


def sweep(cwd: Path, *args: str, sweep_dir: Path | None = None, wait: bool = True):
    command = [
        str(BIN / "retarget-lab"),
        "-m",
        "hydra/sweeper=retarget_optuna",
        f"hydra.sweep.dir={sweep_dir or cwd / 'sweep'}",
        *args,
    ]
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    if not wait:
        return subprocess.Popen(command, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def ok(result: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    return result


def sqlite(path: Path) -> str:
    return f"sqlite:///{path}"


def load(storage: str | optuna.storages.BaseStorage) -> optuna.Study:
    return optuna.load_study(study_name=STUDY, storage=storage)


def counted(study: optuna.Study) -> list[FrozenTrial]:
    ended = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)
    return [t for t in study.trials if t.state in ended and "discarded" not in t.user_attrs]


def point(trial: FrozenTrial) -> tuple:
    return tuple(sorted(trial.params.items()))


def grid_points(args: list[str]) -> set[tuple]:
    """Every point of the grid the sweep's `choice(...)` overrides span, as `point()` spells a stored trial."""
    swept = [a for a in args if "=choice(" in a]
    return {tuple(sorted(p.items())) for p in parse_search_space({}, swept, OverridesParser.create()).grid()}


def tally(study: optuna.Study, expected: set[tuple]) -> dict[str, int]:
    """What the storage holds against the grid: trials counted, grid points with no counted trial (lost),
    counted trials beyond one per point (counted twice), counted trials off the grid, and trials left RUNNING."""
    done = counted(study)
    points = [point(t) for t in done]
    return {
        "expected": len(expected),
        "counted": len(done),
        "lost": len(expected - set(points)),
        "counted_twice": len(points) - len(set(points)),
        "off_grid": len(set(points) - expected),
        "running": sum(t.state == TrialState.RUNNING for t in study.trials),
    }


def wait_for(study_url: str, done: int, deadline_s: float = 120, mid_trial: bool = True) -> None:
    """Until `done` trials are COMPLETE and (mid_trial) the running one has reported an epoch value."""
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        time.sleep(0.2)
        try:
            trials = load(study_url).trials
        except Exception:  # the study is not created yet
            continue
        running = [t for t in trials if t.state == TrialState.RUNNING]
        if sum(t.state == TrialState.COMPLETE for t in trials) >= done and (
            not mid_trial or (running and running[-1].intermediate_values)
        ):
            return
    raise AssertionError(f"the sweep did not reach {done} complete trials in {deadline_s} s")


def one_error_line(result: subprocess.CompletedProcess, prefix: str) -> str:
    assert result.returncode == 2, (result.returncode, result.stderr[-3000:])
    assert "Traceback" not in result.stdout + result.stderr
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith(prefix), result.stderr[-3000:]
    return last


def test_tally_sees_lost_doubled_off_grid_and_running_trials() -> None:
    """The counts the sweep tests assert on, on a study built by hand: of a 2 x 2 grid, one point is never run,
    one is counted twice, one trial is off the grid, one still RUNNING and one discarded (not counted)."""
    args = ["model.learning_rate=choice(0.01,0.02)", "model.hidden=choice([5],[10])"]
    grid = grid_points(args)
    assert grid == {(("model.hidden", h), ("model.learning_rate", lr)) for h in ("[5]", "[10]") for lr in (0.01, 0.02)}
    study = optuna.create_study()
    dist = {
        "model.learning_rate": optuna.distributions.CategoricalDistribution((0.01, 0.02, 0.05)),
        "model.hidden": optuna.distributions.CategoricalDistribution(("[5]", "[10]")),
    }

    def add(lr: float, hidden: str, state: TrialState = TrialState.COMPLETE, **attrs: str) -> None:
        value = None if state in (TrialState.RUNNING, TrialState.FAIL) else 1.0
        params = {"model.learning_rate": lr, "model.hidden": hidden}
        trial = optuna.trial.create_trial(params=params, distributions=dist, value=value, state=state, user_attrs=attrs)
        study.add_trial(trial)

    add(0.01, "[5]")
    add(0.01, "[5]")  # the same point twice
    add(0.02, "[5]", TrialState.FAIL)  # a failed trial counts (it ran)
    add(0.05, "[10]")  # off the grid
    add(0.01, "[10]", TrialState.RUNNING)
    add(0.02, "[10]", TrialState.FAIL, discarded="interrupted")  # marked FAIL by an interrupt: not counted
    counts = tally(study, grid)
    assert counts == {"expected": 4, "counted": 4, "lost": 2, "counted_twice": 1, "off_grid": 1, "running": 1}


# ---------------------------------------------------------------------------------------------- SIGKILL mid-trial
KILL_GRID = [
    *ANN,
    "model.epochs=500",
    "model.learning_rate=choice(0.01,0.02,0.03,0.05)",
    "model.hidden=choice([5],[10])",
    *GRID,
    "hydra.sweeper.n_trials=100",
]


@pytest.mark.slow
def test_sigkill_mid_trial_then_resume_keeps_every_trial_once(tmp_path: Path) -> None:
    url = sqlite(tmp_path / "sweep" / "optuna.db")
    process = sweep(tmp_path, *KILL_GRID, wait=False)
    try:
        wait_for(url, done=2)
    finally:
        process.send_signal(signal.SIGKILL)
        process.communicate()
    killed = [t for t in load(url).trials if t.state == TrialState.RUNNING]
    before = {t.number: (t.params, t.value) for t in load(url).trials if t.state == TrialState.COMPLETE}
    # Killed inside a trial: usually after it reported epochs, but the next trial may have just started when the
    # signal lands (wait_for saw the previous one mid-training), so its intermediate values may still be empty.
    assert len(killed) == 1 and len(before) >= 2
    assert not (Path(killed[0].user_attrs.get("job_dir", tmp_path / "none")) / "metrics.json").exists()

    result = sweep(tmp_path, *KILL_GRID)
    study = load(url)
    counts = tally(study, grid_points(KILL_GRID))  # measured on the storage, then asserted
    reliability_counts(
        sigkills=1,
        kill_trials_expected=counts["expected"],
        kill_trials_counted=counts["counted"],
        trials_lost=counts["lost"],
        trials_counted_twice=counts["counted_twice"],
    )
    ok(result)
    assert counts == {"expected": 8, "counted": 8, "lost": 0, "counted_twice": 0, "off_grid": 0, "running": 0}
    done = counted(study)
    assert all(t.state == TrialState.COMPLETE for t in done)
    assert {t.number: (t.params, t.value) for t in done if t.number in before} == before  # kept as they were
    interrupted = [t for t in study.trials if "discarded" in t.user_attrs]
    assert [t.number for t in interrupted] == [killed[0].number]
    assert interrupted[0].state == TrialState.FAIL and interrupted[0].user_attrs["discarded"].startswith("interrupted")
    assert point(killed[0]) in {point(t) for t in done}  # its grid point was run again, once
    for trial in done:
        assert (Path(trial.user_attrs["job_dir"]) / "metrics.json").is_file()
    assert "trials 8/8" in result.stderr


# ---------------------------------------------------------------------------------------------- Ctrl-C mid-trial
INTERRUPTED = "interrupted: {n} running trial{s} marked FAIL (interrupted); re-run the same command to resume"
POPULATION = [
    *ANN,
    "model.epochs=5000",
    "trial.report_every=50",
    "model.learning_rate=choice(0.01,0.02)",
    "model.hidden=choice([5],[10])",
    *GRID,
    "hydra.sweeper.population=true",
    "hydra.sweeper.n_jobs=4",
]


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["one job per trial", "population", "population, early"])
def test_ctrl_c_is_one_line_exit_130_and_a_rerun_resumes(tmp_path: Path, mode: str) -> None:
    """SIGINT (Ctrl-C) mid-trial (or, "early", while the population job prepares its trials): one line, exit 130,
    no traceback, the running trials FAIL "interrupted" (not counted), and the same command runs them again and
    completes the grid, each point once."""
    url = sqlite(tmp_path / "sweep" / "optuna.db")
    args, running = (KILL_GRID, 1) if mode == "one job per trial" else (POPULATION, 4)
    # no periodic progress line (every 30 s without a terminal) on a loaded machine: the interruption is line 2
    process = sweep(tmp_path, *args, "hydra.sweeper.progress_every=3600", wait=False)
    first = ""
    try:
        if mode.endswith("early"):
            first = process.stderr.readline()  # the sweeper's first line: the job starts right after it
            time.sleep(0.3)
        else:
            wait_for(url, done=2 if running == 1 else 0)
    finally:
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=120)
    err = first + err
    assert process.returncode == 130, err[-3000:]
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert lines[0].startswith("study 'app' in sqlite:///") and len(lines) == 2, err
    assert lines[-1].startswith(INTERRUPTED.format(n=running, s="s" * (running != 1)) + "; ")
    missing = len(grid_points(args)) - len(counted(load(url)))
    assert (
        lines[-1].split("; ")[-1].startswith(f"{missing} of the grid's {len(grid_points(args))} points still missing")
    )
    study = load(url)
    assert not [t for t in study.trials if t.state == TrialState.RUNNING]
    interrupted = [t for t in study.trials if "discarded" in t.user_attrs]
    assert len(interrupted) == running
    assert all(t.state == TrialState.FAIL for t in interrupted)
    assert all(t.user_attrs["fail_reason"].startswith("interrupted") for t in interrupted)

    result = sweep(tmp_path, *args)
    study = load(url)
    counts = tally(study, grid_points(args))  # measured on the storage, then asserted
    reliability_counts(
        sigints=1,
        sigint_trials_interrupted=len(interrupted),
        sigint_trials_counted=counts["counted"],
        trials_lost=counts["lost"],
        trials_counted_twice=counts["counted_twice"],
    )
    ok(result)
    n = 8 if running == 1 else 4
    assert counts == {"expected": n, "counted": n, "lost": 0, "counted_twice": 0, "off_grid": 0, "running": 0}
    done = counted(study)
    assert all(t.state == TrialState.COMPLETE for t in done)
    assert {point(t) for t in interrupted} <= {point(t) for t in done}
    assert result.stderr.strip().splitlines()[-1].startswith(f"trials {n}/{n} done")


# ---------------------------------------------------------------------------------------------- concurrent workers
@pytest.mark.slow
@pytest.mark.parametrize(("workers", "n_jobs"), [(2, 2), (3, 1)])
def test_concurrent_workers_share_one_grid(tmp_path: Path, workers: int, n_jobs: int) -> None:
    """Two or three sweepers started at once on a fresh storage (they race to create the study), asking one or two
    trials per batch: together they run the 3 x 3 grid, each point once."""
    args = [
        *ANN,
        "model.epochs=60",
        "model.learning_rate=choice(0.01,0.02,0.05)",
        "model.hidden=choice([4],[6],[8])",
        *GRID,
        "hydra.sweeper.n_trials=100",
        f"hydra.sweeper.n_jobs={n_jobs}",
    ]
    processes = [sweep(tmp_path, *args, wait=False) for _ in range(workers)]  # all start on a fresh storage
    ended = [(process.communicate(timeout=300)[1], process.returncode) for process in processes]
    study = load(sqlite(tmp_path / "sweep" / "optuna.db"))
    counts = tally(study, grid_points(args))  # measured on the storage, then asserted
    reliability_counts(
        concurrent_workers=workers,
        concurrent_trials_expected=counts["expected"],
        concurrent_trials_counted=counts["counted"],
        trials_lost=counts["lost"],
        trials_counted_twice=counts["counted_twice"],
    )
    for err, returncode in ended:
        assert returncode == 0, err[-3000:]
        assert "Traceback" not in err
    assert counts == {"expected": 9, "counted": 9, "lost": 0, "counted_twice": 0, "off_grid": 0, "running": 0}
    done = counted(study)
    assert all(t.state == TrialState.COMPLETE for t in done)
    assert all(t.user_attrs["discarded"].startswith("surplus") for t in study.trials if "discarded" in t.user_attrs)
    assert len({t.user_attrs["job_dir"] for t in done}) == 9


# ---------------------------------------------------------------------------------------------- unwritable output
def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def stored(tmp_path: Path) -> Path:
    """A study with one finished trial, in a storage outside the sweep folder."""
    db = tmp_path / "store" / "optuna.db"
    ok(
        sweep(
            tmp_path,
            *ANN,
            "model.epochs=20",
            "model.learning_rate=choice(0.01,0.02)",
            *GRID,
            "hydra.sweeper.n_trials=1",
            f"hydra.sweeper.storage={sqlite(db)}",
        )
    )
    return db


@pytest.mark.slow
def test_sweep_folder_that_cannot_be_created(tmp_path: Path, stored: Path) -> None:
    (tmp_path / "plain_file").write_text("not a folder")
    digest = _digest(stored)
    result = sweep(
        tmp_path,
        *ANN,
        "model.epochs=20",
        "model.learning_rate=choice(0.01,0.02)",
        *GRID,
        "hydra.sweeper.n_trials=2",
        f"hydra.sweeper.storage={sqlite(stored)}",
        sweep_dir=tmp_path / "plain_file" / "sweep",
    )
    line = one_error_line(result, "error: hydra.sweep.dir: cannot create ")
    assert line.endswith(f"{tmp_path / 'plain_file'} is not a folder") and len(result.stderr.strip().splitlines()) == 1
    assert _digest(stored) == digest
    reliability_counts(unwritable_outputs=1)


@pytest.mark.slow
def test_job_folder_that_cannot_be_created(tmp_path: Path, stored: Path) -> None:
    """The sweep folder is fine but the next job's folder is taken by a file (as a full or read-only disk would
    refuse it): a clear error, the trial freed again, and a re-run completes the study."""
    (tmp_path / "sweep").mkdir(exist_ok=True)
    (tmp_path / "sweep" / "1").write_text("in the way")  # trial #1's job folder
    args = [
        *ANN,
        "model.epochs=20",
        "model.learning_rate=choice(0.01,0.02)",
        *GRID,
        "hydra.sweeper.n_trials=2",
        f"hydra.sweeper.storage={sqlite(stored)}",
    ]
    one_error_line(sweep(tmp_path, *args), f"error: hydra.sweep.dir: cannot write {tmp_path / 'sweep' / '1'}")
    study = load(sqlite(stored))
    assert len(counted(study)) == 1 and all(t.state != TrialState.RUNNING for t in study.trials)
    (tmp_path / "sweep" / "1").unlink()
    result = sweep(tmp_path, *args)
    counts = tally(load(sqlite(stored)), grid_points(args))
    reliability_counts(unwritable_outputs=1, trials_lost=counts["lost"], trials_counted_twice=counts["counted_twice"])
    ok(result)
    assert counts == {"expected": 2, "counted": 2, "lost": 0, "counted_twice": 0, "off_grid": 0, "running": 0}


def test_run_folder_that_cannot_be_created(tmp_path: Path) -> None:
    (tmp_path / "plain_file").write_text("not a folder")
    result = subprocess.run(
        [str(BIN / "retarget-lab"), f"hydra.run.dir={tmp_path / 'plain_file' / 'run'}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 2
    assert result.stderr.splitlines() == [
        f"error: hydra.run.dir: cannot create {tmp_path / 'plain_file' / 'run'}: {tmp_path / 'plain_file'} "
        "is not a folder"
    ]


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes into read-only folders anyway")
def test_read_only_run_folder(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        result = subprocess.run(
            [str(BIN / "retarget-lab"), f"hydra.run.dir={locked / 'run'}"],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=300,
        )
    finally:
        locked.chmod(0o755)
    assert result.returncode == 2
    assert result.stderr.splitlines() == [
        f"error: hydra.run.dir: cannot create {locked / 'run'}: {locked} is not writable"
    ]


# ---------------------------------------------------------------------------------------------- storage goes away
@pytest.mark.slow
def test_storage_that_goes_away_mid_sweep(tmp_path: Path) -> None:
    """A journal storage whose folder disappears while a trial trains (an unmounted share): one clear error line;
    once the folder is back, the stored trials are intact and a re-run completes the grid."""
    store, away = tmp_path / "store", tmp_path / "store_away"
    journal = store / "journal.log"
    args = [
        *ANN,
        "model.epochs=400",
        "model.learning_rate=choice(0.01,0.02,0.03)",
        "model.hidden=choice([5],[10])",
        *GRID,
        "hydra.sweeper.n_trials=100",
        f"hydra.sweeper.storage=journal:{journal}",
    ]

    def storage() -> optuna.storages.JournalStorage:
        return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(journal)))

    process = sweep(tmp_path, *args, wait=False)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            time.sleep(0.2)
            if journal.exists():
                try:
                    trials = load(storage()).trials
                except KeyError:
                    continue
                if sum(t.state == TrialState.COMPLETE for t in trials) >= 2:
                    break
        store.rename(away)
        _, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    result = subprocess.CompletedProcess(process.args, process.returncode, "", err)
    line = one_error_line(result, "error: hydra.sweeper.storage: lost journal:")
    assert "re-run the same command to resume" in line  # then, if the storage still reads, what is missing
    away.rename(store)

    before = {t.number: (t.params, t.value) for t in load(storage()).trials if t.state == TrialState.COMPLETE}
    assert len(before) >= 2
    result = sweep(tmp_path, *args)
    study = load(storage())
    counts = tally(study, grid_points(args))  # measured on the storage, then asserted
    reliability_counts(storage_losses=1, trials_lost=counts["lost"], trials_counted_twice=counts["counted_twice"])
    ok(result)
    assert counts == {"expected": 6, "counted": 6, "lost": 0, "counted_twice": 0, "off_grid": 0, "running": 0}
    done = counted(study)
    assert all(t.state == TrialState.COMPLETE for t in done)
    assert {t.number: (t.params, t.value) for t in done if t.number in before} == before


# ---------------------------------------------------------------------------------------------- divergence
@pytest.mark.slow
def test_diverging_network_fails_its_trial_and_the_sweep_goes_on(tmp_path: Path) -> None:
    args = [*ANN, "model.epochs=100", "model.learning_rate=choice(0.01,100)", "model.hidden=choice([5],[10])", *GRID]
    result = sweep(tmp_path, *args)  # the default max_failure_rate, 0.5, lets 2 of 4 fail
    study = load(sqlite(tmp_path / "sweep" / "optuna.db"))
    counts = tally(study, grid_points(args))
    trials = counted(study)
    diverged = [t for t in trials if t.params["model.learning_rate"] == 100]
    reliability_counts(diverging_trials=len(diverged), trials_lost=counts["lost"])
    ok(result)
    assert counts == {"expected": 4, "counted": 4, "lost": 0, "counted_twice": 0, "off_grid": 0, "running": 0}
    assert len(diverged) == 2
    for t in diverged:
        assert t.state == TrialState.FAIL
        assert t.user_attrs["fail_reason"].startswith("RetargetError: model.learning_rate: training diverged to NaN")
        assert not (Path(t.user_attrs["job_dir"]) / "metrics.json").exists()
    for t in trials:
        if t not in diverged:
            assert t.state == TrialState.COMPLETE and t.value is not None
            assert (Path(t.user_attrs["job_dir"]) / "metrics.json").is_file()
