"""Extrapolation flags (retarget_lab.pipeline.extrapolation): extrapolated_<region> where a frame's model input
is far from every labelled pose, pinned_<region> where many raw outputs sit beyond [0, 1]; both advisory (the
weights are kept) unless --strict; calibrated with the models and saved with them."""

import copy
import json
import warnings

import numpy as np
import pandas as pd
import pytest
from helpers import as_saved_before_hashes

from retarget_lab.cli.retarget import main
from retarget_lab.errors import RetargetError
from retarget_lab.experiments.run import run_experiment
from retarget_lab.inference.retarget import retarget_take, write_take
from retarget_lab.io.model_files import load_retargeter, save_retargeter
from retarget_lab.pipeline import extrapolation
from retarget_lab.pipeline.extrapolation import ExtrapolationWarning
from retarget_lab.pipeline.plausibility import DEFAULT_THRESHOLD, FLOOR, face_radius, implausible_samples

REGIONS = ["upper", "eyes", "lower"]


@pytest.fixture(scope="module")
def rt(embedded_session):
    return run_experiment(embedded_session, model={"name": "rbfn"}, preprocess={}).retargeter


@pytest.fixture(scope="module")
def rig():
    from retarget_lab.data.rig_session import load_rig_session

    session = load_rig_session("ict", "alex_rom_3")
    return session, run_experiment(session, model={"name": "rbfn"}, preprocess={})


@pytest.fixture(scope="module")
def ann(embedded_session):
    return run_experiment(embedded_session, model={"name": "ann", "hidden": [5], "epochs": 20}).retargeter


def moved(rt, session, region: str, frames: list[int], factor: float = 1.5, seed: int = 0) -> np.ndarray:
    """The session's clean labelled val frames, with `region`'s markers in `frames` moved `factor` times the
    plausibility check's per-marker scale (training range + FLOOR x face radius) in random directions: beyond
    anything in the training poses, yet under the check's tolerance (3x that scale from the training mean)."""
    take = session.labelled("val")[0].copy()
    idx = rt.region_markers_[region]
    scale = rt.marker_spread_[idx] + FLOOR * face_radius(rt.marker_mean_)
    rng = np.random.default_rng(seed)
    for f in frames:
        d = rng.normal(size=(len(idx), 3))
        take[f, idx] += factor * scale[:, None] * d / np.linalg.norm(d, axis=1, keepdims=True)
    return take


# ---------------------------------------------------------------------------------------------- the rules
def test_pinned_counts_shapes_beyond_the_tolerance():
    shapes = {"a": np.arange(5), "b": np.arange(5, 8)}
    w = np.full((4, 8), 0.5)
    w[0, :3] = 1.2  # 3 of 5 beyond 1.1: more than half
    w[1, :2] = -0.3  # 2 of 5: not
    w[2, :5] = 1.05  # within the tolerance
    w[3, 5:7] = [1.5, -1.0]  # 2 of 3 of region b
    w[3, 7] = np.nan
    out = extrapolation.pinned(w, shapes)
    assert out["a"].tolist() == [True, False, False, False]
    assert out["b"].tolist() == [False, False, False, True]


def test_the_limit_is_a_multiple_of_the_largest_leave_one_out_distance():
    poses = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 3.0]])
    assert np.allclose(extrapolation.loo_nearest(poses), [1.0, 1.0, 3.0])
    assert extrapolation.extrapolation_limit(poses) == pytest.approx(extrapolation.EXTRAPOLATION_MULTIPLE * 3.0)
    assert extrapolation.extrapolation_limit(poses[:1]) is None  # one pose: nothing to calibrate on
    d = extrapolation.nearest_distances(np.array([[0.0, 1.0], [np.nan, 0.0]]), poses)
    assert d[0] == pytest.approx(1.0) and np.isnan(d[1])


# ---------------------------------------------------------------------------------------------- clean data
def test_clean_embedded_frames_are_not_flagged(rt, embedded_session):
    """Every frame of every embedded clip (performances and the pose take), and the labelled val/test frames."""
    for name, positions in embedded_session.takes.items():
        result = retarget_take(rt, positions, list(embedded_session.marker_names), embedded_session.rate)
        assert result.advised.mean() <= 0.001, name
        assert {f"extrapolated_{r}" for r in REGIONS} | {f"pinned_{r}" for r in REGIONS} <= set(result.flags)
    for split in ("val", "test"):
        frames = embedded_session.labelled(split)[0]
        result = retarget_take(rt, frames, list(embedded_session.marker_names), embedded_session.rate)
        assert not result.advised.any(), split


