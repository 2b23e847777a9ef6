"""The three model families beyond the paper (kernel ridge, Gaussian process, scipy's RBFInterpolator):
scikit-learn's estimator checks, agreement with the library each wraps, and the hyper-parameter selection."""

import numpy as np
import pytest
from scipy.interpolate import RBFInterpolator
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from sklearn.kernel_ridge import KernelRidge
from sklearn.utils.estimator_checks import parametrize_with_checks
from threadpoolctl import threadpool_limits

from retarget_lab.errors import RetargetError
from retarget_lab.models.gp import GPRegressor
from retarget_lab.models.krr import KRRRegressor, median_distance
from retarget_lab.models.rbfi import RBFIRegressor, feasible_degree


@pytest.fixture(autouse=True)
def one_blas_thread():
    """One BLAS thread for these fits: check_estimator's data has 200 samples, and a 200 x 200 Cholesky split
    over OpenBLAS's 2 threads on a loaded 2-core machine mostly waits (the default GP's fit on it: 0.5-0.6 s
    CPU with 1 thread, 1.8-4.4 s with 2, the same 39 likelihood evaluations). Same estimators, checks and data."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield


# The kernel ridge's checks take about a second in all (fast tier); the GP's and RBFInterpolator's fits on the
# checks' 200 samples take 6 and 17 s of CPU, so they run with the slow tests.
@parametrize_with_checks([KRRRegressor()])
def test_sklearn_compatible(estimator, check):
    check(estimator)


@pytest.mark.slow
@parametrize_with_checks([GPRegressor(), RBFIRegressor()])
def test_sklearn_compatible_gp_rbfi(estimator, check):
    check(estimator)


def _data(n=20, d=4, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(size=(n, d))
    Y = np.c_[np.sin(3 * X[:, 0]), X[:, 1] * X[:, 2], X[:, 3] ** 2] + 0.01 * rng.standard_normal((n, 3))
    return X, Y


def test_krr_loo_is_kernel_ridge_refitted_on_every_fold():
    """The closed-form leave-one-out error equals refitting scikit-learn's KernelRidge without each pose
    (targets centred on the other poses' mean)."""
    X, Y = _data()
    model = KRRRegressor(alphas=(1e-3, 0.1), length_scales=(0.5, 2.0)).fit(X, Y)
    unit = median_distance(X)
    for g, scale in enumerate(model.length_scales):
        for a, alpha in enumerate(model.alphas):
            err = 0.0
            for i in range(len(X)):
                keep = np.arange(len(X)) != i
                mean = Y[keep].mean(axis=0)
                krr = KernelRidge(alpha=alpha, kernel="rbf", gamma=1 / (2 * (scale * unit) ** 2))
                err += np.sum((krr.fit(X[keep], Y[keep] - mean).predict(X[i : i + 1]) + mean - Y[i]) ** 2)
            assert model.cv_mse_[g, a] == pytest.approx(err / Y.size, rel=1e-8)
    g, a = np.unravel_index(np.argmin(model.cv_mse_), model.cv_mse_.shape)
    assert (model.length_scale_, model.alpha_) == (model.length_scales[g], model.alphas[a])


def test_krr_predicts_as_kernel_ridge():
    X, Y = _data()
    model = KRRRegressor().fit(X, Y)
    krr = KernelRidge(alpha=model.alpha_, kernel="rbf", gamma=model.gamma_).fit(X, Y - Y.mean(axis=0))
    Xt = _data(seed=1)[0]
    np.testing.assert_allclose(model.predict(Xt), krr.predict(Xt) + Y.mean(axis=0), rtol=1e-10, atol=1e-12)


def test_gp_mean_and_std_are_scikit_learns():
    """The saved-state formulas reproduce GaussianProcessRegressor's mean and std (return_std) with the same
    fitted kernel, and the marginal likelihood chose length scales: an input that carries no signal gets a
    longer one than those that do."""
    X, Y = _data(n=30)
    X = np.c_[X, np.random.default_rng(5).uniform(size=len(X))]  # a 5th input the targets ignore
    model = GPRegressor(n_restarts=1).fit(X, Y)
    kernel = ConstantKernel(model.signal_variance_, "fixed") * RBF(model.length_scale_, "fixed") + WhiteKernel(
        model.noise_variance_, "fixed"
    )
    ref = GaussianProcessRegressor(kernel, optimizer=None).fit(X, Y - Y.mean(axis=0))
    Xt = np.random.default_rng(2).uniform(size=(15, 5))
    mean, std = ref.predict(Xt, return_std=True)
    np.testing.assert_allclose(model.predict(Xt), mean + Y.mean(axis=0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(model.predict_std(Xt), std, rtol=1e-8, atol=1e-12)
    assert model.length_scale_[4] > 3 * model.length_scale_[:4].max()
    far = model.predict_std(np.full((1, 5), 5.0))  # far from every training pose: the prior's std
    assert np.all(far > 3 * model.predict_std(X[:1]))


@pytest.mark.parametrize("kernel", ["thin_plate_spline", "gaussian", "multiquadric"])
def test_rbfi_predicts_as_scipy(kernel):
    X, Y = _data()
    model = RBFIRegressor(kernel=kernel).fit(X, Y)
    ref = RBFInterpolator(X, Y, kernel=kernel, epsilon=model.epsilon_, smoothing=model.smoothing_, degree=model.degree_)
    Xt = _data(seed=3)[0]
    np.testing.assert_allclose(model.predict(Xt), ref(Xt), rtol=1e-9, atol=1e-12)


def test_rbfi_smoothing_is_chosen_by_leave_one_out():
    """Noisy targets: leave-one-out prefers some smoothing to exact interpolation, and the chosen value is
    the grid's minimum."""
    rng = np.random.default_rng(4)
    X = rng.uniform(size=(30, 2))
    y = np.sin(4 * X[:, 0]) + 0.3 * rng.standard_normal(30)
    model = RBFIRegressor(smoothings=(0.0, 0.01, 0.1, 1.0, 10.0)).fit(X, y)
    assert model.smoothing_ > 0 and model.cv_mse_[0, 0] > model.cv_mse_.min()
    assert model.smoothing_ == model.smoothings[int(np.argmin(model.cv_mse_[0]))]


def test_rbfi_degree_is_lowered_for_few_poses():
    assert feasible_degree("thin_plate_spline", None, d=3, n=20) == 1  # scipy's default
    assert feasible_degree("thin_plate_spline", 1, d=10, n=7) == 0  # 11 monomials > 7 poses
    assert feasible_degree("gaussian", 0, d=4, n=0) == -1
    X, Y = _data(n=8, d=7)
    assert RBFIRegressor().fit(X, Y).degree_ == 0


@pytest.mark.parametrize("alphas", [(1e-15, 1e-2), (1e-16, 1e-14, 0.1)])
def test_krr_scores_ill_conditioned_pairs_unusable(alphas):
    X = np.linspace(0, 1, 30)[:, None]  # the widest kernels make K numerically rank-deficient
    model = KRRRegressor(alphas=alphas, length_scales=(4.0,)).fit(X, np.sin(3 * X))
    assert np.all(np.isinf(model.cv_mse_[0, :-1])) and np.isfinite(model.cv_mse_[0, -1])
    assert model.alpha_ == alphas[-1]
    with pytest.raises(RetargetError, match=r"^model\.alphas: every pair .* rcond < 1e-12"):
        KRRRegressor(alphas=alphas[:-1], length_scales=(4.0,)).fit(X, np.sin(3 * X))


def test_gp_with_a_noise_floor_too_low_for_its_kernel_is_refused():
    X = np.linspace(0, 1, 40)[:, None]  # long length scales on dense poses: K is numerically rank-deficient
    kw = {"ard": False, "n_restarts": 0, "length_scale_bounds": (50.0, 100.0)}
    with pytest.raises(RetargetError, match=r"^model\.noise_bounds: the fitted GP's kernel matrix is ill-conditioned"):
        GPRegressor(noise_bounds=(1e-14, 1e-13), **kw).fit(X, np.sin(X))
    GPRegressor(noise_bounds=(1e-3, 1.0), **kw).fit(X, np.sin(X))
