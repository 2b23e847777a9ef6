"""train_population gives what it gave before issue 30's split into steps and its speed changes (the buckets'
compiled sigmoid), to 1e-12 absolute: the fixture tests/fixtures/population/reference.npz was recorded on one
machine (an AMD EPYC, AVX2), and another CPU's BLAS build sums the batch products in another order; on the
recording machine both trainers give its bits exactly (benchmarks/population_bits.py checks the whole search).
The small population has online and batch networks, sigmoid and tanh, SGD and Adam, padded buckets,
networks with their own epoch limit, one that diverges, and a callback at chosen epochs that stops some."""

from pathlib import Path

import numpy as np
import pytest

from retarget_lab.models.population import NetSpec, train_population

REFERENCE = Path(__file__).resolve().parents[1] / "fixtures" / "population" / "reference.npz"
ONLINE = dict(trainer="online", init="pybrain")


def population():
    rng = np.random.default_rng(30)
    a = rng.standard_normal((33, 6)), rng.random((33, 4)), rng.standard_normal((9, 6)), rng.random((9, 4))
    b = rng.standard_normal((33, 3)), rng.random((33, 7)), rng.standard_normal((7, 3)), rng.random((7, 7))
    nets = [
        ("a", NetSpec((7,), "sigmoid", seed=1, **ONLINE)),
        ("a", NetSpec((5, 4), "sigmoid", seed=1, **ONLINE)),
        ("b", NetSpec((5, 4), "tanh", learning_rate=0.005, seed=2, **ONLINE)),
        ("a", NetSpec((8, 3), "sigmoid", seed=1, epochs=25, **ONLINE)),
        ("b", NetSpec((6,), "sigmoid", learning_rate=5.0, seed=3, **ONLINE)),  # diverges
        ("a", NetSpec((7,), "sigmoid", "sgd", 0.01, "sum", seed=1)),
        ("a", NetSpec((5, 4), "tanh", "sgd", 0.005, "mean", seed=2)),
        ("b", NetSpec((8, 3), "sigmoid", "adam", 0.01, "sum", seed=3)),
        ("b", NetSpec((6, 6), "sigmoid", "sgd", 0.01, "sum", seed=5)),
        ("a", NetSpec((2, 9), "sigmoid", "sgd", 0.02, "sum", seed=6, epochs=20)),
        ("b", NetSpec((12, 5), "sigmoid", "sgd", 0.01, "sum", seed=9)),
        ("b", NetSpec((4,), "sigmoid", "sgd", 50.0, "sum", seed=7)),  # diverges
    ]
    keys, specs = zip(*nets)
    data = {"a": a, "b": b}
    X, Y = [data[k][0] for k in keys], [data[k][1] for k in keys]
    evals = {"val": ([data[k][2] for k in keys], [data[k][3] for k in keys])}

    def callback(epoch, train_mse, eval_mse):
        return np.arange(len(train_mse)) == epoch % len(train_mse)  # stops one network now and then

    return list(specs), X, Y, evals, dict(epochs=40, callback=callback, callback_epochs=[10, 17, 30], workers=2)


def flatten(results) -> dict[str, np.ndarray]:
    arrays = {}
    for i, r in enumerate(results):
        for k, (w, b) in enumerate(zip(r.coefs, r.intercepts)):
            arrays[f"{i}/W{k}"], arrays[f"{i}/b{k}"] = w, b
        arrays[f"{i}/train"], arrays[f"{i}/val"] = r.train_curve, r.eval_curves["val"]
        if r.pass_curve is not None:
            arrays[f"{i}/pass"] = r.pass_curve
        arrays[f"{i}/stop"] = np.array(r.stop_reason)
    return arrays


def test_population_equals_the_recorded_reference():
    specs, X, Y, evals, options = population()
    now = flatten(train_population(specs, X, Y, evals=evals, **options))
    with np.load(REFERENCE) as ref:
        assert sorted(ref.files) == sorted(now)
        stops = {key: str(ref[key]) for key in ref.files if key.endswith("/stop")}
        for key in ref.files:
            if key.endswith("/stop"):
                assert str(now[key]) == stops[key], key
            else:
                np.testing.assert_allclose(now[key], ref[key], rtol=0, atol=1e-12, err_msg=key)
    assert set(stops.values()) == {"epochs", "callback", "diverged"}  # every way of stopping is compared


def test_buckets_compiled_sigmoid_gives_numpys_bits():
    """The buckets' sigmoid (`sigmoid_glibc_flat`, where `numpy_exp_is_glibc()`) against 1 / (1 + np.exp(-a)):
    the exp test points, exact zeros (padded units) among them, and values past the range (saturation)."""
    from retarget_lab.models.online import exp_test_points, sigmoid_glibc_flat
    from retarget_lab.models.population.backend import _sigmoid_, numpy_exp_is_glibc

    if not numpy_exp_is_glibc():
        pytest.skip("numpy's exp is not the C library's here: the buckets use np.exp")
    x = exp_test_points()
    mixed = np.concatenate([x[:1000], np.zeros(37), -x[:1000], [-800.0, 800.0, np.inf, -np.inf, np.nan]])
    for a in (x, np.where(np.arange(len(x)) % 3 == 0, 0.0, x), mixed, np.zeros(13)):
        with np.errstate(all="ignore"):
            ref = _sigmoid_(a.copy())
        got = a.copy()
        sigmoid_glibc_flat(got)
        np.testing.assert_array_equal(got.view(np.int64), ref.view(np.int64))


def test_buckets_sigmoid_on_a_strided_view_writes_through():
    """A view that is not C-contiguous gets the same values in place (reshape would silently copy it)."""
    from retarget_lab.models.population.backend import NumpyBackend, _sigmoid_

    a = np.random.default_rng(1).standard_normal((40, 30)) * 5
    view, ref = a.T, _sigmoid_(a.T.copy())
    assert NumpyBackend().act["sigmoid"](view) is view
    np.testing.assert_array_equal(a.T, ref)
