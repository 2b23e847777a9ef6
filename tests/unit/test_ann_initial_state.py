"""ANNRegressor(initial_weights=..., sample_orders=...): a training run started from a given state. The
defaults reproduce the seed's draws bit for bit; a given state is checked against the topology, used as given
and never modified; bad values are one-line RetargetErrors naming the parameter."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone

from retarget_lab.errors import RetargetError
from retarget_lab.models import ANNRegressor
from retarget_lab.models.ann import init_weights
from retarget_lab.models.online import epoch_orders

RNG = np.random.default_rng(11)
X = RNG.uniform(-1, 1, (17, 3))
Y = np.cos(X @ RNG.normal(size=(3, 2)))
HIDDEN = (4, 3)
SIZES = [3, *HIDDEN, 2]


def same_fit(a: ANNRegressor, b: ANNRegressor) -> bool:
    return np.array_equal(a.train_curve_, b.train_curve_) and all(
        np.array_equal(u, v) for u, v in zip(a.coefs_ + a.intercepts_, b.coefs_ + b.intercepts_, strict=True)
    )


def state(init: str, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    return list(zip(*init_weights(SIZES, init, seed)))


@pytest.mark.parametrize("trainer", ["online", "batch"])
def test_given_weights_equal_to_the_seeds_draws_train_bitwise_the_same(trainer) -> None:
    kw = dict(hidden=HIDDEN, epochs=12, seed=3)
    make = ANNRegressor.paper if trainer == "online" else ANNRegressor
    drawn = make(**kw).fit(X, Y)
    init = "pybrain" if trainer == "online" else "uniform"
    given = make(**kw, initial_weights=state(init, 3)).fit(X, Y)
    assert same_fit(drawn, given)
    other = make(**kw, initial_weights=state(init, 4)).fit(X, Y)  # the weights come from the given state
    assert not np.array_equal(other.train_curve_, drawn.train_curve_)


def test_sample_orders_as_array_seed_and_callable() -> None:
    kw = dict(hidden=HIDDEN, epochs=9, seed=5)
    ref = ANNRegressor.paper(**kw).fit(X, Y)
    assert same_fit(ref, ANNRegressor.paper(**kw, sample_orders=epoch_orders(5, len(X), 9)).fit(X, Y))
    assert same_fit(ref, ANNRegressor.paper(**kw, sample_orders=lambda e, n: epoch_orders(5, n, e)).fit(X, Y))
    assert same_fit(ref, ANNRegressor.paper(**kw, sample_orders=5).fit(X, Y))
    # an int seeds the orders alone: the weights still come from `seed`
    by_int = ANNRegressor.paper(**kw, sample_orders=6).fit(X, Y)
    by_array = ANNRegressor.paper(**kw, sample_orders=epoch_orders(6, len(X), 9)).fit(X, Y)
    assert same_fit(by_int, by_array) and not np.array_equal(by_int.train_curve_, ref.train_curve_)
    longer = np.vstack([epoch_orders(5, len(X), 9), epoch_orders(0, len(X), 3)])  # extra rows are ignored
    assert same_fit(ref, ANNRegressor.paper(**kw, sample_orders=longer).fit(X, Y))


def test_a_fitted_state_restarts_training_and_is_not_modified() -> None:
    first = ANNRegressor.paper(hidden=HIDDEN, epochs=6, seed=1).fit(X, Y)
    start = list(zip(first.coefs_, first.intercepts_))
    copies = [(w.copy(), b.copy()) for w, b in start]
    second = ANNRegressor.paper(hidden=HIDDEN, epochs=6, initial_weights=start, sample_orders=2).fit(X, Y)
    assert second.train_curve_[0] < first.train_curve_[0]  # it went on from where the first stopped
    assert all(np.array_equal(w, c) and np.array_equal(b, d) for (w, b), (c, d) in zip(start, copies, strict=True))


def test_parameters_are_stored_untouched_and_clone() -> None:
    weights, orders = state("pybrain", 0), epoch_orders(0, len(X), 3)
    model = ANNRegressor.paper(hidden=HIDDEN, epochs=3, initial_weights=weights, sample_orders=orders)
    assert model.get_params()["initial_weights"] is weights and model.get_params()["sample_orders"] is orders
    assert same_fit(model.fit(X, Y), clone(model).fit(X, Y))


W_GOOD = state("pybrain", 0)
BAD = [
    ("initial_weights", W_GOOD[:2], "do not fit the topology [3, 4, 3, 2]"),  # a layer missing
    ("initial_weights", [(w.T, b) for w, b in W_GOOD], "do not fit the topology"),  # (out, in): transposed
    ("initial_weights", [(w, b[:-1]) for w, b in W_GOOD], "do not fit the topology"),  # a bias too short
    ("initial_weights", [(w * np.nan, b) for w, b in W_GOOD], "NaN or infinite"),
    ("initial_weights", [("a", "b")] * 3, "pairs of numbers"),
    ("sample_orders", epoch_orders(0, len(X), 2), "need an integer array of shape (4, 17)"),  # too few epochs
    ("sample_orders", epoch_orders(0, len(X) - 1, 4), "need an integer array of shape (4, 17)"),
    ("sample_orders", epoch_orders(0, len(X), 4).astype(float), "need an integer array"),
    ("sample_orders", np.zeros((4, len(X)), dtype=int), "row 0 (epoch 1) is not a permutation of 0..16"),
    ("sample_orders", lambda e, n: np.ones((e, n), dtype=int), "is not a permutation"),
]


@pytest.mark.parametrize("param, value, problem", BAD, ids=[f"{p}-{k}" for k, (p, _, _) in enumerate(BAD)])
def test_bad_state_is_one_line_error_naming_the_parameter(param, value, problem) -> None:
    model = ANNRegressor.paper(hidden=HIDDEN, epochs=4, **{param: value})
    with pytest.raises(RetargetError) as err:
        model.fit(X, Y)
    assert err.value.where == f"model.{param}" and problem in err.value.problem and "\n" not in str(err.value)
    assert not hasattr(model, "coefs_")


def test_batch_trainer_refuses_sample_orders() -> None:
    with pytest.raises(RetargetError, match="model.sample_orders: the batch trainer uses every sample at once"):
        ANNRegressor(hidden=HIDDEN, epochs=3, sample_orders=epoch_orders(0, len(X), 3)).fit(X, Y)
