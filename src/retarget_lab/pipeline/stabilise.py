"""Rigid stabilisation: remove head motion so that only facial deformation is left in the markers.

The paper (Costigan et al. 2014, sec. 4.1) stabilises every frame with an "ICP" alignment of 7 rigid markers
(4 headband, 2 temples, nose bridge). Our markers are labelled, so the correspondences ICP would search for
are known and the alignment is a weighted Kabsch solve per frame. The "refinement" is iteratively re-weighted
Kabsch (IRLS with Cauchy weights), which discounts a rigid marker that slides with the skin (a temple marker
when the actor frowns) instead of letting it drag the whole head.

Everything is batched over frames: one einsum and one stacked 3x3 SVD for all frames at once.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.validation import check_is_fitted

from retarget_lab.errors import RetargetError

# Cauchy IRLS: weight w = 1 / (1 + (r / c)^2) with c = CAUCHY_C * sigma. 2.385 gives 95% efficiency under
# Gaussian noise. sigma is estimated per frame from the median residual norm: the norm of 3D isotropic
# Gaussian noise (std sigma) is Maxwell distributed with median 1.5382 * sigma.
CAUCHY_C = 2.385
MAXWELL_MEDIAN = 1.5382
GPA_ITERATIONS = 20  # generalised Procrustes converges in a handful; this is a cap, not a target


def kabsch(source: np.ndarray, target: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid motion (R, t) with R @ source_k + t ~ target_k, batched over leading axes.

    source: (..., K, 3); target: (K, 3) or (..., K, 3) (broadcast against source); weights: (K,) or (..., K),
    non-negative. A point that is NaN in source or target gets weight 0 in its frame (occlusion).
    Returns R (..., 3, 3), a proper rotation (det +1: a reflection is never returned, even for planar or
    mirrored point sets), and t (..., 3). Frames with fewer than 3 points of positive weight are
    underdetermined: their R and t are NaN.

    Minimises sum_k w_k |R s_k + t - t_k|^2: with weighted centroids cs, ct and
    H = sum_k w_k (s_k - cs)(t_k - ct)^T = U S V^T, R = V diag(1, 1, d) U^T with d = sign det(V U^T)
    (d = -1 turns the best reflection into the best proper rotation), and t = ct - R cs.
    """
    src, tgt = np.broadcast_arrays(np.asarray(source, dtype=float), np.asarray(target, dtype=float))
    w = (
        np.ones(src.shape[:-1])
        if weights is None
        else np.broadcast_to(np.asarray(weights, dtype=float), src.shape[:-1])
    )
    if (w < 0).any():
        raise ValueError("kabsch weights must be non-negative")
    w = np.where(np.isfinite(src).all(-1) & np.isfinite(tgt).all(-1), w, 0.0)
    src = np.where(w[..., None] > 0, src, 0.0)  # zero out masked points so NaN * 0 cannot leak into sums
    tgt = np.where(w[..., None] > 0, tgt, 0.0)

    bad = (w > 0).sum(-1) < 3
    wsum = np.where(bad, 1.0, w.sum(-1))[..., None]
    cs = np.einsum("...k,...ki->...i", w, src) / wsum
    ct = np.einsum("...k,...ki->...i", w, tgt) / wsum
    H = np.einsum("...k,...ki,...kj->...ij", w, src - cs[..., None, :], tgt - ct[..., None, :])
    U, _, Vt = np.linalg.svd(H)
    d = np.where(np.linalg.det(U @ Vt) < 0, -1.0, 1.0)
    D = np.stack([np.ones_like(d), np.ones_like(d), d], axis=-1)
    R = np.swapaxes(Vt, -1, -2) * D[..., None, :] @ np.swapaxes(U, -1, -2)
    t = ct - np.einsum("...ij,...j->...i", R, cs)
    R[bad] = np.nan
    t[bad] = np.nan
    return R, t


def apply_rigid(R: np.ndarray, t: np.ndarray, points: np.ndarray) -> np.ndarray:
    """R @ p + t for every point: R (..., 3, 3), t (..., 3), points (..., M, 3)."""
    return np.einsum("...ij,...mj->...mi", R, points) + t[..., None, :]


