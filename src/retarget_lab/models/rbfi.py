"""scipy's `RBFInterpolator`: an RBF interpolant with a smoothing term and a polynomial tail,

    f(x) = sum_n c_n phi(eps |x - x_n|) + sum_j b_j p_j((x - shift) / scale)
    [phi(eps |x_i - x_n|) + smoothing I, P] [c; b] = [Y; 0],   P^T c = 0

with the smoothing (and, for the kernels that have one, the shape parameter eps) chosen by leave-one-out
cross-validation on the training poses. scipy fits; the fitted state is its arrays (centres, coefficients,
monomial powers, shift and scale), saved without pickle by retarget_lab.io.model_files; `predict` evaluates the
formula above from them, and `fit` checks that it reproduces scipy's own evaluation.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.interpolate import RBFInterpolator
from scipy.spatial.distance import cdist
from scipy.special import comb
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from retarget_lab.checks import check_params
from retarget_lab.errors import RetargetError
from retarget_lab.models import params
from retarget_lab.models.krr import MIN_CV_SAMPLES, median_distance
from retarget_lab.models.rbf_kernels import RBFI_KERNELS

SCALE_INVARIANT = ("thin_plate_spline", "cubic", "quintic", "linear")  # eps only rescales c: left at 1
MIN_DEGREE = {"multiquadric": 0, "linear": 0, "thin_plate_spline": 1, "cubic": 1, "quintic": 2}


class RBFIRegressor(RegressorMixin, BaseEstimator):
    """scipy's RBFInterpolator with smoothing (and eps) selected by leave-one-out CV on the training poses.

    Parameters
    ----------
    kernel : one of RBFI_KERNELS.
    degree : the polynomial tail's degree (-1: none); None = scipy's default for the kernel. Lowered when
        the poses are too few for it (a degree-k tail in d dimensions needs C(d + k, k) poses per fold).
    smoothings : smoothing values to try (>= 0; 0 interpolates).
    epsilons : shape parameters to try, in units of 1 / (median distance between training inputs); ignored
        (eps = 1) by the scale-invariant kernels.

    Learned: centres_ (N, d), coef_ (N + P, m), powers_ (P, d), shift_, scale_ (d,), epsilon_, smoothing_,
    degree_, cv_mse_ (len(epsilons) or 1, len(smoothings)), n_features_in_, y_ndim_.
    """

    _parameter_checks = params.RBFI  # each parameter's type, range or choices, declared once

    def __init__(
        self,
        kernel: str = "thin_plate_spline",
        degree: int | None = None,
        smoothings: tuple = (0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0),
        epsilons: tuple = (0.25, 0.5, 1.0, 2.0, 4.0),
    ) -> None:
        self.kernel = kernel
        self.degree = degree
        self.smoothings = smoothings
        self.epsilons = epsilons

    def fit(self, X, y) -> RBFIRegressor:
        checked = check_params(self)
        smoothings, factors = np.asarray(checked["smoothings"]), np.asarray(checked["epsilons"])
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True, dtype=np.float64)
        Y = y.reshape(len(y), -1).astype(np.float64)
        n, d = X.shape
        eps = np.ones(1) if self.kernel in SCALE_INVARIANT else factors / median_distance(X)
        folds = n - 1 if n >= MIN_CV_SAMPLES else n
        self.degree_ = feasible_degree(self.kernel, self.degree, d, folds)
        if n >= MIN_CV_SAMPLES:
            self.cv_mse_ = self._loo(X, Y, eps, smoothings)
            if not np.isfinite(self.cv_mse_).any():
                raise RetargetError("model.smoothings", "the RBF system is singular for every value; add one > 0")
            i, j = np.unravel_index(np.nanargmin(self.cv_mse_), self.cv_mse_.shape)
        else:
            self.cv_mse_ = np.full((len(eps), len(smoothings)), np.nan)
            i, j = len(eps) // 2, int(np.argmax(smoothings))  # no CV: the most regularised fit
        self.epsilon_, self.smoothing_ = float(eps[i]), float(smoothings[j])
        try:
            interp = self._scipy(X, Y, self.epsilon_, self.smoothing_)
        except (np.linalg.LinAlgError, ValueError) as err:
            raise RetargetError("model.smoothings", f"RBFInterpolator cannot fit: {err}") from None
        self.centres_ = np.asarray(interp.y, dtype=np.float64).copy()
        self.coef_ = np.asarray(interp._coeffs, dtype=np.float64).copy()  # scipy keeps them private: checked below
        self.powers_ = np.asarray(interp.powers, dtype=np.int64).copy()
        self.shift_ = np.asarray(interp._shift, dtype=np.float64).copy()
        self.scale_ = np.asarray(interp._scale, dtype=np.float64).copy()
        self.y_ndim_ = y.ndim
        ours, theirs = self._evaluate(X), interp(X)
        if not np.allclose(ours, theirs, rtol=1e-8, atol=1e-10 * (1 + np.abs(theirs).max())):
            raise RuntimeError("RBFIRegressor's evaluation differs from scipy's RBFInterpolator (scipy changed?)")
        return self

    def _scipy(self, X, Y, epsilon: float, smoothing: float) -> RBFInterpolator:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "degree should not be below": our own choice
            return RBFInterpolator(X, Y, kernel=self.kernel, epsilon=epsilon, smoothing=smoothing, degree=self.degree_)

    def _loo(self, X, Y, eps: np.ndarray, smoothings: np.ndarray) -> np.ndarray:
        """Leave-one-out MSE of every (eps, smoothing); inf where a fold's system is singular."""
        n = len(X)
        errors = np.zeros((len(eps), len(smoothings)))
        for a, e in enumerate(eps):
            for b, s in enumerate(smoothings):
                for i in range(n):
                    keep = np.arange(n) != i
                    try:
                        pred = self._scipy(X[keep], Y[keep], float(e), float(s))(X[i : i + 1])
                    except (np.linalg.LinAlgError, ValueError):
                        errors[a, b] = np.inf
                        break
                    errors[a, b] += np.sum((pred - Y[i]) ** 2)
        return errors / (n * Y.shape[1])

    def _evaluate(self, X: np.ndarray) -> np.ndarray:
        phi = RBFI_KERNELS[self.kernel](self.epsilon_ * cdist(X, self.centres_))
        xhat = (X - self.shift_) / self.scale_
        poly = np.prod(xhat[:, None, :] ** self.powers_[None, :, :], axis=2)  # (n, P) monomials
        n = len(self.centres_)
        return phi @ self.coef_[:n] + poly @ self.coef_[n:]

    def predict(self, X) -> np.ndarray:
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        out = self._evaluate(X)
        return out.ravel() if self.y_ndim_ == 1 else out

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags


def feasible_degree(kernel: str, degree: int | None, d: int, n: int) -> int:
    """The requested degree (scipy's default for the kernel when None), lowered until its C(d + k, k)
    monomials need no more than n points; -1 (no tail) if even a constant does not fit."""
    k = max(MIN_DEGREE.get(kernel, -1), 0) if degree is None else int(degree)
    while k >= 0 and comb(d + k, k, exact=True) > n:
        k -= 1
    return k
