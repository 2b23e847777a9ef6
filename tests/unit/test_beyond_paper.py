"""The models beyond the paper through the whole framework (experiment, saved models, retarget CLI, the
Hydra app), the GP's uncertainty flags, and the every-frame evaluation with per-frame truth in memory and in a
session folder (docs/beyond_paper.md)."""

import json

import numpy as np
import pandas as pd
import pytest
from helpers import run_cli

from retarget_lab import io
from retarget_lab.cli.retarget import main as retarget_main
from retarget_lab.errors import RetargetError
from retarget_lab.evaluation.every_frame import every_frame_metrics, performance_truth
from retarget_lab.experiments.run import run_experiment
from retarget_lab.io.model_files import load_retargeter, save_retargeter

MODELS = {
    "krr": {"name": "krr"},
    "gp": {"name": "gp", "n_restarts": 0},
    "rbfi": {"name": "rbfi", "smoothings": [0.0, 0.01, 1.0]},
}


@pytest.fixture(scope="module")
def fitted(embedded_session):
    return {name: run_experiment(embedded_session, model=spec) for name, spec in MODELS.items()}


@pytest.mark.parametrize("name", list(MODELS))
def test_a_new_model_saves_and_reloads_to_the_same_predictions(fitted, embedded_session, name, tmp_path):
    result = fitted[name]
    assert result.metrics["model"] == name and set(result.metrics[name]) == {"upper", "eyes", "lower"}
    assert result.metrics["mse"]["test"]["overall"] < result.metrics["baseline_mse"]["test"]["overall"]
    folder = save_retargeter(result.retargeter, tmp_path / "model", meta={"units": "mm"})
    assert "pickle" not in (folder / "model.json").read_text()
    loaded = load_retargeter(folder)
    take = embedded_session.takes["happy"]
    np.testing.assert_array_equal(loaded.predict(take), result.retargeter.predict(take))
    if name == "gp":
        np.testing.assert_array_equal(loaded.predict_std(take), result.retargeter.predict_std(take))


def test_hyper_parameters_come_from_the_training_poses(fitted):
    """KRR and RBFI report the leave-one-out error of their choice, the GP its marginal likelihood; none of them
    looks at the val or test frames (the same fit whatever those frames hold)."""
    assert all(v["selected_by"] == "leave-one-out" and v["loo_mse"] > 0 for v in fitted["krr"].metrics["krr"].values())
    assert all(v["selected_by"] == "leave-one-out" for v in fitted["rbfi"].metrics["rbfi"].values())
    gp = fitted["gp"].metrics["gp"]["eyes"]
    assert gp["selected_by"] == "marginal likelihood" and len(gp["length_scale"]) == 10  # ARD: one per PCA input


def test_the_gp_writes_its_std_per_frame_and_shape(fitted):
    predictions = fitted["gp"].predictions
    assert (predictions["std"] > 0).all()
    assert "std" not in fitted["krr"].predictions.columns
    every = fitted["gp"].metrics["every_frame"]["std"]
    assert 0 < every["mean"] < 1 and 0 < every["within_2std"] <= 1


def test_every_frame_metrics_are_the_mse_over_the_clips(fitted, embedded_session):
    """Computed again by hand: the six clips (not the FACS pose take), every frame with all markers of a region
    visible, and the mean absolute second difference on consecutive predicted frames."""
    rt = fitted["krr"].retargeter
    every = fitted["krr"].metrics["every_frame"]
    assert every["takes"] == ["neutral", "anger", "fear", "sad", "happy", "monologue"]
    preds = [rt.predict(embedded_session.takes[t]) for t in every["takes"]]
    truths = [embedded_session.meta["truth"][t] for t in every["takes"]]
    assert every["n_frames"] == sum(len(t) for t in truths)
    pred, truth = np.concatenate(preds), np.concatenate(truths)
    ok = np.isfinite(pred).all(axis=1)
    assert every["n_predicted"] == ok.sum()
    assert every["mse"]["overall"] == pytest.approx(np.mean((pred[ok] - truth[ok]) ** 2), rel=1e-12)
    d2p, d2t = [], []
    for p, t in zip(preds, truths):
        for i in range(1, len(p) - 1):
            if np.isfinite(p[i - 1 : i + 2]).all():
                d2p.append(np.abs(p[i + 1] - 2 * p[i] + p[i - 1]))
                d2t.append(np.abs(t[i + 1] - 2 * t[i] + t[i - 1]))
    smooth = every["smoothness"]
    assert smooth["n_triples"] == len(d2p)
    assert smooth["pred"] == pytest.approx(np.mean(d2p), rel=1e-12)
    assert smooth["truth"] == pytest.approx(np.mean(d2t), rel=1e-12)
    assert smooth["ratio"] > 1  # marker noise makes the curves jitter more than the truth