def test_clean_rig_frames_are_rarely_flagged(rig):
    """The rig session's own val/test frames (every frame of its val and test blocks, and the labelled ones)."""
    session, result = rig
    flags = result.metrics["every_frame"]["flags"]
    assert set(flags) == set(REGIONS)
    for region, row in flags.items():
        assert row["n_frames"] > 5000 and row["extrapolated"] <= 0.001 and row["pinned"] <= 0.001, region
    rt = result.retargeter
    for split in ("val", "test"):
        frames = session.labelled(split)[0]
        assert not retarget_take(rt, frames, list(session.marker_names), session.rate).advised.any(), split


def test_every_frame_metrics_report_the_flags(embedded_session):
    result = run_experiment(embedded_session, model={"name": "rbfn"}, preprocess={})
    flags = result.metrics["every_frame"]["flags"]
    assert set(flags) == set(REGIONS)
    for row in flags.values():
        assert row["extrapolated"] == 0.0 and row["pinned"] == 0.0 and row["n_flagged"] == 0
        assert row["mse_flagged"] is None and 0 < row["mse_unflagged"] < 0.05


# ---------------------------------------------------------------------------------------------- far frames
@pytest.mark.parametrize("region", REGIONS)
@pytest.mark.parametrize("frames, seed", [([2], 0), ([0, 5, 8], 1), ([4, 6], 2)])
def test_frames_far_from_the_training_poses_are_flagged(rt, embedded_session, region, frames, seed):
    take = moved(rt, embedded_session, region, frames, seed=seed)
    result = retarget_take(rt, take, list(embedded_session.marker_names), embedded_session.rate)
    assert not any(result.flags[f"implausible_{r}"].any() for r in REGIONS)  # under the plausibility check
    assert not result.flagged.any()  # advisory: every weight kept
    assert np.flatnonzero(result.flags[f"extrapolated_{region}"]).tolist() == frames
    for other in set(REGIONS) - {region}:
        assert not result.flags[f"extrapolated_{other}"].any()


def exaggerated(rt, session, region: str) -> np.ndarray:
    """The session's labelled val frames, stabilised, with `region`'s markers pushed along each frame's own
    expression (its deviation from the training mean, times k) until a marker reaches 2.5 times the
    plausibility check's scale: the same expression, far stronger than any training pose, still plausible."""
    aligned = rt.align(session.labelled("val")[0])
    idx, mean = rt.region_markers_[region], rt.marker_mean_
    scale = rt.marker_spread_[idx] + FLOOR * face_radius(mean)
    dev = aligned[:, idx] - mean[idx]
    k = 2.5 * np.min(scale / np.linalg.norm(dev, axis=-1), axis=1)
    aligned[:, idx] = mean[idx] + k[:, None, None] * dev
    return aligned


@pytest.mark.parametrize("region", REGIONS)
@pytest.mark.parametrize("session_name", ["embedded", "rig"])
def test_moved_and_exaggerated_frames_of_both_sessions_are_mostly_flagged(
    rt, rig, embedded_session, session_name, region
):
    """Rates, on every val frame: a move the model's PCA drops (orthogonal to what it sees) is not
    extrapolation, so not every random move is flagged (measured: embedded 1.0 / 1.0 / 1.0, rig 1.0 / 1.0 / 0.8
    for upper / eyes / lower moved 2x; exaggerated 1.0 / 1.0 / 0.89 and 1.0 / 1.0 / 0.82)."""
    session, fitted = (embedded_session, rt) if session_name == "embedded" else (rig[0], rig[1].retargeter)
    labels, rate = list(session.marker_names), session.rate
    take = moved(fitted, session, region, list(range(len(session.labelled("val")[0]))), factor=2.0)
    result = retarget_take(fitted, take, labels, rate)
    assert not any(result.flags[f"implausible_{r}"].any() for r in REGIONS)
    assert result.flags[f"extrapolated_{region}"].mean() >= 0.7
    ex = exaggerated(fitted, session, region)  # already stabilised: the encoding's own transforms
    assert not implausible_samples(ex, fitted.marker_mean_, fitted.marker_spread_, DEFAULT_THRESHOLD).any()
    x = fitted.transforms_[region].transform(ex[:, fitted.region_markers_[region]].reshape(len(ex), -1))
    far = extrapolation.extrapolated(fitted, {region: x})[region]
    assert far.mean() >= 0.75


