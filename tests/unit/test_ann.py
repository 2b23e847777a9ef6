"""ANNRegressor: learns, reproduces, stops early, fails loudly; Huang's topology and the shrinking search."""

import numpy as np
import pytest
import torch

from retarget_lab.errors import RetargetError
from retarget_lab.models import ANNRegressor, huang_topology, shrink_topologies
from retarget_lab.models.ann import PAPER_ANN, init_weights
from retarget_lab.models.online import epoch_orders


@pytest.fixture
def data():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (30, 3))
    y = np.sin(2 * X @ rng.normal(size=(3, 2)))
    return X, y


def mse(model: ANNRegressor, X: np.ndarray, y: np.ndarray) -> float:
    return float(np.mean((model.predict(X) - y) ** 2))


BATCH_SGD = {"optimizer": "sgd", "loss_reduction": "sum"}
OLD_BATCH = {"optimizer": "sgd", "loss_reduction": "sum", "epochs": 1500}  # full-batch SGD, PyBrain's step size


@pytest.mark.slow
@pytest.mark.parametrize(
    "params, factor",
    [
        (OLD_BATCH, 5),
        ({**OLD_BATCH, "activation": "tanh"}, 100),
        ({"optimizer": "adam", "loss_reduction": "sum", "epochs": 1500}, 1000),
        ({**PAPER_ANN, "hidden": "huang"}, 5),
        ({**PAPER_ANN, "activation": "tanh"}, 5),
    ],
)
def test_learns_a_nonlinear_regression(data, params, factor):
    X, y = data
    model = ANNRegressor(**params).fit(X, y)
    assert model.hidden_layers_ == huang_topology(2, 30) == (16, 5)
    assert model.train_curve_.shape == (1500,) and model.n_epochs_trained_ == 1500
    assert model.train_curve_[-1] * factor < model.train_curve_[0]
    # the curve is the MSE of the model after each epoch, so its last value is the fitted model's
    assert model.train_curve_[-1] == pytest.approx(mse(model, X, y), rel=1e-12)


@pytest.mark.parametrize("trainer", ["batch", "online"])
def test_same_seed_is_bitwise_identical_and_another_seed_differs(data, trainer):
    X, y = data
    params = {"trainer": trainer, "optimizer": "sgd", "loss_reduction": "sum", "epochs": 200}
    a, b, c = (ANNRegressor(seed=s, **params).fit(X, y) for s in (3, 3, 4))
    np.testing.assert_array_equal(a.train_curve_, b.train_curve_)
    np.testing.assert_array_equal(a.predict(X), b.predict(X))
    for wa, wb in zip(a.coefs_ + a.intercepts_, b.coefs_ + b.intercepts_, strict=True):
        np.testing.assert_array_equal(wa, wb)
    assert not np.array_equal(a.train_curve_, c.train_curve_)
    assert not np.array_equal(a.predict(X), c.predict(X))


def test_weights_are_plain_arrays_and_rebuild_the_module(data):
    X, y = data
    model = ANNRegressor(hidden=[4, 3, 2], epochs=20).fit(X, y)
    assert [w.shape for w in model.coefs_] == [(3, 4), (4, 3), (3, 2), (2, 2)]
    assert [b.shape for b in model.intercepts_] == [(4,), (3,), (2,), (2,)]
    assert all(type(w) is np.ndarray and w.dtype == np.float64 for w in model.coefs_ + model.intercepts_)
    before = model.predict(X)
    del model._net  # as after loading the arrays from a file
    np.testing.assert_array_equal(model.predict(X), before)


def test_predict_keeps_y_dimensionality(data):
    X, y = data
    assert ANNRegressor(epochs=5).fit(X, y[:, 0]).predict(X).shape == (30,)
    assert ANNRegressor(epochs=5).fit(X, y[:, :1]).predict(X).shape == (30, 1)


