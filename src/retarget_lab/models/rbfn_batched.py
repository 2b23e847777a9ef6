"""Every shape value of an RBF kernel's grid in one batched linear solve (the paper's section 5.2 search).

For a grid eps_1..eps_G the systems (phi(r / eps_g) - smooth I) W_g = Y share the distances r but not the
matrix: for the multiquadric, inverse and gaussian kernels no factorisation carries over from one epsilon to
the next. So the G matrices are stacked into one (G, N, N) array and solved by one `np.linalg.solve` call
(LAPACK's LU with partial pivoting per matrix, as `scipy.interpolate.Rbf`), and the predictions of every grid
value are one stacked product. Kernels without a shape parameter need a single solve.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist, pdist, squareform

from retarget_lab.errors import RetargetError
from retarget_lab.models.linalg import RCOND_MIN, one_blas_thread, rcond
from retarget_lab.models.rbf_kernels import KERNELS, SHAPED_KERNELS, check_kernel


def _as_2d(a, n: int) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).reshape(n, -1)


def rbf_grid_predict(
    X_train: np.ndarray,
    Y_train: np.ndarray,
    X_eval: np.ndarray,
    kernel: str,
    grid: np.ndarray | None,
    smooth: float = 0.0,
) -> np.ndarray:
    """Predictions (G, n_eval, m) at X_eval of the RBF network fitted on (X_train, Y_train) for every epsilon
    in `grid`; one (1, n_eval, m) for a kernel without a shape parameter (the grid is ignored, as scipy does).
    A grid value whose system is ill-conditioned (reciprocal condition number below `models.linalg.RCOND_MIN`,
    an exactly singular one included), or whose solution is not finite, gets NaN predictions."""
    check_kernel(kernel)
    X_train, X_eval = np.asarray(X_train, dtype=np.float64), np.asarray(X_eval, dtype=np.float64)
    Y_train = _as_2d(Y_train, len(X_train))
    if kernel in SHAPED_KERNELS:
        eps = np.asarray(grid, dtype=np.float64).reshape(-1, 1, 1)
        if eps.size == 0 or np.any(eps <= 0):
            raise RetargetError("model.epsilon", "the shape-parameter grid must be non-empty and positive")
    else:
        eps = np.ones((1, 1, 1))  # unused by the kernel
    phi = KERNELS[kernel]
    N = len(X_train)
    A = phi(squareform(pdist(X_train))[None], eps) - smooth * np.eye(N)  # (G, N, N)
    B = np.broadcast_to(Y_train, (len(A), *Y_train.shape))
    with one_blas_thread():  # the same bits for any thread count (models.linalg)
        usable = rcond(A) >= RCOND_MIN  # (G,): an ill-conditioned system is no exact interpolant
        W = np.full(B.shape, np.nan)
        try:
            W[usable] = np.linalg.solve(A[usable], B[usable])
        except np.linalg.LinAlgError:  # numpy's LAPACK met an exact zero pivot that scipy's did not: one by one
            for g in np.flatnonzero(usable):
                try:
                    W[g] = np.linalg.solve(A[g], B[g])
                except np.linalg.LinAlgError:
                    pass
        W[~np.isfinite(W).all(axis=(1, 2))] = np.nan
        return phi(cdist(X_eval, X_train)[None], eps) @ W  # (G, n_eval, N) @ (G, N, m)


def rbf_grid_mse(
    X_train: np.ndarray,
    Y_train: np.ndarray,
    X_sel: np.ndarray,
    Y_sel: np.ndarray,
    kernel: str,
    grid: np.ndarray | None,
    smooth: float = 0.0,
) -> np.ndarray:
    """MSE on (X_sel, Y_sel) for every epsilon in `grid` (G,), or (1,) for a kernel without a shape parameter;
    inf where the system is ill-conditioned. Equal to fitting `scipy.interpolate.Rbf` once per grid value."""
    pred = rbf_grid_predict(X_train, Y_train, X_sel, kernel, grid, smooth)
    mse = np.mean((pred - _as_2d(Y_sel, len(X_sel))[None]) ** 2, axis=(1, 2))
    mse[~np.isfinite(mse)] = np.inf
    return mse
