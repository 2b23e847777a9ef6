"""The linear forward model of one region: marker positions ~ neutral + D w (stabilised coordinates, mm).

    x (3 m,) = neutral (3 m,) + D (3 m, k) w (k,)

`fit_forward` estimates it from labelled poses by ridge regression (the neutral is the unpenalised intercept),
its alpha chosen by exact leave-one-out in closed form (PRESS: e_i / (1 - h_ii) of the hat matrix).
`rig_forward` takes it from a rig instead: each shape's delta at the marker vertices (zero labelled poses),
rotated into the stabiliser's frame by the Kabsch fit of the rig's rigid markers onto the stabiliser's
reference. `reprojection_mm` is the error of predicted weights on the face: the mean distance in mm between
each marker and where the forward model puts it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from retarget_lab.errors import RetargetError

MIN_LOO = 3  # leave-one-out needs 2 poses in every fold


def fit_forward(X: np.ndarray, W: np.ndarray, alphas: Sequence[float]) -> tuple[np.ndarray, np.ndarray, float, list]:
    """(neutral (p,), D (p, k), the chosen alpha, the leave-one-out MSE in mm^2 of every alpha) from poses X
    (n, p) in mm and their weights W (n, k). With fewer than 3 poses no leave-one-out: the middle alpha."""
    X, W = np.asarray(X, dtype=float), np.asarray(W, dtype=float).reshape(len(X), -1)
    alphas = [float(a) for a in alphas]
    Z = np.column_stack([np.ones(len(W)), W])  # the intercept column: the neutral, not penalised
    penalty = np.eye(Z.shape[1])
    penalty[0, 0] = 0.0
    loo = [float("nan")] * len(alphas)
    if len(X) >= MIN_LOO:
        for i, alpha in enumerate(alphas):
            H = Z @ np.linalg.solve(Z.T @ Z + alpha * penalty + 1e-12 * np.eye(Z.shape[1]), Z.T)
            leverage = np.clip(1.0 - np.diag(H), 1e-12, None)
            loo[i] = float(np.mean(((X - H @ X) / leverage[:, None]) ** 2))
        best = int(np.nanargmin(loo))
    else:
        best = len(alphas) // 2
    alpha = alphas[best]
    beta = np.linalg.solve(Z.T @ Z + alpha * penalty + 1e-12 * np.eye(Z.shape[1]), Z.T @ X)
    return beta[0], beta[1:].T.copy(), alpha, loo


def kabsch(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with target ~ source @ R.T + t, least squares over the points (rows)."""
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    U, _, Vt = np.linalg.svd((source - mu_s).T @ (target - mu_t))
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, mu_t - mu_s @ R.T


def rig_forward(
    neutral: np.ndarray, deltas: np.ndarray, rigid: np.ndarray, reference: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """The rig's forward model in stabilised coordinates: `neutral` (M, 3) and `deltas` (S, M, 3) at every
    marker's vertex (mm), `rigid` the rigid markers' indices, `reference` (len(rigid), 3) the stabiliser's
    reference (None: unstabilised, the rig's own frame). Returns (neutral (M, 3), deltas (S, M, 3))."""
    neutral, deltas = np.asarray(neutral, dtype=float), np.asarray(deltas, dtype=float)
    if reference is None:
        return neutral, deltas
    R, t = kabsch(neutral[rigid], np.asarray(reference, dtype=float))
    return neutral @ R.T + t, deltas @ R.T


def region_forward(neutral: np.ndarray, deltas: np.ndarray, markers, shapes) -> tuple[np.ndarray, np.ndarray]:
    """One region's (neutral (3 m,), D (3 m, k)) from the whole face's (M, 3) and (S, M, 3): the pipeline's
    region inputs are the markers' x, y, z in marker order."""
    markers, shapes = np.asarray(markers, dtype=int), np.asarray(shapes, dtype=int)
    D = deltas[np.ix_(shapes, markers)].reshape(len(shapes), -1).T
    return neutral[markers].reshape(-1), D


def reprojection_mm(D: np.ndarray, weights: np.ndarray, markers: np.ndarray, neutral: np.ndarray) -> np.ndarray:
    """(n,) mean marker distance in mm of each frame between `markers` (n, 3 m) and neutral + D w for the
    weights (n, k); NaN where a frame's weights or markers are not finite."""
    markers = np.asarray(markers, dtype=float)
    weights = np.asarray(weights, dtype=float).reshape(len(markers), -1)
    if D.shape != (markers.shape[1], weights.shape[1]):
        raise RetargetError("forward model", f"D is {D.shape}, frames give {(markers.shape[1], weights.shape[1])}")
    residual = (neutral + weights @ D.T - markers).reshape(len(markers), -1, 3)
    return np.linalg.norm(residual, axis=-1).mean(axis=1)
