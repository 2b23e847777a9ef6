"""The embedded capture session: shape of the data, determinism, capture artefacts, and that it is learnable
by the paper's pipeline but not trivially (a proxy pipeline lives here; stabilise.py is tested elsewhere)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.interpolate import Rbf
from sklearn.decomposition import PCA
from sklearn.linear_model import LinearRegression
from sklearn.preprocessing import MinMaxScaler, StandardScaler

from retarget_lab import RetargetError
from retarget_lab.data import embedded as syn
from retarget_lab.pipeline.session import RIGID
from retarget_lab.pipeline.shapes import ARKIT_SHAPES, FACS_TO_ARKIT, SHAPE_REGIONS

CLIP_SECONDS = {"neutral": 8, "anger": 9, "fear": 8, "sad": 10, "happy": 10, "monologue": 11}


@pytest.fixture(scope="module")
def session():
    started = time.perf_counter()
    s = syn.make_session()
    print(f"\nmake_session(): {time.perf_counter() - started:.2f} s")
    return s


# ------------------------------------------------------------------------------------------- shapes.py
def test_shape_set():
    assert len(ARKIT_SHAPES) == 51 == len(set(ARKIT_SHAPES))
    assert "tongueOut" not in ARKIT_SHAPES
    assert ARKIT_SHAPES[:3] == ["browDownLeft", "browDownRight", "browInnerUp"]
    assert set(SHAPE_REGIONS.values()) == {"upper", "eyes", "lower"}
    assert SHAPE_REGIONS["cheekSquintLeft"] == "eyes" and SHAPE_REGIONS["cheekPuff"] == "lower"
    for au, weights in FACS_TO_ARKIT.items():
        assert set(weights) <= set(ARKIT_SHAPES), au
        assert all(0 < w <= 1 for w in weights.values()), au


def test_every_au_moves_the_face():
    actor = syn.make_actor(np.random.default_rng(0))
    for au in syn.AUS:
        a = np.zeros((2, len(syn.AUS)))
        a[1, syn.AUS.index(au)] = 1.0
        moved = np.linalg.norm(np.diff(syn.face(actor, a), axis=0), axis=-1).max()
        assert moved > (0.5 if au else -1), f"AU{au} moves nothing"


# ------------------------------------------------------------------------------------------- structure
def test_counts(session):
    session.validate()
    assert len(session.marker_names) == 59 and len(session.rigid_markers) == 7
    assert {"HeadFrontLeft", "LTemple", "RTemple", "NoseBridge"} <= set(session.rigid_markers)
    assert {"LBrowInner", "LUpperLid", "MouthCornerL", "Chin"} <= set(session.marker_names)
    assert len(session.shape_names) == 51
    counts = session.labels["split"].value_counts()
    assert (counts["train"], counts["val"], counts["test"]) == (33, 9, 9)
    assert set(session.labels.loc[session.labels["split"] == "train", "take"]) == {"facs"}
    assert set(session.labels.loc[session.labels["split"] != "train", "take"]) <= set(CLIP_SECONDS)
    for take, seconds in CLIP_SECONDS.items():
        assert session.takes[take].shape == (seconds * 120, 59, 3)
    assert set(session.takes) == {"facs", *CLIP_SECONDS}
    for take, arr in session.takes.items():
        assert session.meta["truth"][take].shape == (len(arr), 51)
    w = session.labels[session.shape_names].to_numpy()
    assert w.min() >= 0 and w.max() <= 1


def test_regions(session):
    assert session.regions and set(session.regions) == {"upper", "eyes", "lower"}
    for region in session.regions:
        assert session.markers_in(region) and session.shapes_in(region)
    assert set(session.markers_in(RIGID)) == set(session.rigid_markers)


def test_face_is_human_sized(session):
    rest = syn.make_actor(np.random.default_rng(0)).rest
    width, height, _ = rest.max(0) - rest.min(0)
    assert 110 < width < 160 and 150 < height < 210


@pytest.mark.slow
def test_n_poses_and_frames():
    s = syn.make_session(n_poses=40, n_val_frames=3, n_test_frames=5, rate=60.0)
    counts = s.labels["split"].value_counts()
    assert (counts["train"], counts["val"], counts["test"]) == (40, 3, 5)
    assert len(s.takes["happy"]) == 600
    assert len(syn.make_session(n_poses=60).meta["poses"]) == 60  # random combinations beyond the list


# ------------------------------------------------------------------------------------------- determinism
@pytest.mark.slow
def test_deterministic_for_a_seed():
    a, b = syn.make_session(seed=3), syn.make_session(seed=3)
    for take in a.takes:
        assert np.array_equal(a.takes[take], b.takes[take], equal_nan=True)
        assert np.array_equal(a.meta["truth"][take], b.meta["truth"][take])
    assert a.labels.equals(b.labels)
    c = syn.make_session(seed=4)
    assert not np.array_equal(a.takes["facs"], c.takes["facs"], equal_nan=True)
    assert not a.labels.equals(c.labels)


def test_generation_time():
    started = time.perf_counter()
    syn.make_session(seed=1)
    seconds = time.perf_counter() - started
    print(f"\nmake_session(seed=1): {seconds:.2f} s")
    assert seconds < 10


# ------------------------------------------------------------------------------------------ capture artefacts
def test_gaps(session):
    rigid = session.layout.marker_index(session.rigid_markers)
    for take in CLIP_SECONDS:
        assert np.isnan(session.takes[take]).any(), take
    assert any(np.isnan(session.takes[t][:, rigid]).any() for t in CLIP_SECONDS), "rigid never occluded"
    frames, _ = session.labelled("train")
    assert not np.isnan(frames).any()
    for split in ("val", "test"):
        assert not np.isnan(session.labelled(split)[0]).any()
    nan = np.isnan(session.takes["happy"][..., 0])
    runs = np.diff(np.concatenate([[0], nan[:, nan.any(0)].any(1).astype(int), [0]]))
    assert (runs != 0).any()


def test_at_most_four_rigid_markers_occluded():
    s = syn.make_session(gap_rate=40.0)
    rigid = s.layout.marker_index(s.rigid_markers)
    assert max(np.isnan(arr[:, rigid, 0]).sum(1).max() for arr in s.takes.values()) <= 4
    assert not np.isnan(s.labelled("test")[0]).any()


def test_head_moves(session):
    rigid = session.layout.marker_index(session.rigid_markers)
    for take, arr in session.takes.items():
        travel = np.nanmax(arr[:, rigid], axis=0) - np.nanmin(arr[:, rigid], axis=0)
        assert np.linalg.norm(travel, axis=-1).min() > 5.0, take  # several mm before stabilisation


def test_no_motion_no_noise_is_rigid():
    s = syn.make_session(noise_mm=0.0, head_rotation_deg=0.0, head_translation_mm=0.0, gap_rate=0.0)
    rigid = s.layout.marker_index(s.rigid_markers)
    head = s.takes["facs"][:, rigid]
    assert np.abs(head - head[0]).max() < 0.6  # only the temples bulge a little with the jaw


# ------------------------------------------------------------------------------------------- knobs
@pytest.mark.parametrize(
    "knob, value",
    [
        ("seed", -1), ("seed", 1.5), ("n_poses", 1), ("n_poses", True), ("noise_mm", -0.1),
        ("noise_mm", float("nan")), ("head_rotation_deg", 90.0), ("head_translation_mm", -1.0),
        ("gap_rate", -1.0), ("max_gap_frames", 0), ("label_noise", 2.0), ("n_val_frames", -1),
        ("n_test_frames", 1000), ("rate", 0.0), ("identity_jitter", -0.1),
    ],
)  # fmt: skip
def test_bad_knobs(knob, value):
    with pytest.raises(RetargetError) as err:
        syn.make_session(**{knob: value})
    assert err.value.where == f"data.{knob}"
    assert "\n" not in str(err.value)


# ------------------------------------------------------------------------------------------- non-linearity
def test_face_model_is_not_linear():
    actor = syn.make_actor(np.random.default_rng(0))

    def pose(**aus: float) -> np.ndarray:
        a = np.zeros((1, len(syn.AUS)))
        for name, v in aus.items():
            a[0, syn.AUS.index(int(name[2:]))] = v
        return syn.face(actor, a)[0]

    neutral = pose()
    for au in ("au12", "au26", "au1", "au45"):
        full, half = pose(**{au: 1.0}) - neutral, pose(**{au: 0.5}) - neutral
        assert np.abs(full - 2 * half).max() > 0.2, au  # saturation / rotation: not proportional
    smile, jaw, both = pose(au12=1.0) - neutral, pose(au26=1.0) - neutral, pose(au12=1.0, au26=1.0) - neutral
    assert np.abs(both - smile - jaw).max() > 0.5  # the jaw carries the smile
    lid = syn.make_actor(np.random.default_rng(0)).names.index("LUpperLid")
    blink = pose(au45=1.0)[lid] - neutral[lid]
    squint_blink = pose(au44=1.0, au45=1.0)[lid] - pose(au44=1.0)[lid]
    assert np.linalg.norm(squint_blink) < 0.8 * np.linalg.norm(blink)  # a squint hides part of the blink


# ------------------------------------------------------------------------------------------- quality gate
def _kabsch_stabilise(frames: np.ndarray, rigid: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Move each frame so that its visible rigid markers best match the reference (least squares)."""
    out = np.empty_like(frames)
    for i, frame in enumerate(frames):
        ok = ~np.isnan(frame[rigid, 0])
        p, q = frame[rigid][ok], reference[ok]
        pc, qc = p.mean(0), q.mean(0)
        u, _, vt = np.linalg.svd((p - pc).T @ (q - qc))
        r = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
        out[i] = (frame - pc) @ r + qc
    return out


