import numpy as np
import pytest
from sklearn.base import clone

from retarget_lab.errors import RetargetError
from retarget_lab.pipeline.stabilise import Stabiliser, apply_rigid, kabsch

rng = np.random.default_rng(0)


def random_rotations(n: int, r: np.random.Generator = rng) -> np.ndarray:
    """Uniform random rotations (n, 3, 3) from unit quaternions: all angles up to 180 degrees."""
    q = r.normal(size=(n, 4))
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    ).transpose(2, 0, 1)


def face(n_markers: int = 20, r: np.random.Generator = rng) -> np.ndarray:
    """A fixed face in mm: markers on a rough ellipsoid of head size."""
    return r.normal(size=(n_markers, 3)) * [70.0, 90.0, 40.0]


RIGID = [0, 1, 2, 3, 4, 5, 6]  # 4 headband, 2 temples, nose bridge


def moving_head(n_frames: int, noise: float = 0.0, r: np.random.Generator = rng):
    """The fixed face under random per-frame head motion; returns (frames, face, R, t)."""
    f = face(r=r)
    R = random_rotations(n_frames, r)
    t = r.normal(size=(n_frames, 3)) * 200
    frames = apply_rigid(R, t, f) + r.normal(size=(n_frames, len(f), 3)) * noise
    return frames, f, R, t


# ---------------------------------------------------------------- kabsch
def test_kabsch_recovers_rigid_motion_batched():
    src = face()
    R_true, t_true = random_rotations(500), rng.normal(size=(500, 3)) * 300
    tgt = apply_rigid(R_true, t_true, src)
    R, t = kabsch(np.broadcast_to(src, tgt.shape), tgt)
    np.testing.assert_allclose(R, R_true, atol=1e-9)
    np.testing.assert_allclose(t, t_true, atol=1e-9)
    # the other direction: batched source onto a single target
    R_inv, t_inv = kabsch(tgt, src)
    np.testing.assert_allclose(apply_rigid(R_inv, t_inv, tgt), np.broadcast_to(src, tgt.shape), atol=1e-9)


def test_kabsch_ignores_nan_points_per_frame():
    src = face(10)
    R_true, t_true = random_rotations(200), rng.normal(size=(200, 3)) * 100
    moved = apply_rigid(R_true, t_true, src)
    moved[rng.uniform(size=moved.shape[:2]) < 0.4] = np.nan  # occlusions (some frames end with < 3 points)
    R, t = kabsch(moved, src)  # moved frames onto the fixed src: inverse of the true motion
    ok = np.isfinite(moved).all(-1).sum(-1) >= 3
    assert (~ok).any() and ok.sum() > 150
    np.testing.assert_allclose(R[ok], np.swapaxes(R_true[ok], 1, 2), atol=1e-9)
    np.testing.assert_allclose(t[ok], -np.einsum("nji,nj->ni", R_true[ok], t_true[ok]), atol=1e-9)
    assert np.isnan(R[~ok]).all() and np.isnan(t[~ok]).all()


def test_kabsch_never_returns_a_reflection():
    src = face(8)
    src_planar = src * [1, 1, 0]  # exactly planar: the SVD cannot tell the normal's sign
    src_near = src_planar + rng.normal(size=src.shape) * 1e-6
    for s in (src_planar, src_near):
        R_true = random_rotations(100)
        R, t = kabsch(np.broadcast_to(s, (100, 8, 3)), apply_rigid(R_true, np.zeros((100, 3)), s))
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
        np.testing.assert_allclose(R, R_true, atol=1e-5)
    mirrored = src * [-1, 1, 1]  # the best orthogonal fit is a reflection; Kabsch must stay proper
    R, _ = kabsch(src, mirrored)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_kabsch_weights_are_respected():
    src = face(10)
    R_true, t_true = random_rotations(1)[0], rng.normal(size=3) * 100
    tgt = apply_rigid(R_true, t_true, src)
    tgt[0] += 500  # a gross outlier
    w = np.ones(10)
    w[0] = 0
    R, t = kabsch(src, tgt, w)
    np.testing.assert_allclose(R, R_true, atol=1e-9)
    np.testing.assert_allclose(t, t_true, atol=1e-9)
    R_bad, _ = kabsch(src, tgt)
    assert np.abs(R_bad - R_true).max() > 1e-3
    # weights are relative: scaling them changes nothing; weight 0 equals a NaN point
    np.testing.assert_allclose(kabsch(src, tgt, w * 7.5)[0], R, atol=1e-12)
    tgt_nan = tgt.copy()
    tgt_nan[0] = np.nan
    np.testing.assert_allclose(kabsch(src, tgt_nan)[0], R, atol=1e-12)
    with pytest.raises(ValueError, match="non-negative"):
        kabsch(src, tgt, -w)


