"""RBFNRegressor against scipy.interpolate.Rbf, and the paper's shape-parameter search."""

import numpy as np
import pytest
from scipy.interpolate import Rbf
from scipy.spatial.distance import pdist, squareform
from threadpoolctl import threadpool_limits

from retarget_lab.errors import RetargetError
from retarget_lab.models import KERNELS, SHAPED_KERNELS, RBFNRegressor, select_shape, shape_grid
from retarget_lab.models.linalg import RCOND_MIN, rcond
from retarget_lab.models.rbfn import default_epsilon


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.fixture
def data():
    rng = np.random.default_rng(0)
    return rng.random((33, 5)), rng.random((33, 4)), rng.random((12, 5))


@pytest.mark.parametrize("smooth", [0.0, 0.1])
@pytest.mark.parametrize("kernel", list(KERNELS))
def test_equals_scipy_rbf(data, kernel, smooth):
    X, Y, X_new = data
    ours = RBFNRegressor(kernel=kernel, smooth=smooth).fit(X, Y)
    theirs = Rbf(*X.T, Y, function=kernel, smooth=smooth, mode="N-D")
    assert ours.epsilon_ == theirs.epsilon
    assert rel_err(ours.coef_, theirs.nodes) < 1e-8
    assert rel_err(ours.predict(X_new), theirs(*X_new.T)) < 1e-8


@pytest.mark.parametrize("kernel", SHAPED_KERNELS)
def test_explicit_epsilon_and_1d_target_equal_scipy(data, kernel):
    X, Y, X_new = data
    ours = RBFNRegressor(kernel=kernel, epsilon=0.7).fit(X, Y[:, 0])
    theirs = Rbf(*X.T, Y[:, 0], function=kernel, epsilon=0.7)
    pred = ours.predict(X_new)
    assert pred.shape == (12,)
    assert rel_err(pred, theirs(*X_new.T)) < 1e-8


def test_interpolates_and_keeps_y_dimensionality(data):
    X, Y, _ = data
    np.testing.assert_allclose(RBFNRegressor().fit(X, Y).predict(X), Y, atol=1e-9)
    assert RBFNRegressor().fit(X, Y[:, :1]).predict(X).shape == (33, 1)
    assert RBFNRegressor().fit(X, Y[:, 0]).predict(X).shape == (33,)


def test_default_epsilon_skips_zero_edges():
    X = np.array([[0.0, 1.0, 5.0], [2.0, 1.0, 5.0], [1.0, 1.0, 9.0]])
    assert default_epsilon(X) == pytest.approx((2.0 * 4.0 / 3) ** 0.5)
    assert default_epsilon(X[:1]) == 1.0


def test_bad_parameters_raise_retarget_error(data):
    X, Y, _ = data
    with pytest.raises(
        RetargetError, match=r"^model\.kernel: unknown kernel 'foo' \(choose from multiquadric, inverse, "
    ):
        RBFNRegressor(kernel="foo").fit(X, Y)
    for eps in (0.0, -1.0):
        with pytest.raises(RetargetError, match=r"^model\.epsilon: "):
            RBFNRegressor(epsilon=eps).fit(X, Y)


def test_duplicate_inputs_raise_a_hint_not_linalg_error(data):
    X, Y, _ = data
    X = np.vstack([X, X[3]])
    Y = np.vstack([Y, Y[3]])
    with pytest.raises(RetargetError, match=r"^model\.kernel: .*inputs 3 and 33 are identical.*model\.smooth"):
        RBFNRegressor().fit(X, Y)
    RBFNRegressor(smooth=1e-3).fit(X, Y)  # smoothing makes the system regular again


# Numerically singular systems of several kinds: none has an exactly zero pivot on every CPU, each has a
# reciprocal condition number far below models.linalg.RCOND_MIN (1e-12) on any BLAS.
ILL_CONDITIONED = {
    "gaussian-wide-1d": (np.linspace(0, 1, 40)[:, None], "gaussian", 1e6),
    "gaussian-dense-1d": (np.linspace(0, 1, 40)[:, None], "gaussian", 0.2),
    "multiquadric-wide-3d": (np.random.default_rng(3).random((30, 3)), "multiquadric", 1e4),
    "inverse-wide-2d": (np.random.default_rng(4).random((25, 2)), "inverse", 1e5),
}


