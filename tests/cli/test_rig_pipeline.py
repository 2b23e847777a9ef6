"""The full path on a real rig: build a capture session from the packed ICT-FaceKit rig and the Live Link Face
performance (retarget_lab.data.rig_asset, no shared data needed), train the project's pipeline, save it, export a take
to C3D and retarget it with the CLI."""

import json

import numpy as np
import pandas as pd
import pytest
from helpers import run_cli

from retarget_lab.experiments.run import run_experiment
from retarget_lab.io import save_session
from retarget_lab.io.model_files import save_retargeter


@pytest.fixture(scope="module")
def rig_session():
    from retarget_lab.data.rig_session import load_rig_session

    return load_rig_session("ict", "alex_rom_3", seed=0)


@pytest.mark.slow
@pytest.mark.parametrize("model", [{"name": "rbfn"}, {"name": "ann", "hidden": [20], "epochs": 1500}])
def test_trained_pipeline_beats_the_mean_in_every_region(rig_session, model):
    m = run_experiment(rig_session, model=model).metrics
    for region in [*rig_session.regions, "overall"]:
        assert m["mse"]["test"][region] < m["baseline_mse"]["test"][region], (region, m["mse"]["test"])


@pytest.mark.slow
def test_train_save_export_retarget(tmp_path, rig_session):
    result = run_experiment(rig_session, model={"name": "rbfn"})
    model_dir = save_retargeter(result.retargeter, tmp_path / "model", meta={"units": "mm", "rate": rig_session.rate})
    save_session(rig_session, tmp_path / "session")
    take = next(iter(rig_session.takes))
    out = tmp_path / "out" / "weights.csv"
    proc = run_cli(
        "retarget-lab-retarget", str(model_dir), str(tmp_path / "session" / "takes" / f"{take}.c3d"), "--out", str(out)
    )
    assert proc.returncode == 0, proc.stderr
    weights = pd.read_csv(out)
    truth = rig_session.meta["truth"][take]
    assert len(weights) == len(truth) == len(rig_session.takes[take])
    predicted = weights[list(rig_session.shape_names)].to_numpy()
    ok = np.isfinite(predicted).all(axis=1)
    assert ok.mean() > 0.8  # only frames flagged for occlusion are empty
    flagged = weights[[c for c in weights.columns if c.startswith(("unstable", "missing_"))]].any(axis=1)
    assert (~ok <= flagged.to_numpy()).all()  # every empty frame is flagged
    mse = np.mean((predicted[ok] - truth[ok]) ** 2)
    mean_pose = rig_session.labelled("train")[1].mean(axis=0)
    baseline = np.mean((mean_pose - truth[ok]) ** 2)
    assert mse < 0.6 * baseline, (mse, baseline)
    assert json.loads(out.with_suffix(".json").read_text())["shape_names"] == list(rig_session.shape_names)
