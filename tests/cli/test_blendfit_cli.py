"""blendfit through the console scripts: a run, a session folder, and a take retargeted with its temporal term."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pandas as pd
import pytest

from retarget_lab.io.model_files import load_retargeter
from retarget_lab.io.takes import read_take


def _run(*args: str, cwd) -> subprocess.CompletedProcess:
    done = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    return done


@pytest.mark.slow
def test_blendfit_runs_on_a_session_folder_and_retargets_a_take(tmp_path):
    _run("retarget-lab-export-session", "session", cwd=tmp_path)
    _run("retarget-lab", "data=session", "data.path=session", "model=blendfit", "hydra.run.dir=run", cwd=tmp_path)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["model"] == "blendfit" and metrics["reprojection_forward"] == "blendfit"
    assert all(metrics["reprojection_mm"][s]["overall"] > 0 for s in ("train", "val", "test"))
    take = next((tmp_path / "session" / "takes").glob("*.c3d"))
    _run("retarget-lab-retarget", "run/model", str(take), "--out", "out/weights.csv", "--no-clip", cwd=tmp_path)
    weights = pd.read_csv(tmp_path / "out" / "weights.csv")
    rt = load_retargeter(tmp_path / "run" / "model")
    shapes = list(rt.layout.shape_names)
    got = weights[shapes].to_numpy(float)
    assert np.nanmin(got) >= 0 and np.nanmax(got) <= 1  # bounded without the CLI's clip
    labels, positions = read_take(take)[:2]
    alone = rt.predict(positions[:, [labels.index(m) for m in rt.layout.marker_names]])  # frames on their own
    rows = np.isfinite(got).all(axis=1) & np.isfinite(alone).all(axis=1)
    steps = lambda w: np.abs(np.diff(w[rows], axis=0)).mean()  # noqa: E731
    assert steps(got) < steps(alone)  # the temporal pull across frames smooths the take
