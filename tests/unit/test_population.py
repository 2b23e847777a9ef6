"""train_population: every network equals the same network trained alone by ANNRegressor (1e-5)."""

import numpy as np
import pytest
import torch

from retarget_lab.errors import RetargetError
from retarget_lab.models import ANNRegressor
from retarget_lab.models.population import NetSpec, train_population

EPOCHS = 120


@pytest.fixture(scope="module")
def data():
    """Two "regions": different input and output dimensions, shared eval-set names."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((33, 6)), rng.random((33, 4)), rng.standard_normal((9, 6)), rng.random((9, 4))
    b = rng.standard_normal((33, 3)), rng.random((33, 7)), rng.standard_normal((7, 3)), rng.random((7, 7))
    return {"a": a, "b": b}


SPECS = [
    ("a", NetSpec((7,), "sigmoid", "sgd", 0.01, "sum", seed=1)),
    ("a", NetSpec((5, 4), "tanh", "sgd", 0.005, "mean", seed=2)),
    ("b", NetSpec((8, 3), "sigmoid", "adam", 0.01, "sum", seed=3)),
    ("a", NetSpec((3,), "tanh", "adam", 0.02, "mean", seed=4)),
    ("b", NetSpec((6, 6), "sigmoid", "sgd", 0.01, "sum", seed=5)),
    ("a", NetSpec((2, 9), "sigmoid", "sgd", 0.02, "sum", seed=6, epochs=40)),
    ("b", NetSpec((4,), "sigmoid", "sgd", 0.03, "mean", init="normal", seed=7)),
    ("a", NetSpec((9, 2), "tanh", "adam", 0.003, "sum", seed=8)),
    ("b", NetSpec((12, 5), "sigmoid", "sgd", 0.01, "sum", seed=9)),
]


def single(spec: NetSpec, x, y, evals, epochs=EPOCHS, callback=None) -> ANNRegressor:
    model = ANNRegressor(
        hidden=spec.hidden, activation=spec.activation, trainer=spec.trainer, optimizer=spec.optimizer,
        learning_rate=spec.learning_rate, epochs=spec.epochs or epochs, loss_reduction=spec.loss_reduction,
        init=spec.init, seed=spec.seed,
    )  # fmt: skip
    return model.fit(x, y, eval_set=evals, callback=callback)


def population_inputs(data, keys):
    X = [data[k][0] for k in keys]
    Y = [data[k][1] for k in keys]
    evals = {
        "val": ([data[k][2] for k in keys], [data[k][3] for k in keys]),
        "test": ([data[k][0][:5] for k in keys], [data[k][1][:5] for k in keys]),
    }
    return X, Y, evals


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_population_equals_single_training(data, backend):
    keys, specs = zip(*SPECS)
    X, Y, evals = population_inputs(data, keys)
    results = train_population(list(specs), X, Y, evals=evals, epochs=EPOCHS, backend=backend)
    assert len(results) == len(specs)
    for i, (key, spec, result) in enumerate(zip(keys, specs, results)):
        x, y, xv, yv = data[key]
        alone = single(spec, x, y, {"val": (xv, yv), "test": (x[:5], y[:5])})
        assert result.spec.hidden == spec.hidden and result.stop_reason == "epochs"
        assert result.n_epochs_trained == alone.n_epochs_trained_ == (spec.epochs or EPOCHS)
        np.testing.assert_allclose(result.train_curve, alone.train_curve_, rtol=0, atol=1e-5, err_msg=f"net {i}")
        for name in ("val", "test"):
            np.testing.assert_allclose(result.eval_curves[name], alone.eval_curves_[name], rtol=0, atol=1e-5)
        for w, w_alone in zip(result.coefs + result.intercepts, alone.coefs_ + alone.intercepts_):
            assert w.shape == w_alone.shape
            np.testing.assert_allclose(w, w_alone, rtol=0, atol=1e-5)
        np.testing.assert_allclose(result.predict(xv), alone.predict(xv), rtol=0, atol=1e-5)
        assert result.to_estimator().predict(xv).shape == (len(xv), y.shape[1])


def test_shared_data_and_1d_targets(data):
    x, y, xv, yv = data["a"]
    specs = [NetSpec((4,), seed=s) for s in range(3)] + [NetSpec((3, 3), "tanh", seed=3)]
    results = train_population(specs, x, y[:, 0], evals={"val": (xv, yv[:, 0])}, epochs=30)
    for spec, result in zip(specs, results):
        alone = single(spec, x, y[:, 0], {"val": (xv, yv[:, 0])}, epochs=30)
        np.testing.assert_allclose(result.eval_curves["val"], alone.eval_curves_["val"], atol=1e-5, rtol=0)
        assert result.predict(xv).shape == (len(xv),)
        np.testing.assert_allclose(result.predict(xv), alone.predict(xv), atol=1e-5, rtol=0)


def test_callback_stops_networks_and_they_freeze(data):
    x, y, xv, yv = data["a"]
    specs = [NetSpec((5,), seed=0), NetSpec((5, 3), seed=1), NetSpec((6,), seed=2)]
    seen = []

    def callback(epoch, train_mse, eval_mse):
        seen.append((epoch, np.isnan(train_mse).copy()))
        assert set(eval_mse) == {"val"} and eval_mse["val"].shape == (3,)
        return np.array([epoch == 10, epoch == 25, False])

    results = train_population(specs, x, y, evals={"val": (xv, yv)}, epochs=50, callback=callback)
    assert [r.n_epochs_trained for r in results] == [10, 25, 50]
    assert [r.stop_reason for r in results] == ["callback", "callback", "epochs"]
    assert seen[12][1].tolist() == [True, False, False]  # a stopped network reads NaN afterwards
    for spec, result in zip(specs, results):
        alone = single(spec, x, y, {"val": (xv, yv)}, epochs=result.n_epochs_trained)
        np.testing.assert_allclose(result.train_curve, alone.train_curve_, atol=1e-5, rtol=0)
        np.testing.assert_allclose(result.predict(xv), alone.predict(xv), atol=1e-5, rtol=0)


def test_a_diverging_network_stops_alone(data):
    x, y, xv, yv = data["a"]
    specs = [NetSpec((5,), learning_rate=50.0, seed=0), NetSpec((5,), seed=0)]
    with pytest.raises(RetargetError, match="diverged"):
        single(specs[0], x * 100, y * 100, None, epochs=200)
    results = train_population(specs, x * 100, y * 100, epochs=200)
    assert results[0].stop_reason == "diverged" and results[0].n_epochs_trained < 200
    assert np.isfinite(results[0].train_curve).all()
    assert results[1].stop_reason == "epochs" and results[1].n_epochs_trained == 200
    alone = single(specs[1], x * 100, y * 100, None, epochs=200)
    np.testing.assert_allclose(results[1].train_curve, alone.train_curve_, atol=1e-5, rtol=1e-9)


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")
def test_cuda_unavailable(data):
    x, y, _, _ = data["a"]
    with pytest.raises(RetargetError, match="CUDA is not available") as err:
        train_population([NetSpec((3,))], x, y, epochs=2, device="cuda")
    assert err.value.where == "model.device"


@pytest.mark.parametrize(
    ("spec", "where"),
    [
        (NetSpec((3,), activation="relu"), "model.activation"),
        (NetSpec((3,), optimizer="lbfgs"), "model.optimizer"),
        (NetSpec((0,)), "model.hidden[0]"),  # the bad layer, as the config option names it
        (NetSpec((3,), learning_rate=0.0), "model.learning_rate"),
    ],
)
def test_bad_specs_raise_retarget_error(data, spec, where):
    x, y, _, _ = data["a"]
    with pytest.raises(RetargetError) as err:
        train_population([spec], x, y, epochs=2)
    assert err.value.where == where


def test_bad_data_raises_retarget_error(data):
    x, y, _, _ = data["a"]
    with pytest.raises(RetargetError, match="one array per network"):
        train_population([NetSpec((3,)), NetSpec((3,))], [x], [y], epochs=2)
    bad = x.copy()
    bad[0, 0] = np.nan
    with pytest.raises(RetargetError, match="NaN"):
        train_population([NetSpec((3,))], bad, y, epochs=2)


def test_shared_inputs_mixed_with_own_inputs(data):
    """Networks sharing an input matrix (one product for all of them in layer 0) and networks with their own,
    of several depths (a linear model too), in one population: each equals ANNRegressor trained alone, and
    running epoch by epoch (a callback) gives exactly what running bucket by bucket (none) gives."""
    x, y, xv, yv = data["a"]
    x2 = x[::-1].copy()  # other inputs, same shape
    nets = [
        (x, NetSpec((6,), seed=0)),
        (x.copy(), NetSpec((4,), "sigmoid", "sgd", 0.02, "mean", seed=1)),  # equal values: shared as well
        (x2, NetSpec((5,), seed=2)),
        (x, NetSpec((), seed=3)),
        (x2, NetSpec((), seed=4)),
        (x, NetSpec((7, 3), seed=5)),
        (x2, NetSpec((2, 6), seed=6)),
        (x, NetSpec((5, 4, 3), "tanh", "adam", 0.01, seed=7)),
        (x2, NetSpec((3, 3, 3), "tanh", "adam", 0.01, seed=8)),
    ]
    X = [inputs for inputs, _ in nets]
    specs = [spec for _, spec in nets]
    evals = {"val": ([xv] * len(nets), [yv] * len(nets))}
    results = train_population(specs, X, [y] * len(nets), evals=evals, epochs=60)
    epoch_major = train_population(specs, X, [y] * len(nets), evals=evals, epochs=60, callback=lambda *a: None)
    for (inputs, spec), result, again in zip(nets, results, epoch_major):
        alone = single(spec, inputs, y, {"val": (xv, yv)}, epochs=60)
        np.testing.assert_allclose(result.train_curve, alone.train_curve_, rtol=0, atol=1e-9)
        np.testing.assert_allclose(result.eval_curves["val"], alone.eval_curves_["val"], rtol=0, atol=1e-9)
        for w, w_alone in zip(result.coefs + result.intercepts, alone.coefs_ + alone.intercepts_):
            np.testing.assert_allclose(w, w_alone, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(result.train_curve, again.train_curve)
        np.testing.assert_array_equal(result.eval_curves["val"], again.eval_curves["val"])


def test_workers_and_callback_epochs_change_nothing_but_speed(data):
    """Buckets trained by 2 threads, and a callback called at chosen epochs only, give bit-identical results
    to one thread and a callback every epoch that acts at those epochs."""
    keys, specs = zip(*SPECS)
    X, Y, evals = population_inputs(data, keys)
    chosen = [10, 30, 31, 90]
    seen = {"every": [], "chosen": []}

    def stopper(name):
        def callback(epoch, train_mse, eval_mse):
            if name == "every" and epoch not in chosen:
                return None
            seen[name].append((epoch, train_mse.copy(), eval_mse["val"].copy()))
            return np.arange(len(train_mse)) == (epoch % len(train_mse))  # stops one network now and then

        return callback

    one = train_population(list(specs), X, Y, evals=evals, epochs=EPOCHS, callback=stopper("every"))
    two = train_population(
        list(specs), X, Y, evals=evals, epochs=EPOCHS, callback=stopper("chosen"), callback_epochs=chosen, workers=2
    )
    assert [e for e, *_ in seen["every"]] == [e for e, *_ in seen["chosen"]] == chosen
    for (_, t1, v1), (_, t2, v2) in zip(seen["every"], seen["chosen"]):
        np.testing.assert_array_equal(t1, t2)
        np.testing.assert_array_equal(v1, v2)
    for a, b in zip(one, two):
        assert a.stop_reason == b.stop_reason and a.n_epochs_trained == b.n_epochs_trained
        np.testing.assert_array_equal(a.train_curve, b.train_curve)
        np.testing.assert_array_equal(a.eval_curves["test"], b.eval_curves["test"])
        for w1, w2 in zip(a.coefs + a.intercepts, b.coefs + b.intercepts):
            np.testing.assert_array_equal(w1, w2)
    assert {r.stop_reason for r in two} == {"callback", "epochs"}
    with pytest.raises(RetargetError, match="workers"):
        train_population(list(specs), X, Y, epochs=5, workers=0)


# ------------------------------------------------------------------------------ trainer="online"
ONLINE = dict(trainer="online", init="pybrain")
ONLINE_SPECS = [
    ("a", NetSpec((7,), "sigmoid", seed=1, **ONLINE)),
    ("b", NetSpec((5, 4), "tanh", learning_rate=0.005, seed=2, **ONLINE)),
    ("a", NetSpec((8, 3), "sigmoid", seed=1, epochs=40, **ONLINE)),  # seed 1 again: the same sample orders
    ("b", NetSpec((3, 4, 2), "tanh", seed=4, **ONLINE)),
    ("a", NetSpec((), seed=5, **ONLINE)),  # a linear model
    ("b", NetSpec((6,), "sigmoid", seed=6, trainer="online", init="uniform")),
    ("a", NetSpec((6, 6), "sigmoid", "adam", 0.01, seed=7)),  # a batch network in the same population
]


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_online_population_is_bit_identical_to_single_training(data, workers):
    keys, specs = zip(*ONLINE_SPECS)
    X, Y, evals = population_inputs(data, keys)
    results = train_population(list(specs), X, Y, evals=evals, epochs=EPOCHS, workers=workers)
    for i, (key, spec, result) in enumerate(zip(keys, specs, results)):
        x, y, xv, yv = data[key]
        alone = single(spec, x, y, {"val": (xv, yv), "test": (x[:5], y[:5])})
        assert result.stop_reason == "epochs" and result.n_epochs_trained == (spec.epochs or EPOCHS)
        if spec.trainer == "batch":
            np.testing.assert_allclose(result.train_curve, alone.train_curve_, rtol=0, atol=1e-5)
            continue
        np.testing.assert_array_equal(result.train_curve, alone.train_curve_, err_msg=f"net {i}")
        np.testing.assert_array_equal(result.pass_curve, alone.pass_curve_)
        np.testing.assert_array_equal(result.to_estimator().pass_curve_, alone.pass_curve_)
        for name in ("val", "test"):
            np.testing.assert_array_equal(result.eval_curves[name], alone.eval_curves_[name])
        for w, w_alone in zip(result.coefs + result.intercepts, alone.coefs_ + alone.intercepts_, strict=True):
            np.testing.assert_array_equal(w, w_alone)
        np.testing.assert_array_equal(result.predict(xv), alone.predict(xv))
        assert result.train_curve[-1] < result.train_curve[0]  # they trained


def test_online_population_with_pruning_and_callback_epochs(data):
    """A callback at chosen epochs stops networks; each stopped network is, bit for bit, the same network
    trained alone for that many epochs, with 1 worker and with 2."""
    keys, specs = zip(*ONLINE_SPECS)
    X, Y, evals = population_inputs(data, keys)
    chosen = [10, 25, 26, 80]

    def callback(epoch, train_mse, eval_mse):
        assert np.isfinite(train_mse).sum() >= 1 and set(eval_mse) == {"val", "test"}
        return np.arange(len(train_mse)) == (epoch % len(train_mse))

    runs = [
        train_population(
            list(specs), X, Y, evals=evals, epochs=EPOCHS, callback=callback, callback_epochs=chosen, workers=w
        )
        for w in (1, 2)
    ]
    assert {r.stop_reason for r in runs[0]} == {"callback", "epochs"}
    for i, (key, spec, a, b) in enumerate(zip(keys, specs, *runs)):
        assert a.n_epochs_trained == b.n_epochs_trained and a.stop_reason == b.stop_reason
        np.testing.assert_array_equal(a.train_curve, b.train_curve)
        if spec.trainer == "batch":
            continue
        x, y, xv, yv = data[key]
        alone = single(spec, x, y, {"val": (xv, yv), "test": (x[:5], y[:5])}, epochs=a.n_epochs_trained)
        np.testing.assert_array_equal(a.eval_curves["val"], alone.eval_curves_["val"], err_msg=f"net {i}")
        for w, w_alone in zip(a.coefs + a.intercepts, alone.coefs_ + alone.intercepts_, strict=True):
            np.testing.assert_array_equal(w, w_alone)


def test_online_diverging_network_stops_alone(data):
    x, y, _, _ = data["a"]
    specs = [NetSpec((5,), learning_rate=5.0, seed=0, **ONLINE), NetSpec((5,), seed=0, **ONLINE)]
    with pytest.raises(RetargetError, match="diverged"):
        single(specs[0], x * 100, y * 100, None, epochs=200)
    results = train_population(specs, x * 100, y * 100, epochs=200)
    assert results[0].stop_reason == "diverged" and results[0].n_epochs_trained < 200
    assert np.isfinite(results[0].train_curve).all() and len(results[0].pass_curve) == results[0].n_epochs_trained
    assert results[1].stop_reason == "epochs" and results[1].n_epochs_trained == 200


def test_online_needs_the_cpu_and_plain_sgd(data):
    x, y, _, _ = data["a"]
    with pytest.raises(RetargetError) as err:
        train_population([NetSpec((3,), "sigmoid", "adam", **ONLINE)], x, y, epochs=2)
    assert err.value.where == "model.optimizer"
    with pytest.raises(RetargetError) as err:
        train_population([NetSpec((3,), **ONLINE)], x, y, epochs=2, device="cuda")
    assert err.value.where == "model.device"


@pytest.mark.parametrize("workers", [1, 2])
def test_online_lanes_are_bit_identical_to_single_training(data, workers):
    """Networks with one seed, rows and layer sizes are trained four at a time (`OnlineLanes`), inputs
    zero-padded to the widest: each is still, bit for bit, the network trained alone, with other learning
    rates beside it, a diverging network in its group, and one stopped by the callback."""
    x, y, xv, yv = data["a"]
    widths, rates = (6, 3, 5, 2, 4, 1, 6), (0.01, 0.02, 0.005, 0.01, 0.03, 0.01, 5.0)
    specs = [NetSpec((5, 4), "sigmoid", learning_rate=lr, seed=3, **ONLINE) for lr in rates]
    scale = [1.0] * 6 + [100.0]  # the last one diverges
    X = [x[:, :k] * s for k, s in zip(widths, scale)]
    Y = [y * s for s in scale]
    evals = {"val": ([xv[:, :k] * s for k, s in zip(widths, scale)], [yv * s for s in scale])}
    stop_at = 30

    def callback(epoch, train_mse, eval_mse):
        return np.arange(len(train_mse)) == 1  # network 1 stops at epoch 30

    results = train_population(
        specs, X, Y, evals=evals, epochs=EPOCHS, callback=callback, callback_epochs=[stop_at], workers=workers
    )
    assert [r.stop_reason for r in results] == ["epochs", "callback", *["epochs"] * 4, "diverged"]
    for i, (spec, result) in enumerate(zip(specs[:6], results)):
        epochs = stop_at if i == 1 else EPOCHS
        alone = single(spec, X[i], Y[i], {"val": (evals["val"][0][i], evals["val"][1][i])}, epochs=epochs)
        assert result.n_epochs_trained == epochs
        np.testing.assert_array_equal(result.train_curve, alone.train_curve_, err_msg=f"net {i}")
        np.testing.assert_array_equal(result.eval_curves["val"], alone.eval_curves_["val"])
        np.testing.assert_array_equal(result.pass_curve, alone.pass_curve_)
        for w, w_alone in zip(result.coefs + result.intercepts, alone.coefs_ + alone.intercepts_, strict=True):
            np.testing.assert_array_equal(w, w_alone)
    assert results[6].n_epochs_trained < EPOCHS and np.isfinite(results[6].train_curve).all()
    assert results[6].coefs[0].shape == (6, 5)


def test_glibc_exp_gives_np_exp_bits():
    """The lanes kernel's sigmoid uses `glibc_exp` where `exact_exp()` holds: it must give numba's np.exp
    (the C library's exp) bit for bit, in its fast range, outside it (0, tiny, huge, inf, nan: np.exp itself)
    and on random bit patterns."""
    from retarget_lab.models import online

    if not online.exact_exp():
        pytest.skip("glibc_exp differs from this C library's exp: the kernels use np.exp (tested below)")
    rng = np.random.default_rng(7)
    x = np.concatenate(
        [
            rng.uniform(-40, 40, 200_000),
            rng.uniform(-800, 800, 100_000),
            np.exp2(rng.uniform(-60, 10, 100_000)) * rng.choice([-1, 1], 100_000),
            rng.integers(0, 2**64, 100_000, dtype=np.uint64).view(np.float64),
            [0.0, -0.0, 512.0, -512.0, 709.78, 709.79, -745.1, -745.2, 1e-300, np.inf, -np.inf, np.nan],
        ]
    )
    np.testing.assert_array_equal(online.glibc_exp(x).view(np.int64), online._numba_exp(x).view(np.int64))


@pytest.mark.parametrize("hidden", [(7,), (5, 4), (9, 3, 2)])
@pytest.mark.parametrize("activation", ["sigmoid", "tanh"])
@pytest.mark.parametrize("workers", [1, 2, 3])
def test_optimised_lanes_equal_the_reference_kernel(data, hidden, activation, workers):
    """The population's optimised path (four networks per lanes kernel, the sigmoid through `_exp_fast`)
    against `train_online_kernel` (ANNRegressor alone, libm's exp): per-epoch train / val / test
    curves, the pass curve and final weights bit for bit, for several topologies, both activations and any
    number of workers, with a group of four and a partial group of one."""
    from retarget_lab.models import online

    x, y, xv, yv = data["a"]
    widths = (6, 2, 5, 3, 4)
    specs = [NetSpec(hidden, activation, seed=11, **ONLINE) for _ in widths]
    X, Y = [x[:, :k] for k in widths], [y] * len(widths)
    evals = {
        "val": ([xv[:, :k] for k in widths], [yv] * len(widths)),
        "test": ([x[:5, :k] for k in widths], [y[:5]] * len(widths)),
    }
    results = train_population(specs, X, Y, evals=evals, epochs=60, workers=workers)
    for i, (spec, result) in enumerate(zip(specs, results)):
        ev = {"val": (evals["val"][0][i], yv), "test": (evals["test"][0][i], y[:5])}
        alone = single(spec, X[i], y, ev, epochs=60)
        np.testing.assert_array_equal(result.train_curve.view(np.int64), alone.train_curve_.view(np.int64))
        np.testing.assert_array_equal(result.pass_curve.view(np.int64), alone.pass_curve_.view(np.int64))
        for name in ("val", "test"):
            np.testing.assert_array_equal(result.eval_curves[name], alone.eval_curves_[name], err_msg=name)
        for w, w_alone in zip(result.coefs + result.intercepts, alone.coefs_ + alone.intercepts_, strict=True):
            np.testing.assert_array_equal(w.view(np.int64), w_alone.view(np.int64), err_msg=f"net {i}")
    lanes = online.OnlineLanes(
        [dict(coefs=[np.zeros((2, 3)), np.zeros((3, 1))], intercepts=[np.zeros(3), np.zeros(1)], learning_rate=0.01,
              X=np.zeros((4, 2)), Y=np.zeros((4, 1)))], activation, np.zeros((1, 4), dtype=np.int64), [], 1,
    )  # fmt: skip
    assert lanes.act == (2 if activation == "sigmoid" and online.exact_exp() else online.ACTIVATION_CODES[activation])
