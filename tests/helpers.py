"""Helpers the tests share: the checkout's paths, running a console script as a user would, small sessions.

On the import path through `pythonpath = ["tests"]` (pyproject.toml), so any test folder imports them as
`from helpers import ...`. conftest.py keeps only the fixtures."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import optuna
import pandas as pd

from retarget_lab.pipeline.session import CaptureSession

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests"
# The workspace's raw third-party files (OBJ rig, CSV take); RETARGET_LAB_SHARED=EMPTY_DIR hides them, as on a fresh
# clone: the packed rig (data.rig_asset) is all the rig tests need, only comparisons with the raw files skip.
SHARED_DATA = Path(os.environ.get("RETARGET_LAB_SHARED") or ROOT.parent / "shared") / "data"
BIN = Path(sys.executable).parent


def run_cli(*args: str, cwd: Path | None = None, env: dict | None = None, timeout: float = 300):
    """Run one of the project's console scripts as a user would, returning the CompletedProcess."""
    full_env = {**os.environ, "PYTHONPATH": str(TESTS / "fixtures"), **(env or {})}
    full_env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run(
        [str(BIN / args[0]), *args[1:]],
        cwd=cwd or ROOT,
        env=full_env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def small_session(n_markers: int = 7, rate: float = 90.0) -> CaptureSession:
    """Any marker count, shape set, region names and rate: 3 rigid markers, regions "top" and "bottom"."""
    rng = np.random.default_rng(0)
    markers = [f"mk{i}" for i in range(n_markers)]
    regions = {m: ("rigid" if i < 3 else "top" if i % 2 else "bottom") for i, m in enumerate(markers)}
    shapes = ["smile", "frown", "blink_L"]
    takes = {"b_take": rng.normal(0, 50, (30, n_markers, 3)), "a_take": rng.normal(0, 50, (12, n_markers, 3))}
    takes["b_take"][5:9, 4] = np.nan
    labels = pd.DataFrame(
        {"take": ["b_take", "a_take", "b_take"], "frame": [0, 11, 7], "split": ["train", "val", "train"]}
    )
    for s in shapes:
        labels[s] = rng.uniform(0, 1, len(labels))
    return CaptureSession(
        markers,
        markers[:3],
        regions,
        shapes,
        {"smile": "bottom", "frown": "bottom", "blink_L": "top"},
        takes,
        labels,
        rate=rate,
        name="tiny",
    ).validate()


def compact_session() -> CaptureSession:
    """The embedded session (seed 0) with every take cut to its labelled frames plus every 40th frame: the same
    markers, shapes and labels, a few hundred frames in all, so the folder is ~300 kB and loads in milliseconds."""
    from retarget_lab.data.embedded import make_session

    s = make_session(seed=0)
    takes, frame_map = {}, {}
    for take, arr in s.takes.items():
        keep = sorted(set(s.labels.loc[s.labels["take"] == take, "frame"]) | set(range(0, len(arr), 40)))
        takes[take] = arr[keep]
        frame_map[take] = {f: i for i, f in enumerate(keep)}
    labels = s.labels.copy()
    labels["frame"] = [frame_map[t][f] for t, f in zip(labels["take"], labels["frame"])]
    s.takes, s.labels, s.meta = takes, labels.reset_index(drop=True), {}
    return s.validate()


# ---------------------------------------------------------------------------------------------- stored trial rows
# The rows tests/sweeps/test_trial_writes.py and tests/integration/test_cluster.py write with write_trials and compare
# with what Optuna's own setters store.
VALUES = [(0, 0.5), (10, 0.25), (20, math.inf), (30, math.nan), (10, 0.125)]  # step 10 twice: the last wins
ATTRS = [("mse/val/overall", 0.01), ("regions", ["upper"]), ("shape", {"eps": 1.5}), ("mse/val/overall", 0.02)]


def stored_trials(study: optuna.Study) -> list[tuple[dict, dict]]:
    """Each stored trial's (intermediate values, user attrs), read back through a fresh study object."""
    trials = optuna.load_study(study_name=study.study_name, storage=study._storage).get_trials()
    return [(t.intermediate_values, t.user_attrs) for t in trials]


def trial_rows(ids: list[int]) -> tuple[list, list]:
    """The rows `write_trials` takes for these trial ids: VALUES (offset per trial) and ATTRS."""
    values = [(t, step, v + k) for k, t in enumerate(ids) for step, v in VALUES]
    attrs = [(t, key, v) for t in ids for key, v in ATTRS]
    return values, attrs


def assert_same_trials(a: list[tuple[dict, dict]], b: list[tuple[dict, dict]]) -> None:
    """Two `stored_trials` lists are equal, NaN equal to NaN."""
    assert len(a) == len(b)
    for (va, ua), (vb, ub) in zip(a, b):
        assert ua == ub
        assert va.keys() == vb.keys()
        for step in va:
            assert va[step] == vb[step] or (math.isnan(va[step]) and math.isnan(vb[step]))


def as_saved_before_hashes(manifest: dict) -> dict:
    """A model.json as saved before content hashes existed (a model saved before any later check has none
    either): no content_sha256, no sha256 per array."""
    manifest.pop("content_sha256", None)
    for spec in manifest.get("arrays", {}).values():
        spec.pop("sha256", None)
    return manifest
