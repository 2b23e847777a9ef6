"""Radial basis function network (paper section 3.1): an exact interpolator, f(x) = sum_n w_n phi(|x - x_n|).

The network reproduces `scipy.interpolate.Rbf(..., mode="N-D")` exactly: the same seven kernels (`rbf_kernels`),
the same default shape parameter and the same linear system `A = phi(r) - smooth * I`, solved by one LU
factorisation for all outputs at once. The paper used that scipy class; `Rbf` is legacy API, so the math lives here.

`shape_grid` and `select_shape` implement the paper's shape-parameter search (section 5.2).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import linalg
from scipy.spatial.distance import cdist, pdist, squareform
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from retarget_lab.checks import check_params
from retarget_lab.errors import RetargetError
from retarget_lab.models import params
from retarget_lab.models.linalg import RCOND_MIN, lu_rcond, one_blas_thread
from retarget_lab.models.rbf_kernels import KERNELS, SHAPED_KERNELS, check_kernel
from retarget_lab.models.rbfn_batched import rbf_grid_mse


def default_epsilon(X: np.ndarray) -> float:
    """scipy's default shape parameter, "the average distance between nodes" of the bounding box:
    (product of the non-zero edge lengths / N) ** (1 / number of non-zero edges)."""
    edges = X.max(axis=0) - X.min(axis=0)
    edges = edges[edges != 0]
    if edges.size == 0:  # one sample (or all identical): scipy's formula gives 1.0 for N = 1
        return 1.0
    return float(np.power(np.prod(edges) / X.shape[0], 1.0 / edges.size))


def _solve(phi: np.ndarray, Y: np.ndarray, smooth: float, kernel: str) -> np.ndarray:
    """Solve (phi - smooth * I) W = Y for all columns of Y with one LU factorisation (one BLAS thread: the same
    bits for any thread count), refused when the system is ill-conditioned (`models.linalg.RCOND_MIN`)."""
    A = phi - smooth * np.eye(len(phi))
    with one_blas_thread(), warnings.catch_warnings():
        warnings.simplefilter("ignore", linalg.LinAlgWarning)  # an exact zero pivot: reported below
        lu, piv = linalg.lu_factor(A, check_finite=False)
        W = linalg.lu_solve((lu, piv), Y, check_finite=False)
        value = lu_rcond(lu, A)
    if value < RCOND_MIN or not np.all(np.isfinite(W)):
        where = "model.epsilon" if kernel in SHAPED_KERNELS else "model.kernel"
        raise RetargetError(
            where,
            f"the {kernel} RBF system is singular (reciprocal condition number {value:.1e} < {RCOND_MIN:g}); "
            "try another kernel or epsilon, or set model.smooth > 0",
        )
    return W


class RBFNRegressor(RegressorMixin, BaseEstimator):
    """Exact RBF interpolation of every output, as scipy's `Rbf(mode="N-D")`.

    Parameters
    ----------
    kernel : one of KERNELS: "multiquadric", "inverse", "gaussian", "linear", "cubic", "quintic",
        "thin_plate".
    epsilon : shape parameter (> 0) of multiquadric, inverse and gaussian; None = scipy's default
        (`default_epsilon`). The other kernels ignore it, as scipy does.
    smooth : subtracted from the diagonal of the system; 0 interpolates the training data exactly.

    Learned: centres_ (N, d) the training inputs, coef_ (N, n_outputs), epsilon_ (float used),
    n_features_in_, y_ndim_ (1 or 2: predict returns y's dimensionality).
    """

    _parameter_checks = params.RBFN  # each parameter's type, range or choices, declared once

    def __init__(self, kernel: str = "multiquadric", epsilon: float | None = None, smooth: float = 0.0) -> None:
        self.kernel = kernel
        self.epsilon = epsilon
        self.smooth = smooth

    def fit(self, X, y) -> RBFNRegressor:
        check_params(self)
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True, dtype=np.float64)
        Y = y.reshape(len(y), -1).astype(np.float64)

        d = pdist(X)
        if self.smooth == 0 and np.any(d == 0):
            i, j = np.argwhere(squareform(d) + np.eye(len(X)) == 0)[0]
            raise RetargetError(
                "model.kernel",
                f"the RBF system is singular: training inputs {i} and {j} are identical; "
                "remove duplicate samples or set model.smooth > 0",
            )
        self.epsilon_ = default_epsilon(X) if self.epsilon is None else float(self.epsilon)
        self.coef_ = _solve(KERNELS[self.kernel](squareform(d), self.epsilon_), Y, self.smooth, self.kernel)
        self.centres_ = X.copy()  # validate_data may hand back the caller's own array
        self.y_ndim_ = y.ndim
        return self

    def predict(self, X) -> np.ndarray:
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        with one_blas_thread():
            out = KERNELS[self.kernel](cdist(X, self.centres_), self.epsilon_) @ self.coef_
        return out.ravel() if self.y_ndim_ == 1 else out

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags


def shape_grid(X: np.ndarray, width: float = 2.0, step: float = 0.01) -> np.ndarray:
    """The paper's shape-parameter grid (section 5.2): centre +- width in steps of `step`, where the centre is
    the mean Euclidean distance between distinct training inputs. Values are `centre + k * step` for integer
    k in [-n, n] (no accumulated float drift); non-positive values are skipped (epsilon must be > 0)."""
    centre = float(np.mean(pdist(np.asarray(X, dtype=np.float64))))
    n = int(round(width / step))
    grid = centre + np.arange(-n, n + 1) * step
    return grid[grid > 0]


def select_shape(
    X_train: np.ndarray,
    y_train: np.ndarray,
    X_sel: np.ndarray,
    y_sel: np.ndarray,
    kernel: str,
    grid: np.ndarray | None = None,
    smooth: float = 0.0,
) -> tuple[float | None, np.ndarray]:
    """Fit on (X_train, y_train) for every epsilon in `grid` (default `shape_grid(X_train)`) and return
    (the epsilon with the lowest MSE on (X_sel, y_sel), the MSE for every grid value).

    Kernels without a shape parameter return (None, [their one MSE]). A grid value whose system is singular
    gets MSE inf, ill-conditioned ones included (`models.linalg.RCOND_MIN`). Every grid value is solved in one
    stacked solve (`models.rbfn_batched`)."""
    check_kernel(kernel)
    if kernel not in SHAPED_KERNELS:
        return None, rbf_grid_mse(X_train, y_train, X_sel, y_sel, kernel, None, smooth)
    grid = shape_grid(X_train) if grid is None else np.asarray(grid, dtype=np.float64)
    if grid.size == 0 or np.any(grid <= 0):
        raise RetargetError("model.epsilon", "the shape-parameter grid must be non-empty and positive")
    errors = rbf_grid_mse(X_train, y_train, X_sel, y_sel, kernel, grid, smooth)
    errors[~np.isfinite(errors)] = np.inf  # argmin must never pick a NaN
    if not np.any(np.isfinite(errors)):
        raise RetargetError("model.epsilon", f"the {kernel} RBF system is singular for every grid value")
    return float(grid[np.argmin(errors)]), errors
