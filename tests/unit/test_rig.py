"""Blendshape rigs (OBJ folders, the procedural face) and virtual capture sessions built from them."""

import time

import numpy as np
import pandas as pd
import pytest

from retarget_lab.data.rig import load_obj_rig, procedural_face_rig
from retarget_lab.data.rig_asset import load_packed_rig, load_packed_take
from retarget_lab.data.rig_session import make_rig_session
from retarget_lab.errors import RetargetError
from retarget_lab.pipeline.shapes import ARKIT_SHAPES


def _obj(path, vertices, faces=()):
    lines = [f"v {x} {y} {z}" for x, y, z in vertices] + [f"f {' '.join(str(i) for i in f)}" for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def ict_rig():
    """The packed ICT-FaceKit rig (equal to the OBJ folder's: tests/test_rig_asset.py); no shared data needed."""
    started = time.perf_counter()
    rig = load_packed_rig()
    print(f"loaded the ICT rig in {time.perf_counter() - started:.2f} s")
    return rig


@pytest.fixture(scope="module")
def rom_take():
    return {"alex_rom_3": load_packed_take()}


@pytest.fixture(scope="module")
def ict_session(ict_rig, rom_take):
    return make_rig_session(ict_rig, rom_take, seed=0)


# ------------------------------------------------------------------------------------------- OBJ rigs
def test_ict_rig_loads(ict_rig):
    assert ict_rig.neutral.shape == (11248, 3)
    assert ict_rig.deltas.shape == (53, 11248, 3)
    assert ict_rig.identities.shape == (5, 11248, 3)
    assert len(ict_rig.faces) == 11144 and all(len(f) == 4 for f in ict_rig.faces[:100])
    assert "eyeBlink_L" in ict_rig.shape_names and len(ict_rig.meta["landmarks"]) == 68
    assert np.abs(ict_rig.deltas[ict_rig.shape_names.index("jawOpen")]).max() > 1.0  # cm


def test_evaluate_is_linear_in_the_weights(ict_rig):
    rng = np.random.default_rng(0)
    w1, w2 = rng.uniform(0, 1, (2, 3, 53))
    n = ict_rig.neutral
    out = ict_rig.evaluate(0.3 * w1 + 0.7 * w2) - n
    np.testing.assert_allclose(out, 0.3 * (ict_rig.evaluate(w1) - n) + 0.7 * (ict_rig.evaluate(w2) - n), atol=1e-9)
    assert ict_rig.evaluate(np.zeros(53)).shape == (11248, 3)
    np.testing.assert_allclose(ict_rig.evaluate(np.zeros((1, 53)))[0], n)


def test_arkit_names_drive_ict_halves(ict_rig):
    G = ict_rig.driver(["browInnerUp", "eyeBlinkLeft", "tongueOut"])
    names = np.array(ict_rig.shape_names)
    assert set(names[G[0] > 0]) == {"browInnerUp_L", "browInnerUp_R"}
    assert list(names[G[1] > 0]) == ["eyeBlink_L"]
    assert not G[2].any()


def test_small_obj_rig(tmp_path):
    quad = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)]
    _obj(tmp_path / "neutral.obj", quad, [(1, 2, 3, 4)])
    _obj(tmp_path / "up.obj", [(x, y, z + 1) for x, y, z in quad])
    rig = load_obj_rig(tmp_path, neutral="neutral.obj")
    assert rig.shape_names == ["up"] and rig.faces == [(0, 1, 2, 3)] and rig.identities is None
    np.testing.assert_allclose(rig.evaluate([[0.5]])[0][:, 2], 0.5)