def test_which_frames_count(embedded_session):
    parts = performance_truth(embedded_session)
    assert "facs" not in parts and all(mask.all() for _, mask in parts.values())
    # a per-frame split (the rig session's blocks) leaves out the training blocks, even of a take with labels
    import copy

    session = copy.copy(embedded_session)
    split = np.array(["train"] * 100 + ["test"] * (len(session.takes["facs"]) - 100))
    session.meta = {**embedded_session.meta, "splits": {"facs": split}}
    parts = performance_truth(session)
    assert parts["facs"][1].sum() == len(split) - 100
    session.meta = {k: v for k, v in embedded_session.meta.items() if k != "truth"}
    assert performance_truth(session) == {}
    assert every_frame_metrics(None, session, [], None) is None


@pytest.mark.slow
def test_a_session_folder_carries_per_frame_truth(embedded_session, tmp_path):
    folder = io.save_session(embedded_session, tmp_path / "s")
    table = pd.read_csv(folder / "truth" / "happy.csv")
    assert list(table.columns[:2]) == ["frame", "browDownLeft"] and len(table) == len(embedded_session.takes["happy"])
    loaded = io.load_session(folder)
    for take, w in embedded_session.meta["truth"].items():
        np.testing.assert_allclose(loaded.meta["truth"][take], w, rtol=1e-8, atol=1e-12)
    result = run_experiment(loaded, model=MODELS["krr"])
    assert result.metrics["every_frame"]["takes"] == ["neutral", "anger", "fear", "sad", "happy", "monologue"]

    table.loc[:, "split"] = "test"
    table.iloc[:10, -1] = "train"
    table.to_csv(folder / "truth" / "happy.csv", index=False)
    assert io.load_session(folder).meta["splits"]["happy"][:10].tolist() == ["train"] * 10
    table.iloc[:-1].to_csv(folder / "truth" / "happy.csv", index=False)
    with pytest.raises(RetargetError, match=r"happy\.csv: must have one row per frame"):
        io.load_session(folder)
    table.to_csv(folder / "truth" / "nosuchtake.csv", index=False)
    with pytest.raises(RetargetError, match="take 'nosuchtake' is not in the session"):
        io.load_session(folder)


