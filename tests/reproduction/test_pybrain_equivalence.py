"""trainer="online" is PyBrain's BackpropTrainer: the same network, initial weights and per-epoch sample orders,
trained by PyBrain itself (pybrain3 in a side venv, `tests/pybrain_side/run_pybrain.py`) and by ANNRegressor,
give the same per-epoch errors and final weights to 1e-10.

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


@pytest.mark.slow
@pytest.mark.parametrize("activation", ["sigmoid", "tanh"])
@pytest.mark.parametrize("hidden", [(7,), (6, 4)])
def test_online_trainer_is_pybrains_backprop(pybrain_python, tmp_path, activation, hidden):
    rng = np.random.default_rng(len(hidden))
    X = rng.uniform(-1, 1, (33, 5))
    Y = np.sin(X @ rng.normal(size=(5, 3)))  # three outputs: the error is summed over them, then averaged
    model = ANNRegressor.paper(hidden=hidden, activation=activation, epochs=EPOCHS, seed=4)
    # The initial weights and orders the model will use (fit draws them from its seed the same way).
    from retarget_lab.models.ann import init_weights

    coefs, intercepts = init_weights([5, *hidden, 3], model.init, model.seed)
    orders = epoch_orders(model.seed, len(X), EPOCHS)
    model.fit(X, Y)
    ref = pybrain_train(pybrain_python, tmp_path, model, X, Y, coefs, intercepts, orders)

    # PyBrain's train() returns 0.5 * the MSE seen during the pass (each sample before its own update).
    np.testing.assert_allclose(0.5 * model.pass_curve_, ref["errors"], rtol=1e-10, atol=0)
    np.testing.assert_allclose(model.train_curve_, ref["mse_after"], rtol=1e-10, atol=0)
    for k, (w, b) in enumerate(zip(model.coefs_, model.intercepts_, strict=True)):
        np.testing.assert_allclose(w, ref[f"W{k}"], rtol=0, atol=1e-10)
        np.testing.assert_allclose(b, ref[f"b{k}"], rtol=0, atol=1e-10)
    # It trained: not a test that passes on a network that does not move.
    assert ref["mse_after"][-1] < 0.8 * ref["mse_after"][0]
