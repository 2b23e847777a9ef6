"""Batched RBF grid solves against scipy.interpolate.Rbf, one fit per grid value (1e-8)."""

import warnings

import numpy as np
import pytest
from scipy.interpolate import Rbf

from retarget_lab.errors import RetargetError
from retarget_lab.models import KERNELS, SHAPED_KERNELS, select_shape, shape_grid
from retarget_lab.models.rbfn_batched import rbf_grid_mse, rbf_grid_predict


@pytest.fixture
def data():
    rng = np.random.default_rng(1)
    return rng.standard_normal((33, 5)), rng.random((33, 4)), rng.standard_normal((9, 5)), rng.random((9, 4))


def scipy_predict(X, Y, X_new, kernel, eps, smooth):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ill-conditioned grid values warn; the numbers are still compared
        rbf = Rbf(*X.T, Y, function=kernel, epsilon=eps, smooth=smooth, mode="N-D")
    return rbf(*X_new.T)


@pytest.mark.parametrize("smooth", [0.0, 0.05])
@pytest.mark.parametrize("kernel", list(KERNELS))
def test_every_grid_value_equals_scipy_rbf(data, kernel, smooth):
    X, Y, X_new, Y_new = data
    grid = shape_grid(X)[::40]  # several values across the paper's grid, small to large
    pred = rbf_grid_predict(X, Y, X_new, kernel, grid, smooth)
    values = grid if kernel in SHAPED_KERNELS else [None]
    assert pred.shape == (len(values), len(X_new), Y.shape[1])
    mse = rbf_grid_mse(X, Y, X_new, Y_new, kernel, grid, smooth)
    for g, eps in enumerate(values):
        theirs = scipy_predict(X, Y, X_new, kernel, eps, smooth)
        scale = max(np.max(np.abs(theirs)), 1.0)
        assert np.max(np.abs(pred[g] - theirs)) / scale < 1e-8, (kernel, eps)
        assert abs(mse[g] - np.mean((theirs - Y_new) ** 2)) < 1e-8 * max(1.0, mse[g])


@pytest.mark.parametrize("kernel", list(KERNELS))
def test_grid_mse_equals_select_shape(data, kernel):
    X, Y, X_new, Y_new = data
    grid = shape_grid(X, width=0.5, step=0.05)
    _, errors = select_shape(X, Y, X_new, Y_new, kernel, grid)
    np.testing.assert_allclose(rbf_grid_mse(X, Y, X_new, Y_new, kernel, grid), errors, rtol=1e-8, atol=1e-12)


def test_singular_grid_value_is_inf_and_bad_grid_raises(data):
    X, Y, X_new, Y_new = data
    same = np.zeros((4, 5))  # identical samples: an all-ones gaussian matrix, exactly singular for every epsilon
    assert np.all(np.isinf(rbf_grid_mse(same, Y[:4], X_new, Y_new, "gaussian", [0.5, 1.0])))
    with pytest.raises(RetargetError, match="positive"):
        rbf_grid_mse(X, Y, X_new, Y_new, "gaussian", [0.5, -1.0])
    with pytest.raises(RetargetError) as err:
        rbf_grid_mse(X, Y, X_new, Y_new, "cosine", [1.0])
    assert err.value.where == "model.kernel"