class Shifted:
    """A fitted region model whose outputs are moved by `shift` weight units on the first `n` shapes."""

    def __init__(self, model, shift: float, n: int, gain: float) -> None:
        self.model, self.shift, self.n, self.gain = model, shift, n, gain

    def predict(self, x):
        y = np.array(self.model.predict(x), dtype=float)
        y[:, : self.n] += self.shift * self.gain
        return y


@pytest.mark.parametrize("region, n, pinned", [("upper", 3, True), ("upper", 2, False), ("lower", 16, True)])
@pytest.mark.parametrize("shift", [1.5, -1.5])
def test_outputs_pinned_beyond_the_clip_bounds_are_flagged(rt, embedded_session, region, n, pinned, shift):
    """Raw outputs beyond [0, 1] on more than half the region's shapes: flagged even though the clip hides them."""
    shifted = copy.copy(rt)
    shifted.models_ = dict(rt.models_) | {region: Shifted(rt.models_[region], shift, n, rt.target_gain)}
    frames = embedded_session.labelled("test")[0]
    result = retarget_take(shifted, frames, list(embedded_session.marker_names), embedded_session.rate)
    assert result.flags[f"pinned_{region}"].all() == pinned and result.flags[f"pinned_{region}"].any() == pinned
    assert ((result.weights >= 0) & (result.weights <= 1)).all()  # clipped as before
    assert not any(result.flags[f"pinned_{r}"].any() for r in set(REGIONS) - {region})


# ---------------------------------------------------------------------------------------------- --strict
def test_strict_writes_nan_where_flagged_and_keeps_the_flags(rt, embedded_session, tmp_path):
    take = moved(rt, embedded_session, "lower", [1, 7])
    labels, rate = list(embedded_session.marker_names), embedded_session.rate
    kept = retarget_take(rt, take, labels, rate)
    strict = retarget_take(rt, take, labels, rate, strict=True)
    cols = rt.region_shapes_["lower"]
    assert (
        np.isfinite(kept.weights).all() and not kept.flagged.any() and kept.advised.tolist() == strict.advised.tolist()
    )
    assert np.isnan(strict.weights[[1, 7]][:, cols]).all()
    others = np.setdiff1d(np.arange(strict.weights.shape[1]), cols)
    assert np.isfinite(strict.weights[:, others]).all() and np.isfinite(np.delete(strict.weights, [1, 7], 0)).all()
    assert np.flatnonzero(strict.flagged).tolist() == [1, 7]  # flagged = frames with NaN weights, still
    write_take(strict, tmp_path / "w.csv", script=False)
    table = pd.read_csv(tmp_path / "w.csv")
    assert table["extrapolated_lower"].tolist() == strict.flags["extrapolated_lower"].astype(int).tolist()
    assert table.loc[[1, 7], "jawOpen"].isna().all() and table.drop(index=[1, 7])["jawOpen"].notna().all()
    data = json.loads((tmp_path / "w.json").read_text())
    assert data["options"]["strict"] is True and data["flags"]["extrapolated_lower"][7] is True


def test_cli_counts_and_strict(rt, embedded_session, tmp_path, capsys):
    io = pytest.importorskip("retarget_lab.io")
    model_dir = save_retargeter(rt, tmp_path / "model", meta={"units": "mm"})
    take = moved(rt, embedded_session, "eyes", [2, 3, 4])
    io.write_trc(tmp_path / "far.trc", list(embedded_session.marker_names), take, embedded_session.rate, units="mm")
    main([str(model_dir), str(tmp_path / "far.trc"), "--out", str(tmp_path / "kept.csv")])
    line = capsys.readouterr().out.splitlines()[0]
    assert "0 frames flagged, 3 frames extrapolated or pinned (extrapolated_eyes 3" in line
    main([str(model_dir), str(tmp_path / "far.trc"), "--out", str(tmp_path / "strict.csv"), "--strict"])
    line = capsys.readouterr().out.splitlines()[0]
    assert "3 frames flagged, 3 frames extrapolated or pinned (extrapolated_eyes 3" in line and "--strict" in line
    eyes = [n for n in embedded_session.shape_names if rt.layout.shape_regions[n] == "eyes"]
    strict, kept = pd.read_csv(tmp_path / "strict.csv"), pd.read_csv(tmp_path / "kept.csv")
    assert strict.loc[[2, 3, 4], eyes].isna().all().all() and kept[eyes].notna().all().all()
    assert strict["extrapolated_eyes"].tolist() == kept["extrapolated_eyes"].tolist()