class Stabiliser(TransformerMixin, BaseEstimator):
    """Move every frame by its own rigid transform so that its rigid markers sit on a fixed reference pose.

    rigid_index: marker indices (into the M markers) of the rigid markers; None = all markers are rigid.
    refine_iterations: rounds of robust re-weighting (0 = plain least squares on the visible rigid markers).
    min_rigid: frames with fewer visible rigid markers than this cannot be aligned reliably (>= 3).

    fit(frames (n, M, 3)) learns `reference_` (K, 3): the generalised Procrustes mean of the rigid markers
    over the usable fit frames, centred at its centroid. Frames with fewer than `min_rigid` visible rigid
    markers are left out of the mean; `fit_rejected_` (n,) bool says which.

    transform(frames (n, M, 3)) -> (n, M, 3) in reference coordinates. A frame with fewer than `min_rigid`
    visible rigid markers comes out all-NaN, never half-aligned. transform keeps no per-call state (it is a
    pure function of the fitted reference, as sklearn expects); the caller asks `rejected_frames(frames)`
    (cheap, the same rule) to report "k frames had fewer than 3 visible rigid markers".

    There is no inverse_transform: weights are predicted from the stabilised markers and never need to be
    mapped back into capture space, and the head motion removed is per frame, not a learned parameter.
    """

    def __init__(self, rigid_index: list[int] | None = None, refine_iterations: int = 0, min_rigid: int = 3):
        self.rigid_index = rigid_index
        self.refine_iterations = refine_iterations
        self.min_rigid = min_rigid

    # ---------------------------------------------------------------- fit / transform
    def fit(self, frames: np.ndarray, y: object = None) -> Stabiliser:
        frames = self._check_frames(frames, fitting=True)
        if int(self.min_rigid) < 3:
            raise RetargetError("preprocess.stabilise", f"min_rigid must be at least 3, got {self.min_rigid}")
        if int(self.refine_iterations) < 0:
            raise RetargetError("preprocess.stabilise", f"refine_iterations must be >= 0, got {self.refine_iterations}")
        n_markers = frames.shape[1]
        idx = np.arange(n_markers) if self.rigid_index is None else np.asarray(self.rigid_index, dtype=int)
        if idx.ndim != 1 or len(idx) < 3:
            raise RetargetError(
                "data.rigid_markers", f"needs at least 3 rigid markers for stabilisation, got {idx.size}"
            )
        if len(set(idx.tolist())) != len(idx):
            raise RetargetError("data.rigid_markers", f"duplicate rigid marker indices {idx.tolist()}")
        if idx.min() < 0 or idx.max() >= n_markers:
            raise RetargetError("data.rigid_markers", f"index out of range for {n_markers} markers: {idx.tolist()}")
        self.rigid_index_ = idx
        self.n_markers_ = n_markers

        self.fit_rejected_ = self.rejected_frames(frames)
        rigid = frames[~self.fit_rejected_][:, idx]
        if len(rigid) == 0:
            raise RetargetError("preprocess.stabilise", f"no frame has at least {self.min_rigid} visible rigid markers")
        visible = np.isfinite(rigid).all(-1)
        if not visible.any(0).all():
            never = idx[~visible.any(0)].tolist()
            raise RetargetError("data.rigid_markers", f"rigid markers {never} are never visible in the usable frames")

        # Generalised Procrustes: start from the most complete frame, align all to the mean, re-average.
        ref = rigid[np.argmax(visible.sum(1))]
        ref = ref - np.nanmean(ref, axis=0)
        for _ in range(GPA_ITERATIONS):
            R, t = self._align(rigid, ref)
            new = np.nanmean(apply_rigid(R, t, rigid), axis=0)
            new -= new.mean(axis=0)
            done = np.nanmax(np.abs(new - ref)) <= 1e-12 * np.abs(new).max()
            ref = new
            if done:
                break
        self.reference_ = ref
        return self

    def transform(self, frames: np.ndarray) -> np.ndarray:
        check_is_fitted(self, "reference_")
        frames = self._check_frames(frames)
        R, t = self._align(frames[:, self.rigid_index_], self.reference_)
        return apply_rigid(R, t, frames)  # rejected frames have NaN R, t: the whole frame becomes NaN

    def rejected_frames(self, frames: np.ndarray) -> np.ndarray:
        """(n,) bool: frames with fewer than `min_rigid` visible rigid markers (transform makes them NaN)."""
        idx = self.rigid_index_ if hasattr(self, "rigid_index_") else self.rigid_index
        frames = np.asarray(frames, dtype=float)
        rigid = frames if idx is None else frames[:, idx]
        return np.isfinite(rigid).all(-1).sum(-1) < self.min_rigid

    # ---------------------------------------------------------------- internals
    def _align(self, rigid: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame (R, t) taking rigid (n, K, 3) onto ref (K, 3); NaN for frames below min_rigid."""
        n = len(rigid)
        R, t = np.full((n, 3, 3), np.nan), np.full((n, 3), np.nan)
        ok = np.isfinite(rigid).all(-1).sum(-1) >= self.min_rigid
        if not ok.any():
            return R, t
        x = rigid[ok]
        Rk, tk = kabsch(x, ref)
        floor = 1e-9 * np.sqrt(np.nanmean(np.sum(ref**2, -1)))  # exact data: residuals ~0, keep weights ~1
        for _ in range(int(self.refine_iterations)):
            r = np.linalg.norm(apply_rigid(Rk, tk, x) - ref, axis=-1)  # (n_ok, K), NaN where occluded
            c = CAUCHY_C * np.maximum(np.nanmedian(r, axis=-1, keepdims=True) / MAXWELL_MEDIAN, floor)
            w = np.nan_to_num(1.0 / (1.0 + (r / c) ** 2))
            Rk, tk = kabsch(x, ref, w)
        R[ok], t[ok] = Rk, tk
        return R, t

    def _check_frames(self, frames: np.ndarray, fitting: bool = False) -> np.ndarray:
        frames = np.asarray(frames, dtype=float)
        m = "M" if fitting else self.n_markers_
        if frames.ndim != 3 or frames.shape[2] != 3 or (not fitting and frames.shape[1] != m):
            raise RetargetError("preprocess.stabilise", f"expected frames of shape (n, {m}, 3), got {frames.shape}")
        return frames
