"""Rigid stabilisation: remove head motion so that only facial deformation is left in the markers.

The paper (Costigan et al. 2014, sec. 4.1) stabilises every frame with an "ICP" alignment of 7 rigid markers
(4 headband, 2 temples, nose bridge). Our markers are labelled, so the correspondences ICP would search for
are known and the alignment is a weighted Kabsch solve per frame. The "refinement" is iteratively re-weighted
Kabsch (IRLS with Cauchy weights), which discounts a rigid marker that slides with the skin (a temple marker
when the actor frowns) instead of letting it drag the whole head.

The stabilisation checks itself. A rigid marker that was knocked and re-stuck, that drifts, or that a ghost
swapped for its neighbour moves the whole head with it in a least-squares fit: every marker of the frame shifts
and the weights go wrong with nothing to show for it. So each frame's fit reports each rigid marker's residual,
its distance from the calibrated rigid layout after the fit (as Vicon's and MotionBuilder's solvers do), and
tests each marker against the others: its
leave-one-out residual (where the frame's other rigid markers put it) shows a marker's whole offset, which a fit
of all markers would spread over the rest. While a frame has more than `min_rigid` markers in use, the one with
the largest leave-one-out residual is left out of the fit if that exceeds `residual_tol_`, learned on the
training frames: RESIDUAL_FACTOR times their median leave-one-out residual. A frame whose last markers still
disagree is unstable: all-NaN, never half-aligned. `rigid_fit` returns the fits with the residuals and which
markers each frame used.

Everything is batched over frames: one einsum and one stacked 3x3 SVD for all frames at once; the refits run
only on the frames that need them.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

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
# A rigid marker is inconsistent with the others when its leave-one-out residual exceeds RESIDUAL_FACTOR x the
# training frames' median one (never less than RESIDUAL_FLOOR x the rigid layout's RMS radius, for noise-free
# data). For a consistent marker it is noise: median 0.37 mm, largest 1.37 mm over all 11 472 frames of the
# embedded session's takes; 0.39 / 1.71 mm over the rig session's 16 126. A factor of 5 (1.89 / 1.93 mm) never
# trips on those clean takes and catches a marker 3 mm off in every frame (tests/unit/test_stabilise.py).
RESIDUAL_FACTOR = 5.0
# A marker's plain residual is its leave-one-out residual times (1 - its leverage in the fit), and no rigid
# marker has a leverage above ~0.6: frames whose largest plain residual is under PRESCREEN x the tolerance hold
# no marker the leave-one-out test would leave out, and skip it (about 1 % of clean frames are tested).
PRESCREEN = 0.3
RESIDUAL_FLOOR = 1e-4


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


@dataclass
class RigidFit:
    """Each frame's rigid fit: R (n, 3, 3), t (n, 3) (NaN for an unstable frame), `residual` (n, K): each
    visible rigid marker's distance from the reference after the fit (NaN where it is not visible; a dropped
    marker keeps its residual, which says how far off it is), `used` (n, K): the markers the fit used."""

    R: np.ndarray
    t: np.ndarray
    residual: np.ndarray
    used: np.ndarray

    @property
    def unstable(self) -> np.ndarray:
        """(n,) bool: too few consistent rigid markers; the frame cannot be stabilised."""
        return ~np.isfinite(self.t).all(axis=-1)

    @property
    def dropped(self) -> np.ndarray:
        """(n,) int: visible rigid markers left out of the frame's fit as inconsistent with the others."""
        return (np.isfinite(self.residual) & ~self.used).sum(axis=-1)

    @property
    def max_residual(self) -> np.ndarray:
        """(n,) the largest residual among the markers the fit used (NaN for an unstable frame)."""
        r = np.where(self.used, self.residual, -np.inf).max(axis=-1, initial=-np.inf)
        return np.where(self.unstable | ~np.isfinite(r), np.nan, r)


