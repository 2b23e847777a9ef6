"""One run per run dir: a second run into a hydra.run.dir that holds a finished run, or a run still going (an
flock), stops with one line and exit 2 and leaves the first run's files alone; overwrite=true replaces a
finished run (its old result files removed first, so nothing of it mixes with the new run)."""

from __future__ import annotations

import fcntl
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import BIN, ROOT, run_cli

FAST = ["model.shape_search=false"]


@pytest.mark.slow
def test_a_finished_run_is_not_mixed_with_a_second(tmp_path) -> None:
    out = tmp_path / "run"
    first = run_cli("retarget-lab", f"hydra.run.dir={out}", *FAST)
    assert first.returncode == 0, first.stderr[-2000:]
    metrics = (out / "metrics.json").read_text()
    again = run_cli("retarget-lab", f"hydra.run.dir={out}", "model.kernel=linear")
    assert again.returncode == 2
    assert again.stderr.splitlines() == [
        f"error: hydra.run.dir: {out} holds a finished run; choose another folder or pass overwrite=true"
    ]
    assert (out / "metrics.json").read_text() == metrics
    # overwrite=true: the new run's files only (the first run wrote no shape_search.csv; this one does)
    third = run_cli("retarget-lab", f"hydra.run.dir={out}", "overwrite=true", "model.kernel=gaussian")
    assert third.returncode == 0, third.stderr[-2000:]
    assert json.loads((out / "config.json").read_text())["model"]["kernel"] == "gaussian"
    assert (out / "shape_search.csv").is_file()
    replaced = run_cli("retarget-lab", f"hydra.run.dir={out}", "overwrite=true", *FAST)
    assert replaced.returncode == 0 and not (out / "shape_search.csv").exists()


def _locked(path: Path) -> bool:
    if not path.exists():
        return False
    with open(path, "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(f, fcntl.LOCK_UN)
        return False


@pytest.mark.slow
def test_a_run_still_going_stops_the_second_even_with_overwrite(tmp_path) -> None:
    out = tmp_path / "run"
    args = ["model=ann", "model.epochs=4000", "model.hidden=[25,25]"]
    running = subprocess.Popen(
        [str(BIN / "retarget-lab"), f"hydra.run.dir={out}", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not _locked(out / ".runlock"):
            assert running.poll() is None and time.monotonic() < deadline, "the first run never took its lock"
            time.sleep(0.1)
        second = run_cli("retarget-lab", f"hydra.run.dir={out}", "overwrite=true", *FAST)
        assert second.returncode == 2
        assert second.stderr.splitlines() == [f"error: hydra.run.dir: {out} is in use by a run still going"]
        assert running.wait(timeout=300) == 0
    finally:
        running.kill()
    config = json.loads((out / "config.json").read_text())
    assert config["model"]["name"] == "ann" and (out / "curves.parquet").is_file()  # the first run's files only
    assert not (out / "shape_search.csv").exists()


# ---------------------------------------------------------------------------------------------- claimed before Hydra
def _hydra_files(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((out / ".hydra").glob("*.yaml"))}


def _first_run_files(out: Path) -> dict[str, bytes]:
    """What a first run left in OUT/.hydra (its config and overrides: the second run must not rewrite them)."""
    (out / ".hydra").mkdir(parents=True)
    (out / ".hydra" / "config.yaml").write_text("model:\n  name: ann\n")
    (out / ".hydra" / "overrides.yaml").write_text("- model=ann\n")
    (out / "app.log").write_text("the first run's log\n")
    return _hydra_files(out) | {"app.log": (out / "app.log").read_bytes()}


HOLD = (  # a second process that holds the run's lock, as a run still going does
    "import fcntl, sys, time\nf = open(sys.argv[1], 'a')\nfcntl.flock(f, fcntl.LOCK_EX)\n"
    "print('held', flush=True)\ntime.sleep(120)\n"
)


@pytest.mark.parametrize("spelling", ["literal", "interpolated"])
def test_a_refused_second_run_rewrites_nothing(tmp_path, spelling) -> None:
    """A run still going (a second process holds OUT/.runlock) or a finished one: the refused run leaves OUT's
    .hydra/*.yaml and log byte for byte as they were (Hydra wrote them before the lock was taken, before). The
    dir spelled out or through an interpolation (which the command-line check cannot see)."""
    out = tmp_path / "run"
    before = _first_run_files(out)
    run_dir = str(out) if spelling == "literal" else "${oc.env:RUN_DIR}"
    env = {"RUN_DIR": str(out)}
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out / ".runlock")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"
        busy = run_cli("retarget-lab", f"hydra.run.dir={run_dir}", "overwrite=true", *FAST, env=env, timeout=120)
    finally:
        holder.kill()
        holder.wait()
    assert busy.returncode == 2, busy.stderr[-2000:]
    assert busy.stderr.splitlines() == [f"error: hydra.run.dir: {out} is in use by a run still going"]
    assert _hydra_files(out) | {"app.log": (out / "app.log").read_bytes()} == before
    (out / "metrics.json").write_text('{"objective": 0.1}\n')  # now a finished run
    done = run_cli("retarget-lab", f"hydra.run.dir={run_dir}", *FAST, env=env, timeout=120)
    assert done.returncode == 2, done.stderr[-2000:]
    assert done.stderr.splitlines() == [
        f"error: hydra.run.dir: {out} holds a finished run; choose another folder or pass overwrite=true"
    ]
    assert _hydra_files(out) | {"app.log": (out / "app.log").read_bytes()} == before
    assert sorted(p.name for p in out.iterdir()) == [".hydra", ".runlock", "app.log", "metrics.json"]


def _fifo(path: Path) -> None:
    os.mkfifo(path)


def _socket(path: Path) -> None:
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(path))
    sock.close()


@pytest.mark.parametrize(
    "make, kind",
    [
        (_fifo, "a FIFO"),
        (lambda p: p.mkdir(), "a folder"),
        (lambda p: p.symlink_to("/dev/null"), "a symbolic link"),
        (lambda p: p.symlink_to(p.parent / "elsewhere"), "a symbolic link"),
        (_socket, "a socket or device"),
    ],
)
def test_a_runlock_that_is_not_a_regular_file_is_refused(tmp_path, make, kind) -> None:
    """A FIFO as OUT/.runlock used to hang the run (open() waits for a reader), a folder to be a traceback."""
    out = tmp_path / "run"
    out.mkdir()
    make(out / ".runlock")
    proc = run_cli("retarget-lab", f"hydra.run.dir={out}", *FAST, timeout=60)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert proc.stderr.splitlines() == [
        f"error: hydra.run.dir: {out / '.runlock'} is not a regular file ({kind}); remove it"
    ]
    assert sorted(p.name for p in out.iterdir() if p.name != "elsewhere") == [".runlock"]  # no .hydra, no log
