"""Gaussian process regression: an ARD RBF kernel (one length scale per input dimension) times a signal
variance, plus white noise, all fitted by maximising the log marginal likelihood of the training poses
(scikit-learn's `GaussianProcessRegressor`). One kernel serves every output of a region; the marginal
likelihood sums over them. Targets are centred on their training mean but not scaled: scaling each output
to unit variance (scikit-learn's normalize_y) would let a shape that barely moves in the training poses weigh
as much as one that moves fully, and on the embedded session it makes the lower face's fit pure noise.

    k(x, x') = s2 exp(-1/2 sum_d ((x_d - x'_d) / l_d)^2) + noise [x == x']
    mean(x*) = y_mean + k(x*, X) alpha,     alpha = (K + noise I)^-1 (Y - y_mean)
    std(x*)  = sqrt(s2 + noise - v^T v),    v = L^-1 k(X, x*),  L L^T = K + noise I

`ard=False` uses one length scale for every input (isotropic).

The std is that of a new observation (it includes the fitted noise), as scikit-learn's predict(return_std=True)
gives it. The fitted state is arrays and numbers only (X_train_, alpha_, L_, ...), so retarget_lab.io.model_files
saves it without pickle, and `predict` / `predict_std` are the formulas above.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.linalg import lapack, solve_triangular
from scipy.spatial.distance import cdist
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from sklearn.utils.validation import check_is_fitted, validate_data

from retarget_lab.checks import check_params
from retarget_lab.errors import RetargetError
from retarget_lab.models import params
from retarget_lab.models.linalg import RCOND_MIN


class GPRegressor(RegressorMixin, BaseEstimator):
    """Gaussian process with an ARD RBF kernel plus white noise, hyper-parameters by marginal likelihood.

    Parameters
    ----------
    ard : one length scale per input dimension (True) or one for all (False).
    n_restarts : extra optimiser starts from random hyper-parameters (0, scikit-learn's default: only the
        initial ones; conf/model/gp.yaml uses 2).
    length_scale_bounds, noise_bounds : (low, high) of every length scale and of the noise variance
        (in the targets' units squared).
    seed : random state of the restarts.

    Learned: X_train_, alpha_ (N, m), L_ (N, N) Cholesky factor of K + noise I, y_mean_ (m,),
    signal_variance_, length_scale_ (d,), noise_variance_, log_marginal_likelihood_, n_features_in_, y_ndim_.
    """

    _parameter_checks = params.GP  # each parameter's type, range or choices, declared once

    def __init__(
        self,
        ard: bool = True,
        n_restarts: int = 0,
        length_scale_bounds: tuple = (1e-2, 1e3),
        noise_bounds: tuple = (1e-6, 1.0),
        seed: int = 0,
    ) -> None:
        self.ard = ard
        self.n_restarts = n_restarts
        self.length_scale_bounds = length_scale_bounds
        self.noise_bounds = noise_bounds
        self.seed = seed

    def fit(self, X, y) -> GPRegressor:
        checked = check_params(self)
        ls_bounds, noise_bounds = checked["length_scale_bounds"], checked["noise_bounds"]
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True, dtype=np.float64)
        Y = y.reshape(len(y), -1).astype(np.float64)
        d = X.shape[1]
        self.y_mean_ = Y.mean(axis=0)
        signal = max(float(np.mean(np.var(Y, axis=0))), 1e-6)  # start at the targets' own variance
        rbf = RBF(np.ones(d) if self.ard else 1.0, ls_bounds)
        noise = WhiteKernel(float(np.clip(0.01 * signal, *noise_bounds)), noise_bounds)
        kernel = ConstantKernel(signal, (1e-6, 1e3)) * rbf + noise
        gp = GaussianProcessRegressor(
            kernel, normalize_y=False, n_restarts_optimizer=int(self.n_restarts), random_state=int(self.seed)
        )
        with warnings.catch_warnings():
            # a length scale at its bound means "this input does not matter": a result, not a failure
            warnings.simplefilter("ignore", ConvergenceWarning)
            gp.fit(X, Y - self.y_mean_)
        k = gp.kernel_
        self.signal_variance_ = float(k.k1.k1.constant_value)
        self.length_scale_ = np.broadcast_to(np.asarray(k.k1.k2.length_scale, dtype=np.float64), (d,)).copy()
        self.noise_variance_ = float(k.k2.noise_level)
        self.X_train_ = X.copy()
        self.alpha_ = np.asarray(gp.alpha_, dtype=np.float64).reshape(len(X), -1)
        self.L_ = np.asarray(gp.L_, dtype=np.float64)
        # K = L L^T, so rcond(K) is about rcond(L)^2; LAPACK's dtrcon estimates the latter
        value = float(lapack.dtrcon(self.L_, norm="1", uplo="L")[0]) ** 2
        if not value >= RCOND_MIN:
            raise RetargetError(
                "model.noise_bounds",
                f"the fitted GP's kernel matrix is ill-conditioned (rcond about {value:.1e} < {RCOND_MIN:g}); "
                "raise the noise variance's lower bound",
            )
        self.log_marginal_likelihood_ = float(gp.log_marginal_likelihood_value_)
        self.y_ndim_ = y.ndim
        return self

    def _cross_kernel(self, X: np.ndarray) -> np.ndarray:
        sq = cdist(X / self.length_scale_, self.X_train_ / self.length_scale_, "sqeuclidean")
        return self.signal_variance_ * np.exp(-0.5 * sq)

    def predict(self, X) -> np.ndarray:
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        out = self.y_mean_ + self._cross_kernel(X) @ self.alpha_
        return out.ravel() if self.y_ndim_ == 1 else out

    def predict_std(self, X) -> np.ndarray:
        """The predictive standard deviation of every output, in the targets' units: (n, m), or (n,) when
        fitted on a 1-d y."""
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        v = solve_triangular(self.L_, self._cross_kernel(X).T, lower=True, check_finite=False)
        var = np.maximum(self.signal_variance_ + self.noise_variance_ - np.sum(v**2, axis=0), 0.0)
        out = np.repeat(np.sqrt(var)[:, None], len(self.y_mean_), axis=1)  # one kernel: the same for every output
        return out.ravel() if self.y_ndim_ == 1 else out

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags
