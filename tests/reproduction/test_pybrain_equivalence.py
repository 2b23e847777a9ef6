"""trainer="online" is PyBrain's BackpropTrainer: the same network, initial weights and per-epoch sample orders,
trained by PyBrain itself (pybrain3 in a side venv, `tests/pybrain_side/run_pybrain.py`) and by ANNRegressor,
give the same per-epoch errors and final weights to 1e-10; the start is given through the public API
(`ANNRegressor(initial_weights=..., sample_orders=...)`).

The side venv is `.pybrain-venv/` at the repository root (made by `.ci/run`, see there), or the Python named
by RETARGET_LAB_PYBRAIN_PYTHON. Without it the tests skip locally; under CI=true they fail instead.
"""

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from helpers import ROOT

from retarget_lab.models import ANNRegressor
from retarget_lab.models.ann import init_weights
from retarget_lab.models.online import epoch_orders

SIDE_SCRIPT = ROOT / "tests" / "pybrain_side" / "run_pybrain.py"
PYBRAIN_PYTHON = Path(os.environ.get("RETARGET_LAB_PYBRAIN_PYTHON", ROOT / ".pybrain-venv" / "bin" / "python"))
EPOCHS = 60


@pytest.fixture(scope="module")
def pybrain_python() -> Path:
    if not PYBRAIN_PYTHON.exists():
        reason = (
            f"PyBrain side venv not found at {PYBRAIN_PYTHON} (make it as .ci/run does: python3 -m venv "
            ".pybrain-venv && .pybrain-venv/bin/pip install 'numpy<1.25' scipy==1.10.1 pybrain3)"
        )
        if os.environ.get("CI") == "true":
            pytest.fail(reason + "; CI must run this test")
        pytest.skip(reason)
    return PYBRAIN_PYTHON


def pybrain_train(python: Path, tmp_path: Path, model: ANNRegressor, X, Y, coefs, intercepts, orders) -> dict:
    sizes = [X.shape[1], *model.hidden_layers_, Y.shape[1]]
    src, dst = tmp_path / "in.npz", tmp_path / "out.npz"
    layers = {f"W{k}": w for k, w in enumerate(coefs)} | {f"b{k}": b for k, b in enumerate(intercepts)}
    np.savez(src, X=X, Y=Y, sizes=sizes, activation=model.activation, lr=model.learning_rate, orders=orders, **layers)
    subprocess.run([str(python), str(SIDE_SCRIPT), str(src), str(dst)], check=True, timeout=300, env={})
    with np.load(dst) as out:
        return dict(out)


def assert_same_training(model: ANNRegressor, ref: dict, tol: float) -> None:
    """PyBrain's train() returns 0.5 * the MSE seen during the pass (each sample before its own update)."""
    np.testing.assert_allclose(0.5 * model.pass_curve_, ref["errors"], rtol=tol, atol=0)
    np.testing.assert_allclose(model.train_curve_, ref["mse_after"], rtol=tol, atol=0)
    for k, (w, b) in enumerate(zip(model.coefs_, model.intercepts_, strict=True)):
        np.testing.assert_allclose(w, ref[f"W{k}"], rtol=0, atol=tol)
        np.testing.assert_allclose(b, ref[f"b{k}"], rtol=0, atol=tol)
    # It trained: not a test that passes on a network that does not move.
    assert ref["mse_after"][-1] < 0.8 * ref["mse_after"][0]


@pytest.mark.slow
@pytest.mark.parametrize("activation", ["sigmoid", "tanh"])
@pytest.mark.parametrize("hidden", [(7,), (6, 4)])
def test_online_trainer_is_pybrains_backprop(pybrain_python, tmp_path, activation, hidden):
    rng = np.random.default_rng(len(hidden))
    X = rng.uniform(-1, 1, (33, 5))
    Y = np.sin(X @ rng.normal(size=(5, 3)))  # three outputs: the error is summed over them, then averaged
    # The start is given through the public API: the paper's N(0, 1) draws and the seed's sample orders.
    coefs, intercepts = init_weights([5, *hidden, 3], "pybrain", 4)
    orders = epoch_orders(4, len(X), EPOCHS)
    model = ANNRegressor.paper(
        hidden=hidden, activation=activation, epochs=EPOCHS, initial_weights=list(zip(coefs, intercepts)),
        sample_orders=orders,
    )  # fmt: skip
    model.fit(X, Y)
    ref = pybrain_train(pybrain_python, tmp_path, model, X, Y, coefs, intercepts, orders)
    assert_same_training(model, ref, 1e-10)


@pytest.mark.slow
def test_pybrain_from_one_given_start_three_hidden_layers(pybrain_python, tmp_path):
    """Another case than the one above: three hidden layers, other data (a skewed input cloud, one output per
    column of a quadratic), learning rate 0.05, a start that is not any `init` (small uniform weights, biases
    of one sign) and sample orders that are not `epoch_orders` (reversed every other epoch): PyBrain and
    ANNRegressor(initial_weights=..., sample_orders=...) train the same network to 1e-12."""
    rng = np.random.default_rng(2027)
    X = rng.gamma(2.0, 0.3, (21, 4)) - 0.5
    Y = np.stack([X[:, 0] * X[:, 1], X[:, 2] ** 2 - X[:, 3]], axis=1)
    sizes = [4, 5, 3, 4, 2]
    coefs = [rng.uniform(-0.7, 0.7, (a, b)) for a, b in zip(sizes[:-1], sizes[1:])]
    intercepts = [rng.uniform(0.0, 0.4, b) for b in sizes[1:]]
    epochs = 40
    orders = np.array([rng.permutation(len(X)) for _ in range(epochs)])
    orders[1::2] = orders[1::2, ::-1]
    before = [w.copy() for w in coefs]
    model = ANNRegressor.paper(
        hidden=sizes[1:-1], activation="tanh", learning_rate=0.05, epochs=epochs,
        initial_weights=list(zip(coefs, intercepts)), sample_orders=orders,
    )  # fmt: skip
    model.fit(X, Y)
    ref = pybrain_train(pybrain_python, tmp_path, model, X, Y, coefs, intercepts, orders)
    assert_same_training(model, ref, 1e-12)
    # The given start is left untouched: fit trained copies.
    assert all(np.array_equal(w, w0) for w, w0 in zip(coefs, before, strict=True))