def test_mean_reduction_is_the_sum_step_scaled(data):
    X, y = data
    n_values = y.size  # 0.5 * sum = (n_values / 2) * mean, so these two runs take identical steps
    total = ANNRegressor(epochs=30, optimizer="sgd", loss_reduction="sum", learning_rate=0.01).fit(X, y)
    mean = ANNRegressor(epochs=30, optimizer="sgd", loss_reduction="mean", learning_rate=0.01 * n_values / 2).fit(X, y)
    np.testing.assert_allclose(total.train_curve_, mean.train_curve_, rtol=1e-10)


@pytest.mark.parametrize("trainer", ["batch", "online"])
def test_eval_curve_and_callback_early_stop(data, trainer):
    X, y = data
    seen = []

    def callback(epoch: int, train_mse: float, eval_mse: float | None) -> bool:
        seen.append((epoch, train_mse, eval_mse))
        return epoch == 10

    model = ANNRegressor(trainer=trainer, optimizer="sgd", loss_reduction="sum", epochs=100)
    model.fit(X[:20], y[:20], eval_set=(X[20:], y[20:]), callback=callback)
    assert model.n_epochs_trained_ == 10 and len(model.train_curve_) == len(model.eval_curve_) == 10
    assert [s[0] for s in seen] == list(range(1, 11))
    np.testing.assert_array_equal([s[1] for s in seen], model.train_curve_)
    np.testing.assert_array_equal([s[2] for s in seen], model.eval_curve_)
    assert model.eval_curve_[-1] == pytest.approx(mse(model, X[20:], y[20:]), rel=1e-12)
    assert ANNRegressor(epochs=3).fit(X, y, callback=callback).eval_curve_ is None
    # Stopped early, a network is the first epochs of the same network trained longer (the orders too).
    longer = ANNRegressor(trainer=trainer, optimizer="sgd", loss_reduction="sum", epochs=30).fit(X[:20], y[:20])
    np.testing.assert_array_equal(longer.train_curve_[:10], model.train_curve_)


@pytest.mark.parametrize("trainer", ["batch", "online"])
def test_divergence_raises_retarget_error(data, trainer):
    X, y = data
    with pytest.raises(RetargetError, match=r"^model\.learning_rate: training diverged to NaN at epoch \d+"):
        ANNRegressor(trainer=trainer, optimizer="sgd", loss_reduction="sum", learning_rate=100.0).fit(X, y)


def test_online_is_per_sample_sgd_in_the_seeded_orders(data):
    """One epoch of the online trainer, written out in numpy: each sample in epoch_orders' order, the deltas
    from the weights before its update, then W -= lr * h^T delta; pass_curve_ is the MSE seen on the way."""
    X, y = data
    model = ANNRegressor.paper(hidden=(4, 3), epochs=2, seed=5).fit(X, y)
    (W, b), order = init_weights([3, 4, 3, 2], "pybrain", 5), epoch_orders(5, len(X), 2)
    g = lambda a: 1 / (1 + np.exp(-a))  # noqa: E731
    for epoch in range(2):
        seen = 0.0
        for r in order[epoch]:
            h = [X[r]]
            for k in range(3):
                a = h[-1] @ W[k] + b[k]
                h.append(g(a) if k < 2 else a)
            delta = [h[-1] - y[r]]
            seen += float(delta[0] @ delta[0])
            for k in (2, 1):
                delta.insert(0, (W[k] @ delta[0]) * h[k] * (1 - h[k]))
            for k in range(3):
                W[k] = W[k] - 0.01 * np.outer(h[k], delta[k])
                b[k] = b[k] - 0.01 * delta[k]
        assert model.pass_curve_[epoch] == pytest.approx(seen / y.size, rel=1e-12)
    for ours, theirs in zip(model.coefs_ + model.intercepts_, W + b, strict=True):
        np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=1e-14)
    assert not np.allclose(model.coefs_[0], init_weights([3, 4, 3, 2], "pybrain", 5)[0][0])


def test_pybrain_init_is_standard_normal_and_normal_is_its_old_name():
    coefs, intercepts = init_weights([20, 30, 40], "pybrain", 0)
    drawn = np.concatenate([a.ravel() for a in coefs + intercepts])
    assert abs(drawn.mean()) < 0.05 and abs(drawn.std() - 1) < 0.05  # N(0, 1), not 1/sqrt(fan_in)
    for a, b in zip(coefs, init_weights([20, 30, 40], "normal", 0)[0], strict=True):
        np.testing.assert_array_equal(a, b)