def test_vertex_count_mismatch_is_one_line(tmp_path):
    _obj(tmp_path / "generic_neutral_mesh.obj", [(0, 0, 0), (1, 0, 0), (0, 1, 0), (1, 1, 0)], [(1, 2, 4, 3)])
    bad = _obj(tmp_path / "jawOpen.obj", [(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    with pytest.raises(RetargetError) as err:
        load_obj_rig(tmp_path)
    assert str(err.value) == f"{bad}: has 3 vertices, the neutral generic_neutral_mesh.obj has 4"


@pytest.mark.parametrize(
    "content, problem",
    [
        ("# nothing here\nf 1 2 3\n", "no vertices ('v x y z' lines): not an OBJ mesh"),
        ("v 0 0 0\nv 1 zero 0\nv 0 1 0\n", "line 2: vertex is not 3 numbers: 'v 1 zero 0'"),
        ("v 0 0 0\nv 1 0\nv 0 1 0\n", "line 2: vertex is not 3 numbers: 'v 1 0'"),
    ],
)
def test_bad_shape_obj(tmp_path, content, problem):
    _obj(tmp_path / "generic_neutral_mesh.obj", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(1, 2, 3)])
    (tmp_path / "smile.obj").write_text(content)
    with pytest.raises(RetargetError) as err:
        load_obj_rig(tmp_path)
    assert str(err.value) == f"{tmp_path / 'smile.obj'}: {problem}"
    assert "\n" not in str(err.value)


def test_missing_neutral_and_folder(tmp_path):
    _obj(tmp_path / "smile.obj", [(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    with pytest.raises(RetargetError, match=r"generic_neutral_mesh.obj: file not found$"):
        load_obj_rig(tmp_path)
    with pytest.raises(RetargetError, match="rig folder not found"):
        load_obj_rig(tmp_path / "nope")


# ------------------------------------------------------------------------------------------- procedural face
def test_procedural_rig_has_every_arkit_shape():
    rig = procedural_face_rig(ARKIT_SHAPES)
    assert len(rig.shape_names) == 51 and 300 <= rig.n_vertices <= 3000
    motion = np.linalg.norm(rig.deltas, axis=-1)
    assert (motion.max(1) > 0.1).all()  # every shape moves something by more than a millimetre
    assert (motion.max(0) == 0).sum() >= 10  # and some vertices stay put: rigid marker sites
    blink = rig.evaluate(np.eye(51)[ARKIT_SHAPES.index("eyeBlinkLeft")])
    assert (blink - rig.neutral)[:, 1].min() < -0.5 and (blink - rig.neutral)[rig.neutral[:, 0] < 0].max() == 0
    jaw = rig.evaluate(np.eye(51)[ARKIT_SHAPES.index("jawOpen")]) - rig.neutral
    assert jaw[:, 1].min() < -1.0 and jaw[rig.neutral[:, 1] > 0].max() == 0
    with pytest.raises(RetargetError, match="no procedural blendshape for 'wiggleEars'"):
        procedural_face_rig(["wiggleEars"])


def test_procedural_session_from_embedded_curves(embedded_session):
    """No external data: the procedural face performs the embedded session's clips."""
    truth = embedded_session.meta["truth"]
    curves = {t: pd.DataFrame(w, columns=embedded_session.shape_names) for t, w in truth.items() if t != "facs"}
    s = make_rig_session(procedural_face_rig(ARKIT_SHAPES), curves, curves_rate=120.0, block_seconds=2.0, n_train=20)
    assert s.shape_names == ARKIT_SHAPES and all(s.has_split(x) for x in ("train", "val", "test"))
    assert set(s.meta["truth"]) == set(curves)


# ------------------------------------------------------------------------------------------- ICT sessions
@pytest.mark.slow
def test_ict_session_layout(ict_rig, ict_session):
    s = ict_session
    assert s.shape_names == ARKIT_SHAPES  # 51: tongueOut left out, browInnerUp / cheekPuff single
    assert len(s.marker_names) == 58 and len(s.rigid_markers) == 6
    assert {r: len(s.markers_in(r)) for r in ("upper", "eyes", "lower")} == {
        "upper": 12,
        "eyes": 12,
        "lower": 28,
    }
    take = s.takes["alex_rom_3"]
    assert take.shape == (len(s.meta["truth"]["alex_rom_3"]), 58, 3)
    assert abs(len(take) / s.rate - 134.4) < 0.5  # the CSV's 134.4 s, resampled to 120 Hz
    assert 0 < np.isnan(take).mean() < 0.01
    counts = s.labels["split"].value_counts()
    assert counts["train"] == 40 and counts["val"] == 40 and counts["test"] == 80


def test_rigid_markers_do_not_move_in_the_rig(ict_rig, ict_session):
    vertices = np.array(ict_session.meta["marker_vertices"])
    rigid = vertices[: len(ict_session.rigid_markers)]
    face = vertices[len(ict_session.rigid_markers) :]
    motion = np.linalg.norm(ict_rig.deltas, axis=-1).max(0) * 10  # mm
    assert motion[rigid].max() <= 0.01
    assert motion[face].min() > 1.0


def test_test_frames_are_not_neighbours_of_train_frames(ict_session):
    labels = ict_session.labels
    train = labels.loc[labels["split"] == "train", "frame"].to_numpy()
    test = labels.loc[labels["split"] == "test", "frame"].to_numpy()
    assert np.abs(test[:, None] - train[None, :]).min() >= 0.5 * ict_session.rate
    w = ict_session.meta["truth"]["alex_rom_3"]
    np.testing.assert_allclose(labels[ict_session.shape_names].to_numpy(), w[labels["frame"].to_numpy()])


def test_actor_is_not_the_target(ict_rig, ict_session):
    """The markers come from another face (identity mix, per-region expressiveness), not the rig's."""
    s = ict_session
    frames, weights = s.labelled("train")
    vertices = np.array(s.meta["marker_vertices"])
    target = ict_rig.evaluate(weights, s.shape_names)[:, vertices] * 10
    rigid = s.layout.marker_index(s.rigid_markers)
    aligned = _kabsch_align(frames, target, rigid)
    assert np.nanmean(np.linalg.norm(aligned - target, axis=-1)) > 1.0  # mm: the actor's face differs
    assert any(abs(g - 1) > 0.02 for g in s.meta["expressiveness"].values())


def _kabsch_align(frames, reference, rigid):
    """Move each frame (n, M, 3) rigidly so its `rigid` markers best fit reference (n or 1, M, 3)."""
    out = np.empty_like(frames)
    for i, f in enumerate(frames):
        ref = reference[min(i, len(reference) - 1)]
        a, b = f[rigid], ref[rigid]
        ca, cb = a.mean(0), b.mean(0)
        u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
        d = np.sign(np.linalg.det(vt.T @ u.T))
        r = vt.T @ np.diag([1, 1, d]) @ u.T
        out[i] = (f - ca) @ r.T + cb
    return out


def test_proxy_model_beats_the_mean(ict_session):
    """The key check: markers carry the weights. RBF (multiquadric) per region on PCA(0.85) of standardised,
    stabilised markers, fitted on the training poses, predicts the test frames better than their mean."""
    from scipy.interpolate import Rbf
    from sklearn.decomposition import PCA
    from sklearn.preprocessing import StandardScaler

    from retarget_lab.pipeline.stabilise import Stabiliser

    s = ict_session
    x_train, y_train = s.labelled("train")
    x_test, y_test = s.labelled("test")
    stab = Stabiliser(s.layout.marker_index(s.rigid_markers).tolist()).fit(x_train)
    x_train, x_test = stab.transform(x_train), stab.transform(x_test)
    pred = np.zeros_like(y_test)
    for region in s.regions:
        m, b = s.layout.marker_index(s.markers_in(region)), s.layout.shape_index(s.shapes_in(region))
        a, c = x_train[:, m].reshape(len(x_train), -1), x_test[:, m].reshape(len(x_test), -1)
        scaler = StandardScaler().fit(a)
        pca = PCA(0.85).fit(scaler.transform(a))
        za, zc = pca.transform(scaler.transform(a)), pca.transform(scaler.transform(c))
        rbf = Rbf(*za.T, y_train[:, b], function="multiquadric", mode="N-D")
        pred[:, b] = np.clip(rbf(*zc.T), 0, 1)
    mse = float(((pred - y_test) ** 2).mean())
    baseline = float(((y_train.mean(0) - y_test) ** 2).mean())
    print(f"proxy RBF test MSE {mse:.4f}, mean baseline {baseline:.4f}")
    assert mse < 0.75 * baseline


@pytest.mark.slow
@pytest.mark.parametrize("train_poses", ["peaks", "facs"])
def test_other_training_poses(ict_rig, rom_take, train_poses):
    s = make_rig_session(ict_rig, rom_take, seed=1, train_poses=train_poses, gap_rate=0.0)
    train = s.labels[s.labels["split"] == "train"]
    if train_poses == "facs":
        assert set(train["take"]) == {"facs"} and "facs" in s.takes
        assert not (s.labels.loc[s.labels["split"] != "train", "take"] == "facs").any()
    else:
        assert 20 <= len(train) <= 52
    assert not np.isnan(s.takes["alex_rom_3"]).any()


def test_load_rig_session_errors(tmp_path):
    from retarget_lab.data.rig_session import load_rig_session

    with pytest.raises(RetargetError, match="^data.rig: rig folder not found"):
        load_rig_session(tmp_path / "nope", tmp_path / "x.csv")
    with pytest.raises(RetargetError, match="^data.curves: curves file not found"):
        load_rig_session("procedural", tmp_path / "x.csv")
    with pytest.raises(RetargetError, match="^data.train_poses: must be farthest, peaks or facs"):
        make_rig_session(procedural_face_rig(["jawOpen"]), {"t": np.zeros((10, 1))}, train_poses="kmeans")


def test_given_marker_vertices():
    rig = procedural_face_rig(ARKIT_SHAPES)
    curves = {"t": pd.DataFrame(np.random.default_rng(0).uniform(0, 1, (600, 51)), columns=ARKIT_SHAPES)}
    jaw = int(np.argmax(np.abs(rig.deltas[ARKIT_SHAPES.index("jawOpen"), :, 1])))
    brow = int(np.argmax(np.abs(rig.deltas[ARKIT_SHAPES.index("browOuterUpLeft"), :, 1])))
    lid = int(np.argmax(np.abs(rig.deltas[ARKIT_SHAPES.index("eyeBlinkLeft"), :, 1])))
    s = make_rig_session(rig, curves, marker_vertices=[jaw, brow, lid], block_seconds=1.0, n_train=10)
    assert [s.marker_regions[m] for m in s.marker_names[-3:]] == ["lower", "upper", "eyes"]
    assert len(s.rigid_markers) == 6
