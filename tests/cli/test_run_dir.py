"""One run per run dir: a second run into a hydra.run.dir that holds a finished run, or a run still going (an
flock), stops with one line and exit 2 and leaves the first run's files alone; overwrite=true replaces a
finished run (its old result files removed first, so nothing of it mixes with the new run)."""

from __future__ import annotations

import fcntl
import json
import subprocess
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