def test_epoch_orders_are_fresh_permutations_from_the_seed():
    orders = epoch_orders(3, 33, 50)
    assert all(sorted(row) == list(range(33)) for row in orders)
    assert len({tuple(row) for row in orders}) == 50  # a fresh order every epoch
    np.testing.assert_array_equal(epoch_orders(3, 33, 10), orders[:10])
    assert not np.array_equal(epoch_orders(4, 33, 50), orders)


def test_paper_preset():
    model = ANNRegressor.paper(epochs=7)
    assert {k: v for k, v in model.get_params().items() if k in PAPER_ANN} == {**PAPER_ANN, "epochs": 7}
    assert (model.trainer, model.init, model.optimizer, model.learning_rate) == ("online", "pybrain", "sgd", 0.01)


@pytest.mark.parametrize(
    "params, where",
    [
        ({"epochs": 0}, "model.epochs"),
        ({"epochs": 2.5}, "model.epochs"),
        ({"learning_rate": 0.0}, "model.learning_rate"),
        ({"activation": "relu"}, "model.activation"),
        ({"optimizer": "lbfgs"}, "model.optimizer"),
        ({"loss_reduction": "max"}, "model.loss_reduction"),
        ({"init": "xavier"}, "model.init"),
        ({"trainer": "minibatch"}, "model.trainer"),
        ({"trainer": "online", "optimizer": "adam", "loss_reduction": "sum"}, "model.optimizer"),
        ({"trainer": "online", "optimizer": "sgd", "loss_reduction": "mean"}, "model.loss_reduction"),
        ({**PAPER_ANN, "device": "cuda"}, "model.device"),
        ({"hidden": (5, 0)}, "model.hidden[1]"),  # the bad layer, as the config option names it
        ({"hidden": "big"}, "model.hidden"),
        ({"device": "tpu"}, "model.device"),
    ],
)
def test_bad_parameters_raise_retarget_error(data, params, where):
    with pytest.raises(RetargetError) as err:
        ANNRegressor(**params).fit(*data)
    assert err.value.where == where


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error raised without CUDA")
def test_cuda_unavailable(data):
    with pytest.raises(RetargetError, match=r"^model\.device: CUDA is not available$"):
        ANNRegressor(device="cuda").fit(*data)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu(data):
    X, y = data
    cpu = ANNRegressor(epochs=300, **BATCH_SGD).fit(X, y, eval_set=(X, y))
    gpu = ANNRegressor(epochs=300, device="cuda", **BATCH_SGD).fit(X, y, eval_set=(X, y))
    np.testing.assert_allclose(gpu.train_curve_, cpu.train_curve_, rtol=1e-9)
    np.testing.assert_allclose(gpu.predict(X), cpu.predict(X), rtol=1e-9, atol=1e-12)


def test_huang_topology_hand_computed():
    # m = 25, n = 33: sqrt(27 * 33) + 2 sqrt(33 / 27) = 29.850 + 2.211 = 32.06; 25 sqrt(33 / 27) = 27.64
    assert huang_topology(25, 33) == (32, 28)
    # m = 20, n = 33: sqrt(726) + 2 sqrt(1.5) = 26.944 + 2.449 = 29.39; 20 sqrt(1.5) = 24.49
    assert huang_topology(20, 33) == (29, 24)
    assert huang_topology(1, 1) == (3, 1)  # 1.732 + 1.155 = 2.89; sqrt(1/3) = 0.58 -> at least 1


def test_shrink_topologies():
    assert shrink_topologies((12, 7)) == [(12, 7), (7, 7), (12,), (7,)]
    paper = shrink_topologies((25, 25))
    assert len(paper) == 30 and paper[:2] == [(25, 25), (25, 20)] and paper[-1] == (5,)
    assert {(10, 10), (15, 10), (25,)} <= set(paper)  # the paper's three chosen networks
    assert shrink_topologies((3,)) == [(3,)]
    assert len(set(shrink_topologies((32, 28), step=1))) == len(shrink_topologies((32, 28), step=1))