def test_the_retarget_cli_flags_uncertain_frames(fitted, embedded_session, tmp_path, capsys):
    gp_dir = save_retargeter(fitted["gp"].retargeter, tmp_path / "gp", meta={"units": "mm"})
    take = tmp_path / "happy.c3d"
    io.write_c3d(take, list(embedded_session.marker_names), embedded_session.takes["happy"], embedded_session.rate)
    retarget_main([str(gp_dir), str(take), "--out", str(tmp_path / "out" / "w.csv"), "--uncertainty", "0.1"])
    printed = capsys.readouterr().out
    weights = pd.read_csv(tmp_path / "out" / "w.csv")
    std = pd.read_csv(tmp_path / "out" / "w_std.csv")
    shapes = list(embedded_session.shape_names)
    assert list(std.columns) == ["frame", "time", *shapes] and len(std) == len(weights)
    expected = np.nan_to_num(std[shapes].to_numpy(), nan=0.0).max(axis=1) > 0.1
    assert 0 < expected.sum() < len(expected)
    np.testing.assert_array_equal(weights["uncertain"].to_numpy(), expected.astype(int))
    assert f"uncertain {expected.sum()}" in printed
    assert len(json.loads((tmp_path / "out" / "w.json").read_text())["uncertain"]) == len(weights)

    krr_dir = save_retargeter(fitted["krr"].retargeter, tmp_path / "krr", meta={"units": "mm"})
    retarget_main([str(krr_dir), str(take), "--out", str(tmp_path / "k.csv")])
    assert not (tmp_path / "k_std.csv").exists() and "uncertain" not in pd.read_csv(tmp_path / "k.csv").columns
    with pytest.raises(SystemExit) as stop:
        retarget_main([str(krr_dir), str(take), "--out", str(tmp_path / "k.csv"), "--uncertainty", "0.1"])
    assert stop.value.code == 2
    assert "error: --uncertainty:" in capsys.readouterr().err


@pytest.mark.slow
def test_the_app_runs_a_new_model(tmp_path):
    out = tmp_path / "run"
    done = run_cli("retarget-lab", "model=rbfi", "model.smoothings=[0,0.1]", f"hydra.run.dir={out}")
    assert done.returncode == 0, done.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["model"] == "rbfi" and metrics["every_frame"]["n_frames"] > 0
    assert (out / "model" / "model.json").is_file()
    bad = run_cli("retarget-lab", "model=gp", "model.noise_bounds=[0,1]", f"hydra.run.dir={tmp_path / 'bad'}")
    assert bad.returncode == 2 and bad.stderr.strip().splitlines()[-1].startswith("error: model.noise_bounds:")


def test_the_declared_choices_are_the_models():
    """options.py repeats the names so that the app checks them without importing scipy or scikit-learn."""
    from retarget_lab.data import poses
    from retarget_lab.experiments import options
    from retarget_lab.models.kernel_spec import KERNEL_MODELS
    from retarget_lab.models.rbfi import RBFI_KERNELS

    assert options.SCHEMAS["rbfi"]["kernel"].choices == tuple(RBFI_KERNELS)
    assert options.POSE_SELECTIONS == poses.SELECTIONS
    assert options.MODEL_NAMES == ("rbfn", "ann", *KERNEL_MODELS, "blendfit")


def _whole_matrix_every_frame(rt, session, fit_regions, train_weights):
    """every_frame_metrics as first written (before it predicted only the fitted shapes): every shape of
    every frame predicted, then the fitted columns taken from the whole matrices."""
    from retarget_lab.evaluation.mse import region_mse

    parts = performance_truth(session)
    cols = np.concatenate([rt.region_shapes_[r] for r in fit_regions])
    layout = rt.layout if fit_regions == rt.regions else None

    def table(pred, truth):
        if layout is not None:
            return region_mse(pred, truth, layout)
        ok = np.isfinite(pred[:, cols]).all(axis=1)
        value = float(np.mean((pred[ok][:, cols] - truth[ok][:, cols]) ** 2)) if ok.any() else float("nan")
        return {fit_regions[0]: value, "overall": value}

    preds, truths, d2p, d2t, stds = [], [], [], [], []
    for take, (truth, mask) in parts.items():
        pred = np.full_like(truth, np.nan)
        pred[:, cols] = rt.predict(session.takes[take])[:, cols]
        preds.append(pred[mask])
        truths.append(truth[mask])
        ok = mask & np.isfinite(pred[:, cols]).all(axis=1)
        mid = ok[1:-1] & ok[:-2] & ok[2:]
        for w, out in ((pred[:, cols], d2p), (truth[:, cols], d2t)):
            out.append((w[2:] - 2 * w[1:-1] + w[:-2])[mid])
        if rt.has_std:
            stds.append(rt.predict_std(session.takes[take][mask])[:, cols])
    pred, truth = np.concatenate(preds), np.concatenate(truths)
    baseline = np.repeat(np.asarray(train_weights, dtype=float).mean(axis=0, keepdims=True), len(truth), axis=0)
    p2, t2 = np.abs(np.concatenate(d2p)), np.abs(np.concatenate(d2t))
    out = {
        "takes": list(parts),
        "n_frames": int(len(truth)),
        "n_predicted": int(np.isfinite(pred[:, cols]).all(axis=1).sum()),
        "mse": table(pred, truth),
        "baseline_mse": table(baseline, truth),
        "smoothness": {
            "pred": float(np.mean(p2)),
            "truth": float(np.mean(t2)),
            "ratio": float(np.mean(p2) / np.mean(t2)),
            "n_triples": int(len(p2)),
        },
    }
    rows = np.isfinite(pred[:, cols]).all(axis=1)  # sparsity: weights above 0.01 per frame (issue 28)
    active = [float(np.mean(np.sum(np.abs(w[rows][:, cols]) > 0.01, axis=1))) for w in (pred, truth)]
    out["active_weights"] = {"pred": active[0], "truth": active[1]}
    out["flags"] = _whole_matrix_flags(rt, session, parts, fit_regions)
    if stds:
        std = np.concatenate(stds)
        err = np.abs(pred[:, cols] - truth[:, cols])
        ok = np.isfinite(std) & np.isfinite(err)
        out["std"] = {"mean": float(std[ok].mean()), "within_2std": float(np.mean(err[ok] <= 2 * std[ok]))}
    return out