# ---------------------------------------------------------------------------------------------- saved models
def strip_calibration(model_dir):
    """The model folder as saved before the extrapolation fields existed."""
    path = model_dir / "model.json"
    manifest = as_saved_before_hashes(json.loads(path.read_text()))
    spec = manifest.pop("extrapolation")
    names = [v["array"] for v in spec["poses"].values()]
    manifest["arrays"] = {k: v for k, v in manifest["arrays"].items() if k not in names}
    with np.load(model_dir / "arrays.npz") as npz:
        arrays = {k: npz[k] for k in npz.files if k not in names}
    np.savez(model_dir / "arrays.npz", **arrays)
    path.write_text(json.dumps(manifest))


def test_the_calibration_is_saved_and_loaded(rt, ann, embedded_session, tmp_path):
    for fitted, name in ((rt, "rbfn"), (ann, "ann")):
        loaded = load_retargeter(save_retargeter(fitted, tmp_path / name))
        assert loaded.extrapolation_limit_ == fitted.extrapolation_limit_ and set(loaded.extrapolation_limit_) == set(
            REGIONS
        )
        for r, poses in fitted.extrapolation_poses_.items():
            assert np.array_equal(loaded.extrapolation_poses_[r], poses)
    assert set(ann.extrapolation_poses_) == set(REGIONS) and not rt.extrapolation_poses_  # ANN: stored; RBFN: its own
    take = moved(ann, embedded_session, "upper", [2])
    result = retarget_take(ann, take, list(embedded_session.marker_names), embedded_session.rate)
    assert np.flatnonzero(result.flags["extrapolated_upper"]).tolist() == [2]


def test_a_model_saved_without_the_calibration_rebuilds_it_with_a_warning(rt, tmp_path):
    model_dir = save_retargeter(rt, tmp_path / "model")
    strip_calibration(model_dir)
    with pytest.warns(ExtrapolationWarning, match="saved without the extrapolation calibration; rebuilt .*upper"):
        loaded = load_retargeter(model_dir)
    assert loaded.extrapolation_limit_ == rt.extrapolation_limit_


def test_an_old_ann_model_says_the_flag_is_unavailable(ann, embedded_session, tmp_path, capsys):
    io = pytest.importorskip("retarget_lab.io")
    model_dir = save_retargeter(ann, tmp_path / "model")
    strip_calibration(model_dir)
    with pytest.warns(ExtrapolationWarning, match="calibration, which cannot be rebuilt: the ANNRegressor keeps no"):
        loaded = load_retargeter(model_dir)
    assert loaded.extrapolation_limit_ == {} and extrapolation.unavailable(loaded) == REGIONS
    frames = embedded_session.labelled("val")[0]
    with pytest.warns(ExtrapolationWarning, match="unavailable for upper, eyes, lower: the ANNRegressor keeps no"):
        result = retarget_take(loaded, frames, list(embedded_session.marker_names), embedded_session.rate)
    assert not any(f.startswith("extrapolated_") for f in result.flags) and "pinned_upper" in result.flags
    io.write_trc(tmp_path / "val.trc", list(embedded_session.marker_names), frames, embedded_session.rate, units="mm")
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the CLI prints them as lines instead
        main([str(model_dir), str(tmp_path / "val.trc"), "--out", str(tmp_path / "w.csv")])
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3 and all(line.startswith("warning: ") for line in err) and "unavailable" in err[2]
    assert "saved without a content hash" in err[0]


@pytest.mark.parametrize(
    "edit, where",
    [
        (lambda spec: spec["limits"].update(upper=-1.0), "extrapolation.limits.upper"),
        (lambda spec: spec["limits"].update(nose=1.0), "extrapolation.limits.nose"),
        (lambda spec: spec.pop("poses"), "extrapolation"),
    ],
)
def test_a_bad_saved_calibration_is_refused(rt, tmp_path, edit, where):
    model_dir = save_retargeter(rt, tmp_path / "model")
    manifest = json.loads((model_dir / "model.json").read_text())
    edit(manifest["extrapolation"])
    (model_dir / "model.json").write_text(json.dumps(manifest))
    with pytest.raises(RetargetError, match=f"invalid model: {where}"):
        load_retargeter(model_dir)