# ---------------------------------------------------------------- Stabiliser
def residual(aligned: np.ndarray, markers=slice(None)) -> float:
    """RMS deviation of the aligned frames from their mean: a fixed face should align onto one pose."""
    x = aligned[:, markers]
    return float(np.sqrt(np.nanmean(np.sum((x - np.nanmean(x, axis=0)) ** 2, -1))))


def test_stabiliser_removes_head_motion():
    noise = 0.05  # mm
    frames, f, _, _ = moving_head(300, noise)
    st = Stabiliser(rigid_index=RIGID).fit(frames)
    aligned = st.transform(frames)
    assert aligned.shape == frames.shape
    assert residual(frames) > 100  # head motion dominates before
    assert residual(aligned) < 3 * noise * np.sqrt(3)  # noise level after (RMS of a 3D noise vector ~ 0.087)
    np.testing.assert_allclose(st.reference_.mean(0), 0, atol=1e-9)
    assert st.reference_.shape == (7, 3) and not st.fit_rejected_.any()
    # the reference is the face's rigid part up to a rigid motion, with the GPA mean's noise averaged down
    R, t = kabsch(f[RIGID], st.reference_)
    assert np.sqrt(np.mean(np.sum((apply_rigid(R, t, f[RIGID]) - st.reference_) ** 2, -1))) < noise


def test_stabiliser_exact_without_noise():
    frames, f, _, _ = moving_head(50)
    aligned = Stabiliser(rigid_index=RIGID).fit_transform(frames)
    assert residual(aligned) < 1e-9


def test_frames_with_two_rigid_markers_are_rejected_and_reported():
    frames, _, _, _ = moving_head(40, 0.05)
    frames[[5, 17], 2:7] = np.nan  # only rigid markers 0 and 1 remain
    frames[9, 3:7] = np.nan  # three remain: still usable
    st = Stabiliser(rigid_index=RIGID).fit(frames)
    expected = np.zeros(40, bool)
    expected[[5, 17]] = True
    np.testing.assert_array_equal(st.fit_rejected_, expected)
    np.testing.assert_array_equal(st.rejected_frames(frames), expected)
    aligned = st.transform(frames)
    assert np.isnan(aligned[[5, 17]]).all()
    keep = ~expected
    assert np.isfinite(aligned[keep][:, 7:]).all()
    assert residual(aligned[keep]) < 0.5


def test_stabiliser_errors():
    frames, _, _, _ = moving_head(10)
    with pytest.raises(RetargetError, match="data.rigid_markers"):
        Stabiliser(rigid_index=[0, 1]).fit(frames)
    with pytest.raises(RetargetError, match="data.rigid_markers"):
        Stabiliser(rigid_index=[0, 1, 99]).fit(frames)
    hidden = frames.copy()
    hidden[:, 2:7] = np.nan
    with pytest.raises(RetargetError) as err:
        Stabiliser(rigid_index=RIGID).fit(hidden)
    assert str(err.value) == "preprocess.stabilise: no frame has at least 3 visible rigid markers"
    st = Stabiliser(rigid_index=RIGID).fit(frames)
    with pytest.raises(RetargetError, match=r"expected frames of shape \(n, 20, 3\)"):
        st.transform(frames[:, :10])
    with pytest.raises(RetargetError, match="min_rigid"):
        Stabiliser(rigid_index=RIGID, min_rigid=2).fit(frames)


@pytest.mark.slow
def test_refinement_discounts_a_sliding_rigid_marker():
    r = np.random.default_rng(1)
    noise, n = 0.05, 300
    frames, _, R, _ = moving_head(n, noise, r)
    # marker 4 (a temple) slides with the skin by up to ~8 mm, in head coordinates, independently per frame
    slide = r.normal(size=(n, 3)) * 4.0
    frames[:, 4] += np.einsum("nij,nj->ni", R, slide)
    others = [i for i in range(20) if i != 4]
    plain = residual(Stabiliser(rigid_index=RIGID).fit_transform(frames), others)
    robust = residual(Stabiliser(rigid_index=RIGID, refine_iterations=10).fit_transform(frames), others)
    assert robust < 0.5 * plain
    assert robust < 3 * noise * np.sqrt(3)


def test_refinement_changes_nothing_on_clean_data():
    frames, _, _, _ = moving_head(30)
    a = Stabiliser(rigid_index=RIGID).fit_transform(frames)
    b = clone(Stabiliser(rigid_index=RIGID, refine_iterations=5)).fit_transform(frames)
    np.testing.assert_allclose(a, b, atol=1e-9)