class Stabiliser(TransformerMixin, BaseEstimator):
    """Move every frame by its own rigid transform so that its rigid markers sit on a fixed reference pose.

    rigid_index: marker indices (into the M markers) of the rigid markers; None = all markers are rigid.
    refine_iterations: rounds of robust re-weighting (0 = plain least squares on the consistent rigid markers).
    min_rigid: frames with fewer consistent rigid markers than this cannot be aligned reliably (>= 3).

    fit(frames (n, M, 3)) learns `reference_` (K, 3): the generalised Procrustes mean of the rigid markers
    over the usable fit frames, centred at its centroid, and `residual_tol_`: how far a rigid marker may sit
    from it before it counts as inconsistent (module docstring). The mean is taken twice: over every visible
    rigid sample, then over the consistent ones only, so a knocked marker in a training frame does not move
    the reference. `fit_rejected_` (n,) bool says which fit frames had too few visible rigid markers.

    transform(frames (n, M, 3)) -> (n, M, 3) in reference coordinates, each frame fitted on its consistent
    rigid markers. An unstable frame comes out all-NaN, never half-aligned. transform keeps no per-call
    state (it is a pure function of the fitted reference, as sklearn expects); `rigid_fit(frames)` gives the
    fits with their residuals, and `rejected_frames(frames)` which frames are unstable.

    There is no inverse_transform: weights are predicted from the stabilised markers and never need to be
    mapped back into capture space, and the head motion removed is per frame, not a learned parameter.
    """

    def __init__(self, rigid_index: list[int] | None = None, refine_iterations: int = 0, min_rigid: int = 3):
        self.rigid_index = rigid_index
        self.refine_iterations = refine_iterations
        self.min_rigid = min_rigid

    _memo = None  # the last (input, RigidFit): a cache, not state (a pure function of the inputs and the fit)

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

        self.fit_rejected_ = self._too_few_visible(frames[:, idx])
        rigid = frames[~self.fit_rejected_][:, idx]
        if len(rigid) == 0:
            raise RetargetError("preprocess.stabilise", f"no frame has at least {self.min_rigid} visible rigid markers")
        visible = np.isfinite(rigid).all(-1)
        if not visible.any(0).all():
            never = idx[~visible.any(0)].tolist()
            raise RetargetError("data.rigid_markers", f"rigid markers {never} are never visible in the usable frames")

        start = rigid[np.argmax(visible.sum(1))]  # the most complete frame
        ref = self._procrustes(rigid, start - np.nanmean(start, axis=0), robust=False)
        residual = self._loo_residuals(rigid, ref, visible & (visible.sum(-1, keepdims=True) > self.min_rigid))
        floor = RESIDUAL_FLOOR * np.sqrt(np.mean(np.sum(ref**2, -1)))
        median = np.nanmedian(residual) if np.isfinite(residual).any() else np.inf  # 3 markers: nothing to test
        self.residual_tol_ = float(max(RESIDUAL_FACTOR * median, floor))
        self.reference_ = ref
        if self.rigid_fit(frames[~self.fit_rejected_]).dropped.any():  # clean frames keep the plain mean's bits
            self.reference_ = self._procrustes(rigid, ref, robust=True)
        return self

    def transform(self, frames: np.ndarray) -> np.ndarray:
        fit = self.rigid_fit(frames)
        return apply_rigid(fit.R, fit.t, np.asarray(frames, dtype=float))  # unstable frames: NaN R, t, all NaN

    def rigid_fit(self, frames: np.ndarray) -> RigidFit:
        """Each frame's fit on its consistent rigid markers, with every rigid marker's residual."""
        check_is_fitted(self, "reference_")
        frames = self._check_frames(frames)
        return self._robust_fit(frames[:, self.rigid_index_], self.reference_)

    def rejected_frames(self, frames: np.ndarray) -> np.ndarray:
        """(n,) bool: frames that cannot be stabilised (transform makes them NaN): fewer than `min_rigid`
        visible rigid markers, or (once fitted) fewer than `min_rigid` that agree with each other."""
        if hasattr(self, "reference_"):
            return self.rigid_fit(frames).unstable
        frames = np.asarray(frames, dtype=float)
        return self._too_few_visible(frames if self.rigid_index is None else frames[:, self.rigid_index])

    # ---------------------------------------------------------------- internals
    def _too_few_visible(self, rigid: np.ndarray) -> np.ndarray:
        return np.isfinite(rigid).all(-1).sum(-1) < self.min_rigid

    def _procrustes(self, rigid: np.ndarray, ref: np.ndarray, robust: bool) -> np.ndarray:
        """Generalised Procrustes from `ref`: align all frames to the mean, re-average, until it settles. Robust:
        each frame on its consistent markers, and the mean over the samples the fits used."""
        for _ in range(GPA_ITERATIONS):
            if robust:
                fit = self._robust_fit(rigid, ref)
                aligned = np.where(fit.used[..., None], apply_rigid(fit.R, fit.t, rigid), np.nan)
            else:
                aligned = apply_rigid(*self._align(rigid, ref), rigid)
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a marker no fit used: it keeps its place
                new = np.nanmean(aligned, axis=0)
            new = np.where(np.isfinite(new), new, ref)
            new -= new.mean(axis=0)
            done = np.nanmax(np.abs(new - ref)) <= 1e-12 * np.abs(new).max()
            ref = new
            if done:
                break
        return ref

    def _robust_fit(self, rigid: np.ndarray, ref: np.ndarray) -> RigidFit:
        """Fit every frame on its consistent rigid markers: while a frame has more than `min_rigid` markers in
        use, the one farthest from where the others put it (its leave-one-out residual) is left out if that
        exceeds the tolerance. A frame whose last markers still disagree (plain residual above it) is unstable.
        Only frames whose plain residual exceeds PRESCREEN x the tolerance are tested one marker at a time."""
        key = (rigid.tobytes(), rigid.shape, ref.tobytes(), getattr(self, "residual_tol_", None))
        if self._memo is not None and self._memo[0] == key:  # encode, flags and checks ask for the same fit
            return self._memo[1]
        used = np.isfinite(rigid).all(-1)
        R, t = self._align(rigid, ref, used)
        residual = np.linalg.norm(apply_rigid(R, t, rigid) - ref, axis=-1)
        tol = getattr(self, "residual_tol_", np.inf)  # a model saved before the residual check: none
        rows = np.arange(len(rigid))
        while True:
            rows = rows[(_worst(residual[rows], used[rows]) > PRESCREEN * tol) & (used[rows].sum(-1) > self.min_rigid)]
            if not len(rows):
                break
            loo = self._loo_residuals(rigid[rows], ref, used[rows])
            worst = np.argmax(np.where(np.isfinite(loo), loo, -np.inf), axis=-1)
            out = loo[np.arange(len(rows)), worst] > tol
            rows, worst = rows[out], worst[out]
            used[rows, worst] = False
            R[rows], t[rows] = self._align(rigid[rows], ref, used[rows])
            residual[rows] = np.linalg.norm(apply_rigid(R[rows], t[rows], rigid[rows]) - ref, axis=-1)
        unstable = (used.sum(-1) < self.min_rigid) | (_worst(residual, used) > tol)
        R[unstable], t[unstable] = np.nan, np.nan
        fit = RigidFit(R, t, residual, used)
        self._memo = (key, fit)
        return fit

    def _loo_residuals(self, rigid: np.ndarray, ref: np.ndarray, used: np.ndarray) -> np.ndarray:
        """(n, K): each used marker's distance from the reference under the fit of the frame's other used
        markers (NaN for a marker not in use). A marker that moved shows its whole offset here, where the fit
        of all markers would spread it over the others."""
        loo = np.full(used.shape, np.nan)
        for k in range(rigid.shape[1]):
            others = used.copy()
            others[:, k] = False
            R, t = self._align(rigid, ref, others)
            r = np.linalg.norm(apply_rigid(R, t, rigid[:, k : k + 1])[:, 0] - ref[k], axis=-1)
            loo[:, k] = np.where(used[:, k], r, np.nan)
        return loo

    def _align(self, rigid: np.ndarray, ref: np.ndarray, used: np.ndarray | None = None):
        """Per-frame (R, t) taking rigid (n, K, 3) onto ref (K, 3) on the `used` markers (default: the visible
        ones), re-weighted `refine_iterations` times; NaN for frames below min_rigid."""
        n = len(rigid)
        used = np.isfinite(rigid).all(-1) if used is None else used
        R, t = np.full((n, 3, 3), np.nan), np.full((n, 3), np.nan)
        ok = used.sum(-1) >= self.min_rigid
        if not ok.any():
            return R, t
        x, w0 = rigid[ok], used[ok].astype(float)
        Rk, tk = kabsch(x, ref, w0)
        floor = 1e-9 * np.sqrt(np.nanmean(np.sum(ref**2, -1)))  # exact data: residuals ~0, keep weights ~1
        for _ in range(int(self.refine_iterations)):
            r = np.linalg.norm(apply_rigid(Rk, tk, x) - ref, axis=-1)  # (n_ok, K), NaN where occluded
            r = np.where(w0 > 0, r, np.nan)
            c = CAUCHY_C * np.maximum(np.nanmedian(r, axis=-1, keepdims=True) / MAXWELL_MEDIAN, floor)
            w = np.nan_to_num(w0 / (1.0 + (r / c) ** 2))
            Rk, tk = kabsch(x, ref, w)
        R[ok], t[ok] = Rk, tk
        return R, t

    def _check_frames(self, frames: np.ndarray, fitting: bool = False) -> np.ndarray:
        frames = np.asarray(frames, dtype=float)
        m = "M" if fitting else self.n_markers_
        if frames.ndim != 3 or frames.shape[2] != 3 or (not fitting and frames.shape[1] != m):
            raise RetargetError("preprocess.stabilise", f"expected frames of shape (n, {m}, 3), got {frames.shape}")
        return frames


def _worst(residual: np.ndarray, used: np.ndarray) -> np.ndarray:
    """(n,) the largest residual among each frame's used markers (-inf when none is used)."""
    return np.where(used & np.isfinite(residual), residual, -np.inf).max(axis=-1)