@pytest.mark.parametrize("case", ILL_CONDITIONED)
def test_ill_conditioned_system_is_refused_with_its_condition(case):
    X, kernel, eps = ILL_CONDITIONED[case]
    assert rcond(KERNELS[kernel](squareform(pdist(X)), eps)) < 1e-3 * RCOND_MIN  # far from the threshold
    with pytest.raises(RetargetError, match=r"^model\.epsilon: .*singular \(reciprocal condition number .* < 1e-12\)"):
        RBFNRegressor(kernel=kernel, epsilon=eps).fit(X, np.sin(X.sum(axis=1)))


def test_nearly_duplicate_inputs_are_refused_for_a_shapeless_kernel():
    X = np.random.default_rng(5).random((20, 3))
    X[7] = X[3] + 1e-13  # not identical, so the duplicate check passes; the system is singular to rounding
    with pytest.raises(RetargetError, match=r"^model\.kernel: the linear RBF system is singular"):
        RBFNRegressor(kernel="linear").fit(X, X[:, :2])


def test_the_solve_gives_the_same_bits_under_any_blas_thread_count(data):
    X, Y, X_new = data
    runs = []
    for threads in (1, 2):
        with threadpool_limits(limits=threads, user_api="blas"):
            model = RBFNRegressor(kernel="multiquadric", epsilon=0.5).fit(X, Y)
            runs.append((model.coef_.tobytes(), model.predict(X_new).tobytes()))
    assert runs[0] == runs[1]


def test_shape_grid_is_exact_and_skips_non_positive(data):
    X = data[0]
    centre = float(np.mean(pdist(X)))
    assert 0 < centre < 2  # so the lower end of centre +- 2 is non-positive
    values = [centre + k * 0.01 for k in range(-200, 201)]
    np.testing.assert_array_equal(shape_grid(X), [v for v in values if v > 0])  # bitwise: no float drift
    wide_centre = float(np.mean(pdist(10 * X)))  # > 2: nothing skipped
    wide = shape_grid(10 * X, width=1.0, step=0.25)
    np.testing.assert_array_equal(wide, [wide_centre + k * 0.25 for k in range(-4, 5)])


def test_select_shape_picks_the_argmin(data):
    X, Y, X_sel = data
    Y_sel = np.random.default_rng(1).random((12, 4))
    grid = np.array([0.2, 0.5, 1.0, 2.0])
    best, mse = select_shape(X, Y, X_sel, Y_sel, "multiquadric", grid)
    expected = [np.mean((RBFNRegressor(epsilon=e).fit(X, Y).predict(X_sel) - Y_sel) ** 2) for e in grid]
    np.testing.assert_allclose(mse, expected, rtol=1e-10)
    assert best == grid[np.argmin(expected)]

    best, mse = select_shape(X, Y, X_sel, Y_sel, "linear", grid)
    assert best is None and mse.shape == (1,)
    np.testing.assert_allclose(mse[0], np.mean((RBFNRegressor("linear").fit(X, Y).predict(X_sel) - Y_sel) ** 2))


def test_select_shape_default_grid_and_singular_values(data):
    X, Y, X_sel = data
    best, mse = select_shape(X, Y, X_sel, Y[:12], "inverse")
    assert mse.shape == shape_grid(X).shape and best in shape_grid(X)


def test_select_shape_gives_ill_conditioned_values_infinite_mse():
    X = np.linspace(0, 1, 40)[:, None]
    grid = np.array([0.05, 0.1, 0.2, 1e6])  # rcond about 2e-4, 3e-15, 2e-19, 1e-20
    best, mse = select_shape(X, np.sin(X), X[::3] + 0.01, np.sin(X[::3] + 0.01), "gaussian", grid)
    assert best == 0.05 and np.isfinite(mse[0]) and np.all(mse[1:] == np.inf)
    with pytest.raises(RetargetError, match=r"^model\.epsilon: the gaussian RBF system is singular for every"):
        select_shape(X, np.sin(X), X[::3], np.sin(X[::3]), "gaussian", grid[1:])