def _whole_matrix_flags(rt, session, parts, fit_regions):
    """The "flags" entry from the retargeting's own advisory flags on every shape of every frame."""
    from retarget_lab.inference.retarget import advisory_flags

    seen = {r: ([], [], []) for r in fit_regions}
    for take, (truth, mask) in parts.items():
        frames = session.takes[take]
        pred = rt.predict(frames)
        flags = advisory_flags(rt, rt.encode(frames), pred)
        for r in fit_regions:
            idx = rt.region_shapes_[r]
            rows = mask & np.isfinite(pred[:, idx]).all(axis=1)
            seen[r][0].append(flags[f"extrapolated_{r}"][rows])
            seen[r][1].append(flags[f"pinned_{r}"][rows])
            seen[r][2].append(np.mean((pred[rows][:, idx] - truth[rows][:, idx]) ** 2, axis=1))
    out = {}
    for r, (far, pin, err) in seen.items():
        far, pin, err = np.concatenate(far), np.concatenate(pin), np.concatenate(err)
        flagged = far | pin
        out[r] = {
            "n_frames": int(len(pin)),
            "extrapolated": float(far.mean()),
            "pinned": float(pin.mean()),
            "n_flagged": int(flagged.sum()),
            "mse_flagged": float(err[flagged].mean()) if flagged.any() else None,
            "mse_unflagged": float(err[~flagged].mean()),
        }
    return out


@pytest.mark.parametrize("name", ["krr", "gp"])
@pytest.mark.parametrize("fit_regions", [["upper", "eyes", "lower"], ["upper"], ["eyes"], ["lower"]])
def test_every_frame_metrics_equal_the_whole_matrix_definition_bit_for_bit(fitted, embedded_session, name, fit_regions):
    """Predicting only the fitted shapes (and sharing a group's truth columns) changes no number: equal to
    the whole-matrix computation to the last bit, with and without the shared encodings, twice (the cache)."""
    from retarget_lab.evaluation.every_frame import truth_inputs

    rt, session = fitted[name].retargeter, embedded_session
    train = session.labels.loc[session.labels["split"] == "train", list(session.shape_names)].to_numpy(dtype=float)
    expected = json.dumps(_whole_matrix_every_frame(rt, session, fit_regions, train))
    shared = truth_inputs(rt, session)
    for inputs in (None, shared, shared):
        assert json.dumps(every_frame_metrics(rt, session, fit_regions, train, inputs)) == expected
    assert expected.count("NaN") == 0 and '"n_predicted"' in expected
