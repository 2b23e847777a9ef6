"""Sweeps that survive their storage: a trial whose job hits a full disk is not a trial that ran (it runs again
on resume, and the last line names the grid points still missing), and a SQLite storage that cannot grow (a
real write limit on the sweeper process, so SQLite's own writes fail: "database or disk is full") stops the
sweep with one line, exit 2, and the same command then completes the grid, each point once.

The job side's full disk is injected (tests/fixtures/diskfull.py: OSError(ENOSPC) inside the job's atomic
writes); the SQLite one is real (RLIMIT_FSIZE set on the running sweeper with prlimit: EFBIG from write(2))."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState
from test_reliability_sweeps import (
    ANN,
    GRID,
    counted,
    grid_points,
    load,
    ok,
    one_error_line,
    point,
    reliability_counts,
    sqlite,
    sweep,
    tally,
    wait_for,
)

from retarget_lab.sweep.ledger import environment_fault

ROOT = Path(__file__).resolve().parents[2]
MAIN = "import sys, diskfull; from retarget_lab.cli.app import main; main()"
POINTS = ["model.learning_rate=choice(0.01,0.02)", "model.hidden=choice([5],[10])"]


def full_disk_sweep(cwd: Path, jobs: str, *args: str) -> subprocess.CompletedProcess:
    """The real app, with the job folders named in `jobs` on a "full disk" (tests/fixtures/diskfull.py)."""
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    env |= {"PYTHONPATH": str(ROOT / "tests" / "fixtures"), "DISKFULL_JOBS": jobs}
    command = [sys.executable, "-c", MAIN, "-m", "hydra/sweeper=retarget_optuna", f"hydra.sweep.dir={cwd / 'sweep'}"]
    return subprocess.run([*command, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_environment_faults_are_told_from_a_trials_own_failures() -> None:
    import errno

    from retarget_lab.errors import RetargetError

    for code in (errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EROFS, errno.EFBIG):
        assert environment_fault(OSError(code, os.strerror(code))) == errno.errorcode[code]
        try:  # atomic_write's RetargetError, raised while handling the OSError
            try:
                raise OSError(code, os.strerror(code), "/x")
            except OSError as err:
                raise RetargetError("/x", f"cannot write: {err.strerror}") from None
        except RetargetError as err:
            assert environment_fault(err) == errno.errorcode[code]
            assert environment_fault(RetargetError("/x", str(err.problem))) == errno.errorcode[code]  # pickled
    for own in (
        OSError(errno.ENOENT, "No such file or directory"),
        PermissionError(errno.EACCES, "Permission denied"),
        RetargetError("session.yaml", "File too large: 9 GB, at most 1 GB"),  # a reader's bound, not the disk
        ValueError("No space left on device"),  # a bare text is no errno
        RuntimeError("training diverged"),
    ):
        assert environment_fault(own) is None


@pytest.mark.slow
@pytest.mark.parametrize(
    ("mode", "full"),
    [("one job per trial", "1"), ("population, one trial", "trial_1"), ("population, whole job", "batch_2")],
)
def test_trials_that_hit_a_full_disk_run_again_on_resume(tmp_path: Path, mode: str, full: str) -> None:
    args = [*ANN, "model.epochs=10", *POINTS, *GRID]
    if mode.startswith("population"):
        args += ["hydra.sweeper.population=true", "hydra.sweeper.n_jobs=2"]
    url = sqlite(tmp_path / "sweep" / "optuna.db")
    line = one_error_line(full_disk_sweep(tmp_path, full, *args), "error: ")
    assert "No space left on device" in line and "re-run the same command" in line, line
    study = load(url)
    freed = [t for t in study.trials if "discarded" in t.user_attrs]
    assert freed and all(t.state == TrialState.FAIL for t in freed)
    assert all("ENOSPC" in t.user_attrs["discarded"] for t in freed)
    missing = grid_points(args) - {point(t) for t in counted(study)}
    assert {point(t) for t in freed} <= missing
    assert line.split("; ")[-1].startswith(f"{len(missing)} of the grid's 4 points still missing: ")
    for p in missing:  # each named as key=value pairs (at most 3 listed, then "and N more")
        named = " ".join(f"{k}={dict(p)[k]}" for k in ("model.learning_rate", "model.hidden"))  # the params' order
        assert named in line or len(missing) > 3, (named, line)

    result = sweep(tmp_path, *args)  # the disk has room again: the same command
    counts = tally(load(url), grid_points(args))
    reliability_counts(full_disk_trials_freed=len(freed), trials_lost=counts["lost"])
    ok(result)
    assert counts == {"expected": 4, "counted": 4, "lost": 0, "counted_twice": 0, "off_grid": 0, "running": 0}
    assert all(t.state == TrialState.COMPLETE for t in counted(load(url)))
    assert "still missing" not in result.stderr.strip().splitlines()[-1]


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(resource, "prlimit"), reason="needs Linux prlimit")
def test_sqlite_that_cannot_grow_mid_sweep_then_resume(tmp_path: Path) -> None:
    """RLIMIT_FSIZE = the SQLite file's size, set on the running sweeper: SQLite's next page fails for real."""
    db = tmp_path / "sweep" / "optuna.db"
    args = [
        *ANN,
        "model.epochs=300",
        "trial.report_every=1",
        "model.learning_rate=choice(0.01,0.02,0.03)",
        "model.hidden=choice([5],[10])",
        *GRID,
    ]
    process = sweep(tmp_path, *args, wait=False)
    try:
        wait_for(sqlite(db), done=2)
        size = db.stat().st_size
        resource.prlimit(process.pid, resource.RLIMIT_FSIZE, (size, size))
        _, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGKILL)
            process.communicate()
    result = subprocess.CompletedProcess(process.args, process.returncode, "", err)
    line = one_error_line(result, "error: hydra.sweeper.storage: ")
    assert "re-run the same command" in line and ("full" in line or "disk" in line), line
    before = {t.number: (t.params, t.value) for t in load(sqlite(db)).trials if t.state == TrialState.COMPLETE}
    assert len(before) >= 2

    time.sleep(0.1)
    result = sweep(tmp_path, *args)
    study = load(sqlite(db))
    counts = tally(study, grid_points(args))
    reliability_counts(sqlite_full=1, trials_lost=counts["lost"], trials_counted_twice=counts["counted_twice"])
    ok(result)
    assert counts == {"expected": 6, "counted": 6, "lost": 0, "counted_twice": 0, "off_grid": 0, "running": 0}
    done = counted(study)
    assert {t.number: (t.params, t.value) for t in done if t.number in before} == before


optuna.logging.set_verbosity(optuna.logging.WARNING)
