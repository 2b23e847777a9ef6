"""The stabilisation checks itself (pipeline.stabilise, inference.rigid_report), and bad training poses cannot
poison a model (experiments.run.fit_on_usable): a knocked, re-stuck or drifting rigid marker is left out of the
fit and reported, not spread over the whole head; a training pose with a marker at the origin, far away or
displaced is left out with its reason and never widens the saved plausibility ranges."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import as_saved_before_hashes
from test_stabilise import RIGID, moving_head

from retarget_lab.data.embedded import make_session
from retarget_lab.experiments.run import run_experiment
from retarget_lab.inference.retarget import retarget_take, write_take
from retarget_lab.pipeline.stabilise import Stabiliser


def noisy_head(n: int, seed: int):
    return moving_head(n, 0.2, np.random.default_rng(seed))  # 0.2 mm of marker noise, as the sessions


# ---------------------------------------------------------------- the stabiliser, frame by frame
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_clean_frames_leave_no_marker_out(seed):
    frames, _, _, _ = noisy_head(400, seed)
    st = Stabiliser(rigid_index=RIGID).fit(frames[:40])
    fit = st.rigid_fit(frames)
    assert 0.5 < st.residual_tol_ < 3  # mm: five times the median leave-one-out residual of 0.2 mm noise
    assert fit.dropped.sum() == 0 and not fit.unstable.any()
    assert np.nanmax(fit.max_residual) < st.residual_tol_


@pytest.mark.parametrize(("marker", "offset"), [(0, 3.0), (4, 5.0), (6, 4.0), (3, 10.0), (5, 25.0)])
def test_a_knocked_rigid_marker_is_left_out_of_its_frames(marker, offset):
    frames, _, R, _ = noisy_head(200, marker)
    st = Stabiliser(rigid_index=RIGID).fit(frames[:40])
    clean = st.transform(frames)
    bad = frames.copy()
    hit = np.arange(60, 200, 7)
    direction = np.random.default_rng(marker).normal(size=3)
    bad[hit, RIGID[marker]] += np.einsum("nij,j->ni", R[hit], offset * direction / np.linalg.norm(direction))
    fit = st.rigid_fit(bad)
    left_out = ~fit.used[:, marker]
    np.testing.assert_array_equal(np.flatnonzero(left_out), hit)
    assert (fit.dropped[hit] == 1).all() and not fit.unstable.any()
    assert np.allclose(fit.residual[hit, marker], offset, rtol=0.25)  # the residual says how far off it is
    aligned = st.transform(bad)
    others = [i for i in range(20) if i not in RIGID]
    # solved from the other six: the face moves by noise, not by a share of the offset
    assert np.abs(aligned[hit][:, others] - clean[hit][:, others]).max() < 0.25 * offset


def test_two_bad_markers_of_seven_are_both_left_out_and_three_of_three_cannot_be_checked():
    frames, _, R, _ = noisy_head(60, 7)
    st = Stabiliser(rigid_index=RIGID).fit(frames)
    bad = frames.copy()
    bad[10, RIGID[1]] += R[10] @ [6.0, 0, 0]
    bad[10, RIGID[5]] += R[10] @ [0, -8.0, 0]
    bad[20, RIGID[3:]] = np.nan  # three visible, one of them 6 mm off: no majority to tell which
    bad[20, RIGID[0]] += R[20] @ [0, 0, 6.0]
    bad[30, RIGID[4:]] = np.nan  # four visible, one off: the other three agree
    bad[30, RIGID[2]] += R[30] @ [5.0, 5.0, 0]
    fit = st.rigid_fit(bad)
    assert set(np.flatnonzero(~fit.used[10])) == {1, 5}
    assert fit.unstable[20] and np.isnan(st.transform(bad)[20]).all()
    assert not fit.unstable[30] and not fit.used[30, 2] and fit.used[30, :2].all()
    assert fit.unstable.sum() == 1


def test_a_knocked_marker_in_a_training_frame_does_not_move_the_reference():
    frames, _, R, _ = noisy_head(40, 3)
    clean = Stabiliser(rigid_index=RIGID).fit(frames).reference_
    bad = frames.copy()
    bad[[4, 9], RIGID[2]] += np.einsum("nij,j->ni", R[[4, 9]], [0.0, 30.0, 0.0])
    robust = Stabiliser(rigid_index=RIGID).fit(bad).reference_
    assert np.abs(robust - clean).max() < 0.1  # mm; a plain mean would shift marker 2 by 30 * 2 / 40 = 1.5 mm


def test_a_model_saved_before_the_check_aligns_as_before():
    frames, _, R, _ = noisy_head(50, 4)
    st = Stabiliser(rigid_index=RIGID).fit(frames)
    del st.residual_tol_  # as loaded from a model saved without it
    bad = frames.copy()
    bad[:, RIGID[0]] += 5.0
    fit = st.rigid_fit(bad)
    assert fit.used.all() and not fit.unstable.any()


# ---------------------------------------------------------------- a take: per frame and once per take
@pytest.fixture(scope="module")
def rt(embedded_session):
    return run_experiment(embedded_session, model={"name": "rbfn", "shape_search": False}).retargeter


@pytest.mark.parametrize("take", ["monologue", "happy", "facs"])
def test_clean_takes_leave_no_rigid_marker_out(rt, embedded_session, take):
    positions = embedded_session.takes[take]
    result = retarget_take(rt, positions, list(embedded_session.marker_names), embedded_session.rate)
    assert result.rigid_dropped.sum() == 0 and result.rigid["moved"] == []
    assert result.rigid["frames_unstable"] == 0


@pytest.mark.parametrize(
    ("take", "marker", "offset"),
    [
        ("monologue", "HeadFrontLeft", [3.0, 0, 0]),
        ("happy", "RTemple", [0, 0, -5.0]),
        ("anger", "HeadBackRight", [2.5, 2.5, 0]),
        ("sad", "NoseBridge", [0, 4.0, 0]),
    ],
)
def test_a_re_stuck_rigid_marker_is_reported_once_and_the_take_solved_from_the_others(
    rt, embedded_session, take, marker, offset, tmp_path
):
    labels = list(embedded_session.marker_names)
    positions = embedded_session.takes[take]
    clean = retarget_take(rt, positions, labels, embedded_session.rate).weights
    moved = positions.copy()
    moved[:, labels.index(marker)] += offset  # in capture space: re-stuck on the headband elsewhere
    result = retarget_take(rt, moved, labels, embedded_session.rate)
    assert result.rigid["moved"] == [marker]
    assert result.rigid["markers"][marker]["offset"] == pytest.approx(np.linalg.norm(offset), rel=0.2)
    visible = np.isfinite(positions[:, labels.index(marker)]).all(axis=-1)
    np.testing.assert_array_equal(result.rigid_dropped, visible.astype(int))
    tol = rt.stabiliser_.residual_tol_
    try:
        del rt.stabiliser_.residual_tol_  # unchecked, as before: the offset spreads over the whole head
        unchecked = retarget_take(rt, moved, labels, embedded_session.rate).weights
    finally:
        rt.stabiliser_.residual_tol_ = tol
    error = np.sqrt(np.nanmean((result.weights - clean) ** 2))
    assert error < 0.05 and error < 0.4 * np.sqrt(np.nanmean((unchecked - clean) ** 2))
    table = write_take(result, tmp_path / "w.csv", script=False)
    csv = np.genfromtxt(table[0], delimiter=",", names=True)
    np.testing.assert_array_equal(csv["rigid_dropped"], result.rigid_dropped)
    saved = json.loads(table[1].read_text())
    assert saved["rigid"]["moved"] == [marker] and len(saved["rigid"]["residual"]) == len(positions)


def test_a_drifting_rigid_marker_is_left_out_once_it_has_drifted(rt, embedded_session):
    labels = list(embedded_session.marker_names)
    positions = embedded_session.takes["monologue"].copy()
    k = labels.index("LTemple")
    positions[:, k, 1] += np.linspace(0.0, 8.0, len(positions))  # slides 8 mm over the take
    result = retarget_take(rt, positions, labels, embedded_session.rate)
    assert result.rigid["moved"] == ["LTemple"]
    assert result.rigid["markers"]["LTemple"]["max_residual"] > 6


# ---------------------------------------------------------------- training poses that cannot poison the model
def _labelled(session, split: str, i: int) -> tuple[str, int]:
    row = session.labels[session.labels["split"] == split].iloc[i]
    return row["take"], int(row["frame"])


@pytest.mark.parametrize(
    ("marker", "value", "why"),
    [
        ("Chin", 0.0, "Chin at the origin"),
        ("MouthCornerL", 1e6, "MouthCornerL far from the other markers"),
        ("RBrowOuter", -3e4, "RBrowOuter far from the other markers"),
    ],
)
def test_a_training_pose_with_a_junk_marker_is_left_out_with_its_reason(marker, value, why):
    session = make_session(seed=0)
    if marker not in session.marker_names:
        pytest.skip(f"no {marker} in this layout")
    take, frame = _labelled(session, "train", 5)
    session.takes[take][frame, session.marker_names.index(marker)] = value
    result = run_experiment(session, model={"name": "rbfn", "shape_search": False})
    m = result.metrics
    assert m["n_frames"]["train"] == m["n_labelled"]["train"] - 1
    assert m["excluded_frames"]["train"] == {f"{take}:{frame}": why}
    clean_session = make_session(seed=0)
    keep = clean_session.labels.index[
        ~((clean_session.labels["take"] == take) & (clean_session.labels["frame"] == frame))
    ]
    clean_session.labels = clean_session.labels.loc[keep].reset_index(drop=True)
    clean = run_experiment(clean_session, model={"name": "rbfn", "shape_search": False}).retargeter
    np.testing.assert_allclose(result.retargeter.marker_spread_, clean.marker_spread_)  # never widened


def test_a_displaced_training_marker_is_left_out():
    session = make_session(seed=1)
    take, frame = _labelled(session, "train", 11)
    k = session.marker_names.index("LCheek") if "LCheek" in session.marker_names else 20
    session.takes[take][frame, k] += [0.0, 0.0, 150.0]  # a ghost 15 cm away: under 20 face radii, no pose
    m = run_experiment(session, model={"name": "rbfn", "shape_search": False}).metrics
    assert m["excluded_frames"]["train"] == {f"{take}:{frame}": f"{session.marker_names[k]} displaced"}


def test_a_val_frame_with_a_knocked_rigid_marker_is_solved_not_left_out():
    session = make_session(seed=0)
    clean = run_experiment(session, model={"name": "rbfn"}).metrics
    for i in range(3):
        take, frame = _labelled(session, "val", i)
        session.takes[take][frame, session.marker_names.index("HeadFrontRight")] += [0.0, 4.0, 0.0]
    m = run_experiment(session, model={"name": "rbfn"}).metrics
    assert m["n_frames"]["val"] == clean["n_frames"]["val"]
    assert m["mse"]["val"]["overall"] < 1.2 * clean["mse"]["val"]["overall"]  # was x17 unchecked
    assert abs(m["shape"]["upper"]["epsilon"] - clean["shape"]["upper"]["epsilon"]) <= 0.05  # a few grid steps


def test_stabilised_noise_free_frames_stay_exact():
    frames, _, _, _ = moving_head(30)
    st = Stabiliser(rigid_index=RIGID).fit(frames)
    aligned = st.transform(frames)
    assert st.rigid_fit(frames).dropped.sum() == 0
    assert np.nanstd(aligned, axis=0).max() < 1e-9


# ---------------------------------------------------------------- models saved before these checks
def _without_plausibility(folder) -> None:
    """The model as saved before the plausibility ranges: no "plausibility" entry and none of its arrays."""
    _edit(folder, lambda m: m.update(plausibility=None))
    names = ("plausibility/marker_mean_", "plausibility/marker_spread_")
    _edit(folder, lambda m: [m["arrays"].pop(n) for n in names])
    with np.load(folder / "arrays.npz") as npz:
        arrays = {k: npz[k] for k in npz.files if k not in names}
    np.savez(folder / "arrays.npz", **arrays)


def _edit(folder, change) -> None:
    path = folder / "model.json"
    manifest = as_saved_before_hashes(json.loads(path.read_text()))
    change(manifest)
    path.write_text(json.dumps(manifest))


@pytest.mark.parametrize("model", [{"name": "rbfn", "shape_search": False}, {"name": "krr"}])
def test_a_model_without_plausibility_ranges_rebuilds_them_and_says_so(embedded_session, tmp_path, capsys, model):
    from retarget_lab.io.model_files import load_retargeter, save_retargeter

    rt = run_experiment(embedded_session, model=model).retargeter
    folder = save_retargeter(rt, tmp_path / "model")
    _without_plausibility(folder)
    loaded = load_retargeter(folder)
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 2 and lines[0].startswith(f"warning: {folder / 'model.json'}: saved without plausibility")
    assert "saved without a content hash" in lines[1]
    assert "rebuilt from its 33 training poses" in err
    np.testing.assert_allclose(loaded.marker_mean_, rt.marker_mean_, atol=1e-9)  # the PCA keeps the mean
    assert (loaded.marker_spread_ <= 1.1 * rt.marker_spread_ + 0.5).all()  # mm: about the original range
    labels, positions = list(embedded_session.marker_names), embedded_session.takes["monologue"].copy()
    positions[100:300, labels.index("Chin")] += [0.0, 0.0, 150.0]  # beyond the range, under the far check
    result = retarget_take(loaded, positions, labels, embedded_session.rate)
    assert result.flags["implausible_lower"][100:300].all()


def test_an_ann_without_plausibility_ranges_warns_that_the_checks_are_off(embedded_session, tmp_path, capsys):
    from retarget_lab.io.model_files import load_retargeter, save_retargeter

    rt = run_experiment(embedded_session, model={"name": "ann", "epochs": 5}).retargeter
    folder = save_retargeter(rt, tmp_path / "model")
    _without_plausibility(folder)
    load_retargeter(folder)
    assert "retargeted without the marker plausibility checks" in capsys.readouterr().err


def test_a_model_saved_before_the_rigid_check_says_so(embedded_session, tmp_path, capsys):
    from retarget_lab.io.model_files import load_retargeter, save_retargeter

    rt = run_experiment(embedded_session, model={"name": "rbfn", "shape_search": False}).retargeter
    folder = save_retargeter(rt, tmp_path / "model")
    _edit(folder, lambda m: m["stabiliser"]["state"].pop("residual_tol_"))
    loaded = load_retargeter(folder)
    assert "saved before the rigid residual check" in capsys.readouterr().err
    assert not hasattr(loaded.stabiliser_, "residual_tol_")
    save_retargeter(rt, tmp_path / "fresh")
    load_retargeter(tmp_path / "fresh")
    assert capsys.readouterr().err == ""  # a current model loads without a word
