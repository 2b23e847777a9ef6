"""Outputs a lab can share: every file and folder the commands write gets the mode the umask gives (0644 and 0755
under the usual 022), although they are written through private temporary files and folders (mkstemp, mkdtemp);
curves are Parquet by default (CSV on request), and the sweep tables read only the curve columns they use."""

import os
import stat
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from helpers import BIN, ROOT, run_cli

from retarget_lab.io.run_files import atomic_write, current_umask, shared_mode, write_csv, write_json


def _modes(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): stat.S_IMODE(p.stat().st_mode) for p in [root, *root.rglob("*")]}


def _run(*args: str, cwd: Path, umask: int) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "tests" / "fixtures")}
    done = subprocess.run(
        [str(BIN / args[0]), *args[1:]], cwd=cwd, env=env, capture_output=True, text=True, timeout=300, umask=umask
    )
    assert done.returncode == 0, done.stderr


@pytest.fixture
def umask():
    """Set the process umask for one test, and put the old one back."""
    old = os.umask(0o022)
    os.umask(old)

    def set_mask(mask: int) -> None:
        os.umask(mask)

    yield set_mask
    os.umask(old)


@pytest.mark.slow
@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002])
def test_atomic_writes_follow_the_umask(tmp_path, umask, mask):
    umask(mask)
    assert current_umask() == mask
    write_json(tmp_path / "a" / "m.json", {"x": 1})
    write_csv(tmp_path / "a" / "t.csv", pd.DataFrame({"x": [1.0]}))
    atomic_write(tmp_path / "a" / "b.txt", lambda tmp: tmp.write_text("b"))

    from retarget_lab.data.embedded import make_session
    from retarget_lab.experiments.run import run_experiment
    from retarget_lab.io.model_files import save_retargeter

    save_retargeter(run_experiment(make_session(seed=0), model={"name": "rbfn"}).retargeter, tmp_path / "a" / "model")
    modes = _modes(tmp_path / "a")
    files = {k: v for k, v in modes.items() if (tmp_path / "a" / k).is_file()}
    folders = {k: v for k, v in modes.items() if k not in files}
    assert set(files) == {"m.json", "t.csv", "b.txt", "model/model.json", "model/arrays.npz"}
    assert set(files.values()) == {0o666 & ~mask}, files
    assert set(folders.values()) == {0o777 & ~mask}, folders
    assert shared_mode() == 0o666 & ~mask and shared_mode(directory=True) == 0o777 & ~mask


@pytest.mark.slow
def test_commands_write_0644_under_umask_022(tmp_path):
    """A run (with its model folder), an exported session and a retargeted take, as the console scripts write them
    in a child process whose umask is 022: every file 0644, every folder 0755."""
    _run("retarget-lab", "model=ann", "model.epochs=5", "hydra.run.dir=run", cwd=tmp_path, umask=0o022)
    _run("retarget-lab-export-session", "session", cwd=tmp_path, umask=0o022)
    take = next((tmp_path / "session" / "takes").glob("*.c3d"))
    _run("retarget-lab-retarget", "run/model", str(take), "--out", "out/weights.csv", cwd=tmp_path, umask=0o022)
    modes = _modes(tmp_path)
    del modes["."]
    files = {k: v for k, v in modes.items() if (tmp_path / k).is_file()}
    folders = {k: v for k, v in modes.items() if k not in files}
    expected = [
        "run/metrics.json",
        "run/curves.parquet",
        "run/predictions.csv",
        "run/config.json",
        "run/model/arrays.npz",
        "out/weights.csv",
        "out/apply_weights.py",
        "session/session.yaml",
    ]
    assert set(expected) <= set(files), sorted(files)
    assert {k: v for k, v in files.items() if v != 0o644} == {}
    assert {k: v for k, v in folders.items() if v != 0o755} == {}
    assert np.isfinite(pd.read_csv(tmp_path / "out" / "weights.csv").select_dtypes("number").to_numpy()).any()


@pytest.mark.slow
def test_curves_format_csv_on_request(tmp_path):
    args = ["model=ann", "model.epochs=5", "curves_format=csv", "hydra.run.dir=run"]
    done = run_cli("retarget-lab", *args, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    curves = pd.read_csv(tmp_path / "run" / "curves.csv")
    assert list(curves.columns) == ["epoch", "region", "split", "mse"] and curves["epoch"].max() == 5
    assert not (tmp_path / "run" / "curves.parquet").exists()


def test_bad_curves_format_stops_before_training(tmp_path):
    done = run_cli("retarget-lab", "model=ann", "curves_format=xlsx", "hydra.run.dir=run", cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines()[-1] == "error: curves_format: must be parquet or csv, got 'xlsx'"
    assert not (tmp_path / "run" / "metrics.json").exists()


def test_sweep_tables_read_either_format_compactly(tmp_path, embedded_session):
    """A job's curves.parquet and an older job's curves.csv (with a column the tables do not use) give the same
    rows; the curves table holds categories and int32, not object strings."""
    import optuna
    from optuna.distributions import CategoricalDistribution
    from optuna.trial import TrialState, create_trial

    from retarget_lab.experiments.run import run_experiment
    from retarget_lab.io.run_files import save_result
    from retarget_lab.reports.tables import CURVE_COLUMNS, load_sweep

    result = run_experiment(embedded_session, model={"name": "ann", "hidden": [5], "epochs": 12}, region="upper")
    study = optuna.create_study(study_name="s", storage=f"sqlite:///{tmp_path / 'optuna.db'}")
    for number, fmt in enumerate(("parquet", "csv")):
        job = tmp_path / str(number)
        save_result(result, job, curves_format=fmt)
        if fmt == "csv":
            extra = pd.read_csv(job / "curves.csv").assign(note="ignored")
            extra.to_csv(job / "curves.csv", index=False)
        study.add_trial(
            create_trial(
                state=TrialState.COMPLETE,
                value=result.objective,
                params={"x": "a"},
                distributions={"x": CategoricalDistribution(["a"])},
                user_attrs={"job_dir": str(job)},
            )
        )
    curves = load_sweep(tmp_path).curves
    assert list(curves.columns) == CURVE_COLUMNS and len(curves) == 2 * len(result.curves)
    a, b = (curves[curves["trial"] == n].drop(columns="trial").reset_index(drop=True) for n in (0, 1))
    pd.testing.assert_frame_equal(a, b)
    expected = result.curves.sort_index(axis=1)
    got = a[["epoch", "mse", "region", "split"]].astype({"region": str, "split": str}).sort_index(axis=1)
    np.testing.assert_array_equal(got["mse"].to_numpy(), expected["mse"].to_numpy())
    assert list(got["region"]) == list(expected["region"]) and list(got["split"]) == list(expected["split"])
    assert {c: str(curves[c].dtype) for c in CURVE_COLUMNS} == {
        "study": "category",
        "trial": "int32",
        "region": "category",
        "split": "category",
        "epoch": "int32",
        "mse": "float64",
        "source": "category",
    }