def proxy_scores(session) -> dict[str, dict[str, float]]:
    """The paper's RBFN pipeline per region, with the shape parameter chosen on "val" (section 5.2)."""
    layout = session.layout
    rigid = layout.marker_index(session.rigid_markers)
    (xtr, ytr), (xva, yva), (xte, yte) = (session.labelled(s) for s in ("train", "val", "test"))
    reference = xtr[0, rigid]
    xtr, xva, xte = (_kabsch_stabilise(x, rigid, reference) for x in (xtr, xva, xte))
    scores = {}
    for region in session.regions:
        mi = layout.marker_index(session.markers_in(region))
        si = layout.shape_index(session.shapes_in(region))
        flat = [x[:, mi].reshape(len(x), -1) for x in (xtr, xva, xte)]
        std = StandardScaler().fit(flat[0])
        pca = PCA(0.85).fit(std.transform(flat[0]))
        scale = MinMaxScaler().fit(pca.transform(std.transform(flat[0])))
        ptr, pva, pte = (scale.transform(pca.transform(std.transform(f))) for f in flat)

        def mse(pred: np.ndarray, truth: np.ndarray, si: np.ndarray = si) -> float:
            return float(np.mean((np.clip(pred, 0.0, 1.0) - truth[:, si]) ** 2))

        best = None
        for eps in (0.01, 0.1, 0.3, None):  # None: scipy's default, the mean spacing of the nodes
            shape = {"epsilon": eps} if eps else {}
            rbf = Rbf(*ptr.T, ytr[:, si], function="multiquadric", mode="N-D", **shape)
            val = mse(rbf(*pva.T), yva)
            if best is None or val < best[0]:
                best = (val, mse(rbf(*pte.T), yte))
        linear = LinearRegression().fit(std.transform(flat[0]), ytr[:, si])
        scores[region] = {
            "pcs": pca.n_components_,
            "rbf": best[1],
            "linear": mse(linear.predict(std.transform(flat[2])), yte),
            "mean": mse(np.broadcast_to(ytr[:, si].mean(0), (len(yte), len(si))), yte),
        }
    return scores


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_learnable_but_not_linear(seed):
    scores = proxy_scores(syn.make_session(seed=seed))
    for region, s in scores.items():
        print(
            f"seed {seed} {region:>5}: {s['pcs']} PCs, test MSE rbf {s['rbf']:.4f}  "
            f"linear {s['linear']:.4f}  mean {s['mean']:.4f}"
        )
    for region, s in scores.items():
        assert s["rbf"] < 0.8 * s["mean"], region
    assert any(s["linear"] > 1.5 * s["rbf"] for s in scores.values())
