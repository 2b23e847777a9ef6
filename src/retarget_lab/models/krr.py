"""Kernel ridge regression with a Gaussian (RBF) kernel, its two hyper-parameters chosen by leave-one-out
cross-validation on the training poses (never on validation or test frames).

    f(x) = mean(Y) + sum_n c_n exp(-gamma |x - x_n|^2),   (K + alpha I) c = Y - mean(Y)

The final fit is scikit-learn's `KernelRidge`; the fitted state is plain arrays (X_fit_, dual_coef_, y_mean_,
gamma_, alpha_), so retarget_lab.io.model_files saves it without pickle and `predict` needs nothing else.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist, pdist
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.kernel_ridge import KernelRidge
from sklearn.utils.validation import check_is_fitted, validate_data

from retarget_lab.checks import check_params
from retarget_lab.errors import RetargetError
from retarget_lab.models import params
from retarget_lab.models.linalg import RCOND_MIN

MIN_CV_SAMPLES = 3  # leave-one-out needs at least 2 poses in every fold


def median_distance(X: np.ndarray) -> float:
    """The median distance between training inputs (1.0 when all coincide): the unit of the length scales."""
    d = pdist(X)
    d = d[d > 0]
    return float(np.median(d)) if d.size else 1.0


class KRRRegressor(RegressorMixin, BaseEstimator):
    """Kernel ridge regression, RBF kernel, alpha and length scale selected by leave-one-out CV.

    Parameters
    ----------
    alphas : ridge strengths to try (> 0).
    length_scales : kernel widths to try, in units of the median distance between training inputs;
        gamma = 1 / (2 (scale * median distance)^2). One value in each list fixes that hyper-parameter.

    Learned: X_fit_, dual_coef_ (N, n_outputs), y_mean_ (n_outputs,), gamma_, alpha_, length_scale_ (the
    chosen multiple), cv_mse_ (len(length_scales), len(alphas)) leave-one-out MSE of every pair (NaN when
    fewer than 3 samples: no CV, the middle of each grid), n_features_in_, y_ndim_.
    """

    _parameter_checks = params.KRR  # each parameter's type, range or choices, declared once

    def __init__(
        self,
        alphas: tuple = (1e-4, 1e-3, 1e-2, 1e-1, 1.0),
        length_scales: tuple = (0.25, 0.5, 1.0, 2.0, 4.0),
    ) -> None:
        self.alphas = alphas
        self.length_scales = length_scales

    def fit(self, X, y) -> KRRRegressor:
        checked = check_params(self)
        alphas, scales = np.asarray(checked["alphas"]), np.asarray(checked["length_scales"])
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True, dtype=np.float64)
        Y = y.reshape(len(y), -1).astype(np.float64)
        unit = median_distance(X)
        gammas = 1.0 / (2.0 * (scales * unit) ** 2)
        if len(X) >= MIN_CV_SAMPLES:
            self.cv_mse_ = loo_mse(X, Y, gammas, alphas)
            if not np.isfinite(self.cv_mse_).any():
                raise RetargetError(
                    "model.alphas",
                    f"every pair with these alphas gives a system with rcond < {RCOND_MIN:g}; use larger ones",
                )
            i, j = np.unravel_index(np.argmin(self.cv_mse_), self.cv_mse_.shape)
        else:
            self.cv_mse_ = np.full((len(scales), len(alphas)), np.nan)
            i, j = len(scales) // 2, len(alphas) // 2
        self.gamma_, self.alpha_, self.length_scale_ = float(gammas[i]), float(alphas[j]), float(scales[i])
        self.y_mean_ = Y.mean(axis=0)
        krr = KernelRidge(alpha=self.alpha_, kernel="rbf", gamma=self.gamma_).fit(X, Y - self.y_mean_)
        self.dual_coef_ = np.asarray(krr.dual_coef_, dtype=np.float64).reshape(len(X), -1)
        self.X_fit_ = X.copy()
        self.y_ndim_ = y.ndim
        return self

    def predict(self, X) -> np.ndarray:
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        out = self.y_mean_ + np.exp(-self.gamma_ * cdist(X, self.X_fit_, "sqeuclidean")) @ self.dual_coef_
        return out.ravel() if self.y_ndim_ == 1 else out

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags


def loo_mse(X: np.ndarray, Y: np.ndarray, gammas: np.ndarray, alphas: np.ndarray) -> np.ndarray:
    """Exact leave-one-out MSE (len(gammas), len(alphas)): each pose predicted by the model fitted on the
    others, its target mean included (the held-out pose never leaks in), in closed form.

    With A = K + alpha I, fold i's coefficients are (A_-i)^-1 (Y_-i - mu_i), mu_i the mean of the other poses,
    and (A_-i)^-1 = (A^-1)_-i - (A^-1)_-i,i (A^-1)_i,-i / (A^-1)_ii. Writing R = A^-1 Y, q = A^-1 1,
    r_i = R_i - q_i mu_i and G = K A^-1, the prediction at pose i is

        mu_i + (K R)_i - (K q)_i mu_i - r_i G_ii / (A^-1)_ii,

    and K = V diag(w) V^T makes every alpha cost O(n^2): A^-1 = V diag(1 / (w + alpha)) V^T. A pair whose A
    has a reciprocal condition number (w_min + alpha) / (w_max + alpha) below `models.linalg.RCOND_MIN` gets inf:
    its solve is not to be trusted, on any CPU.
    tests/unit/test_kernel_models.py checks it against KernelRidge refitted on every fold."""
    n = len(X)
    sq = cdist(X, X, "sqeuclidean")
    mu = (Y.sum(axis=0) - Y) / (n - 1)  # (n, m): the target mean of each fold
    errors = np.zeros((len(gammas), len(alphas)))
    for g, gamma in enumerate(gammas):
        w, V = np.linalg.eigh(np.exp(-gamma * sq))
        VtY, Vt1, V2 = V.T @ Y, V.sum(axis=0), V**2
        for a, alpha in enumerate(alphas):
            if (max(w[0], 0.0) + alpha) / (w[-1] + alpha) < RCOND_MIN:  # K + alpha I numerically singular
                errors[g, a] = np.inf
                continue
            d = 1.0 / (w + alpha)
            R, KR = V @ (d[:, None] * VtY), V @ ((w * d)[:, None] * VtY)
            q, Kq = V @ (d * Vt1), V @ (w * d * Vt1)
            r = R - q[:, None] * mu
            pred = mu + KR - Kq[:, None] * mu - r * ((V2 @ (w * d)) / (V2 @ d))[:, None]
            errors[g, a] = np.mean((pred - Y) ** 2)
    return errors
