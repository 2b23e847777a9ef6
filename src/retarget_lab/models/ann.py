"""Multi-layer perceptron (paper section 3.2): sigmoid or tanh hidden layers, a linear output layer, trained
either per sample as PyBrain's `BackpropTrainer` did for the paper (`trainer="online"`, see `models.online`)
or by full-batch gradient descent (`trainer="batch"`, SGD or Adam).

Two sets of settings (docs/ann_training.md):
- the estimator's defaults, `ANNRegressor()`: what a scikit-learn user expects to learn on any data set
  (full batch, Adam, the mean squared error, torch's uniform initialisation, 500 epochs);
- `PAPER_ANN` / `ANNRegressor.paper()`: the paper's PyBrain setup (per-sample SGD, learning rate 0.01,
  N(0, 1) initial weights, 1500 epochs), which `conf/model/ann.yaml`, the sweeps and the report use.

Weights live in numpy (`coefs_`, `intercepts_`, shapes (in, out) as in sklearn's MLPRegressor) so a fitted
model saves without pickle; the torch module is only a private cache rebuilt from them. Everything is float64:
the nets are tiny, so it costs nothing noticeable, and it makes runs bitwise reproducible and easy to compare
with other implementations.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

import numpy as np
import torch
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from retarget_lab import checks
from retarget_lab.errors import RetargetError
from retarget_lab.models import params
from retarget_lab.models.online import OnlineNet, epoch_orders
from retarget_lab.models.topology import huang_topology

# The names are declared once in models.params; these map them to torch's functions (strict: the same names).
ACTIVATIONS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = dict(
    zip(params.ACTIVATIONS, (torch.sigmoid, torch.tanh), strict=True)
)
OPTIMIZERS = dict(zip(params.OPTIMIZERS, (torch.optim.SGD, torch.optim.Adam), strict=True))

# The paper's networks as PyBrain trained them: buildNetwork(..., bias=True) with randomize()'s N(0, 1) weights,
# BackpropTrainer(learningrate=0.01, momentum=0., batchlearning=False), 1500 epochs (section 5.3).
PAPER_ANN = {
    "hidden": "huang",
    "activation": "sigmoid",
    "trainer": "online",
    "optimizer": "sgd",
    "learning_rate": 0.01,
    "epochs": 1500,
    "loss_reduction": "sum",
    "init": "pybrain",
}

# callback(epoch, train_mse, eval_mse) -> stop?
Callback = Callable[[int, float, "float | None"], bool]


class _MLP(torch.nn.Module):
    """h = g(h @ W + b) through the hidden layers, then a linear output layer (PyBrain's default outclass)."""

    def __init__(self, coefs: Sequence[np.ndarray], intercepts: Sequence[np.ndarray], activation: str) -> None:
        super().__init__()
        self.W = torch.nn.ParameterList([torch.nn.Parameter(torch.tensor(w, dtype=torch.float64)) for w in coefs])
        self.b = torch.nn.ParameterList([torch.nn.Parameter(torch.tensor(b, dtype=torch.float64)) for b in intercepts])
        self.g = ACTIVATIONS[activation]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for W, b in zip(self.W[:-1], self.b[:-1], strict=True):
            x = self.g(x @ W + b)
        return x @ self.W[-1] + self.b[-1]


@contextmanager
def _torch_threads(n: int | None) -> Iterator[None]:
    """Run with n intra-op threads (None: leave torch's setting), restoring the old count afterwards."""
    old = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def init_weights(sizes: Sequence[int], init: str, seed: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Reproducible initial weights for layer sizes [n_in, *hidden, n_out], drawn on the CPU from a
    torch.Generator seeded with `seed` (so they do not depend on the training device).

    "uniform": U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights and biases, torch's nn.Linear default.
    "pybrain" (or its old name "normal"): N(0, 1) for every weight and bias, as PyBrain's `randomize()` draws
    them for the paper's networks (the draws themselves are torch's, in the order W_1, b_1, W_2, ...)."""
    gen = torch.Generator().manual_seed(seed)
    coefs, intercepts = [], []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
        for shape, out in (((fan_in, fan_out), coefs), ((fan_out,), intercepts)):
            if init == "uniform":
                bound = 1.0 / math.sqrt(fan_in)
                w = (2 * torch.rand(shape, generator=gen, dtype=torch.float64) - 1) * bound
            else:
                w = torch.randn(shape, generator=gen, dtype=torch.float64)
            out.append(w.numpy())
    return coefs, intercepts


def check_initial_weights(state, sizes: Sequence[int]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """`state` as (coefs, intercepts) float64 copies, after checking it is one (W, b) pair per layer of
    `sizes` ([n_in, *hidden, n_out]) with W (fan_in, fan_out) and b (fan_out,), all finite; a
    RetargetError naming model.initial_weights otherwise."""
    where = "model.initial_weights"
    expected = ", ".join(f"({a}, {b}) + ({b},)" for a, b in zip(sizes[:-1], sizes[1:]))
    try:
        pairs = [(np.array(w, dtype=np.float64), np.array(b, dtype=np.float64)) for w, b in state]
    except (TypeError, ValueError) as err:
        raise RetargetError(where, f"must be a sequence of (W, b) pairs of numbers ({err})") from None
    got = ", ".join(f"{w.shape} + {b.shape}" for w, b in pairs)
    shapes_ok = len(pairs) == len(sizes) - 1 and all(
        w.shape == (a, c) and b.shape == (c,) for (w, b), a, c in zip(pairs, sizes[:-1], sizes[1:])
    )
    if not shapes_ok:
        raise RetargetError(where, f"shapes {got or 'none'} do not fit the topology {list(sizes)}: need {expected}")
    if not all(np.isfinite(w).all() and np.isfinite(b).all() for w, b in pairs):
        raise RetargetError(where, "holds a NaN or infinite value")
    return [w for w, _ in pairs], [b for _, b in pairs]


def check_sample_orders(orders, epochs: int, n: int) -> np.ndarray:
    """`orders` as a contiguous (epochs, n) int64 array whose every row is a permutation of range(n) (rows
    past `epochs` dropped); a RetargetError naming model.sample_orders otherwise."""
    where = "model.sample_orders"
    a = np.asarray(orders)
    if a.ndim != 2 or a.shape[0] < epochs or a.shape[1] != n or not np.issubdtype(a.dtype, np.integer):
        problem = f"need an integer array of shape ({epochs}, {n}) (epochs, training samples)"
        raise RetargetError(where, f"{problem}, got {a.dtype} {a.shape}")
    a = np.ascontiguousarray(a[:epochs], dtype=np.int64)
    bad = np.flatnonzero((np.sort(a, axis=1) != np.arange(n)).any(axis=1))
    if len(bad):
        raise RetargetError(where, f"row {bad[0]} (epoch {bad[0] + 1}) is not a permutation of 0..{n - 1}")
    return a


class ANNRegressor(RegressorMixin, BaseEstimator):
    """Feed-forward network on all outputs at once. The defaults suit any scikit-learn data set; the paper's
    settings are `ANNRegressor.paper()` (`PAPER_ANN`).

    Parameters
    ----------
    hidden : "huang" (Huang 2003's two layers for the training set's m outputs and n samples, resolved in
        fit into hidden_layers_) or a sequence of layer sizes (>= 1 each; empty = a linear model).
    activation : "sigmoid" or "tanh" for the hidden layers; the output layer is linear.
    trainer : "batch" (one full-batch step per epoch with `optimizer`) or "online" (PyBrain's
        BackpropTrainer: every epoch the samples in a fresh random order from `seed`, one plain SGD step per
        sample on 0.5 * its summed squared error; needs optimizer="sgd", loss_reduction="sum", the CPU).
    optimizer : "sgd" (plain gradient descent) or "adam" (batch only).
    learning_rate : step size (> 0); the paper used 0.01.
    epochs : passes over the training set (>= 1); the paper settled on 1500.
    loss_reduction : batch: "sum" minimises 0.5 * sum over samples and outputs of the squared error (each
        sample's step as PyBrain takes it, summed over the epoch: online and batch agree to first order in
        the learning rate), "mean" the MSE (the step divided by n_samples * n_outputs / 2). Online: "sum".
    init : "uniform" (torch's default) or "pybrain" (N(0, 1), PyBrain's; "normal" is the same); see
        `init_weights`.
    seed : seeds the weight initialisation (and the online trainer's sample orders, `epoch_orders`); the same
        seed gives bitwise identical results on the CPU.
    device : "cpu" or "cuda" (or "cuda:N") for batch training; predict always runs on the CPU.
    initial_weights : None (drawn by `init` from `seed`) or the starting state, a sequence of (W, b) per
        layer from the input to the output layer, W of shape (fan_in, fan_out) and b of shape (fan_out,): the
        orientation of coefs_ / intercepts_ (h_out = h_in @ W + b), so a fitted model's
        `list(zip(coefs_, intercepts_))` restarts it. Both trainers; copied, never modified.
    sample_orders : online trainer only (the batch trainer uses every sample at once): None (a fresh
        permutation per epoch from `seed`, `epoch_orders`), an int (that seed for the orders alone, the
        weights keeping `seed`), an (epochs, n_samples) int array whose row t is the permutation of the
        training rows in epoch t (more rows are ignored), or a callable (epochs, n_samples) -> such an array.

    Learned: coefs_ / intercepts_ (lists of float64 arrays, (in, out) and (out,)), hidden_layers_,
    train_curve_ (train MSE after every epoch, in y's units), eval_curve_ / eval_curves_ (with eval_set),
    pass_curve_ (online only: the MSE measured during each epoch's pass, every sample's error before its own
    update; PyBrain's `train()` returns 0.5 x this), n_epochs_trained_, n_features_in_, y_ndim_.
    """

    _parameter_checks = params.ANN  # each parameter's type, range or choices, declared once

    def __init__(
        self,
        hidden: str | Sequence[int] = "huang",
        activation: str = "sigmoid",
        trainer: str = "batch",
        optimizer: str = "adam",
        learning_rate: float = 0.01,
        epochs: int = 500,
        loss_reduction: str = "mean",
        init: str = "uniform",
        seed: int = 0,
        device: str = "cpu",
        initial_weights: Sequence[tuple] | None = None,
        sample_orders: np.ndarray | int | Callable[[int, int], np.ndarray] | None = None,
    ) -> None:
        self.hidden = hidden
        self.activation = activation
        self.trainer = trainer
        self.optimizer = optimizer
        self.learning_rate = learning_rate
        self.epochs = epochs
        self.loss_reduction = loss_reduction
        self.init = init
        self.seed = seed
        self.device = device
        self.initial_weights = initial_weights
        self.sample_orders = sample_orders

    @classmethod
    def paper(cls, **overrides) -> ANNRegressor:
        """The paper's network as PyBrain trained it (`PAPER_ANN`), with any parameter overridden."""
        return cls(**{**PAPER_ANN, **overrides})

    def check_params(self) -> torch.device:
        """Every parameter's value, checked as `fit` checks it first (one-line RetargetErrors named after the
        `model.*` option), and the torch device to train on. Public so that a caller that trains the network
        by other means (a population job) refuses the same settings with the same messages."""
        checks.check_params(self)  # each value against its one declaration (models.params.ANN)
        if self.device != "cpu" and not torch.cuda.is_available():
            raise RetargetError("model.device", "CUDA is not available")
        if self.trainer == "online":  # PyBrain's trainer has no other step, loss or device to offer
            if self.optimizer != "sgd":
                raise RetargetError("model.optimizer", f"the online trainer is plain SGD, got {self.optimizer!r}")
            if self.loss_reduction != "sum":
                problem = f"the online trainer steps on each sample's summed loss, got {self.loss_reduction!r}"
                raise RetargetError("model.loss_reduction", problem)
            if self.device != "cpu":
                raise RetargetError("model.device", "the online trainer runs on the CPU only")
        elif self.sample_orders is not None:
            problem = "the batch trainer uses every sample at once; only trainer='online' takes sample orders"
            raise RetargetError("model.sample_orders", problem)
        return torch.device(self.device)

    def fit(self, X, y, eval_set: tuple | dict | None = None, callback: Callback | None = None) -> ANNRegressor:
        """Train for `epochs` epochs. `eval_set=(X_eval, y_eval)` records eval_curve_; a dict
        {name: (X_eval, y_eval)} records eval_curves_[name] for each (and passes the callback a dict of MSEs);
        `callback(epoch, train_mse, eval_mse)` runs after every epoch (epoch counts from 1, so
        train_mse == train_curve_[epoch - 1]) and stops training by returning True (e.g. Optuna pruning)."""
        device = self.check_params()
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True, dtype=np.float64)
        Y = y.reshape(len(y), -1)
        n, m = Y.shape
        hidden = huang_topology(m, n) if isinstance(self.hidden, str) else tuple(int(h) for h in self.hidden)

        def tensor(a: np.ndarray) -> torch.Tensor:
            return torch.tensor(a, dtype=torch.float64, device=device)  # a copy: inputs may be read-only

        named = isinstance(eval_set, dict)
        evals = {}
        for name, (X_eval, y_eval) in (eval_set if named else {"eval": eval_set} if eval_set else {}).items():
            X_eval = validate_data(self, X_eval, reset=False, dtype=np.float64)
            evals[name] = tensor(X_eval), tensor(np.asarray(y_eval, dtype=np.float64).reshape(len(X_eval), -1))
            if evals[name][1].shape[1] != m:
                raise RetargetError("eval_set", f"y_eval has {evals[name][1].shape[1]} outputs, y has {m}")

        coefs, intercepts = self._initial_state([X.shape[1], *hidden, m])
        self.pass_curve_ = None
        if self.trainer == "online":
            eval_data = {name: (x.numpy(), y.numpy()) for name, (x, y) in evals.items()}
            train_curve, eval_curves = self._train_online(coefs, intercepts, X, Y, eval_data, named, callback)
        else:
            net = _MLP(coefs, intercepts, self.activation).to(device)
            opt = OPTIMIZERS[self.optimizer](net.parameters(), lr=self.learning_rate)
            # The matrices are tiny (tens of rows): on the CPU, intra-op threads only add synchronisation, and
            # when cores are shared (parallel sweeps) they made 1500 epochs 10x slower. Train on one thread.
            with _torch_threads(1 if device.type == "cpu" else None):
                train_curve, eval_curves = self._train(net, opt, tensor(X), tensor(Y), evals, named, callback)
            coefs = [w.detach().cpu().numpy().copy() for w in net.W]
            intercepts = [b.detach().cpu().numpy().copy() for b in net.b]

        self.hidden_layers_ = hidden
        self.coefs_, self.intercepts_ = coefs, intercepts
        self.train_curve_ = np.array(train_curve)
        self.eval_curves_ = {name: np.array(curve) for name, curve in eval_curves.items()}
        self.eval_curve_ = next(iter(self.eval_curves_.values()), None)
        self.n_epochs_trained_ = len(train_curve)
        self.y_ndim_ = y.ndim
        self._net = _MLP(self.coefs_, self.intercepts_, self.activation)  # CPU cache, from exactly the arrays
        return self

    def _initial_state(self, sizes: Sequence[int]) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The starting (coefs, intercepts): `initial_weights` checked against the topology and copied, or
        drawn by `init_weights`."""
        if self.initial_weights is None:
            return init_weights(sizes, self.init, self.seed)
        return check_initial_weights(self.initial_weights, sizes)

    def _sample_orders(self, n: int) -> np.ndarray:
        """The online trainer's (epochs, n) sample orders from `sample_orders` (see the class docstring)."""
        given = self.sample_orders
        if given is None or isinstance(given, (int, np.integer)):
            return epoch_orders(self.seed if given is None else int(given), n, self.epochs)
        orders = given(self.epochs, n) if callable(given) else given
        return check_sample_orders(orders, self.epochs, n)

    def _train(
        self,
        net: _MLP,
        opt: torch.optim.Optimizer,
        Xt: torch.Tensor,
        Yt: torch.Tensor,
        evals: dict[str, tuple[torch.Tensor, torch.Tensor]],
        named: bool,
        callback: Callback | None,
    ) -> tuple[list[float], dict[str, list[float]]]:
        """Full-batch descent; returns the train MSE and every eval set's MSE after every epoch."""
        train_curve, eval_curves = [], {name: [] for name in evals}
        sq = (net(Xt) - Yt) ** 2
        for epoch in range(1, self.epochs + 1):
            loss = 0.5 * sq.sum() if self.loss_reduction == "sum" else sq.mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sq = (net(Xt) - Yt) ** 2  # the model after this epoch: recorded now, differentiated next epoch
            train_mse = sq.mean().item()
            if not math.isfinite(train_mse):
                raise RetargetError(
                    "model.learning_rate",
                    f"training diverged to NaN at epoch {epoch}; lower the learning rate",
                )
            train_curve.append(train_mse)
            eval_mse = {}
            with torch.no_grad():
                for name, (Xe, Ye) in evals.items():
                    eval_mse[name] = ((net(Xe) - Ye) ** 2).mean().item()
                    eval_curves[name].append(eval_mse[name])
            if callback is not None and callback(epoch, train_mse, eval_mse if named else eval_mse.get("eval")):
                break
        return train_curve, eval_curves

    def _train_online(self, coefs, intercepts, X, Y, evals, named: bool, callback: Callback | None):
        """PyBrain's per-sample backprop (`models.online`); updates coefs / intercepts in place, sets
        pass_curve_, returns the curves as `_train` does. Without a callback all epochs run in one call."""
        net = OnlineNet(
            coefs, intercepts, self.activation, self.learning_rate, self.seed,
            np.vstack([X, *(x for x, _ in evals.values())]), np.vstack([Y, *(y for _, y in evals.values())]),
            [len(x) for x, _ in evals.values()], self.epochs, self._sample_orders(len(X)),
        )  # fmt: skip
        done = 0
        for stop in range(1, self.epochs + 1) if callback else [self.epochs]:
            end = net.run(done, stop)
            if end < stop:  # the training MSE of epoch end + 1 is not finite
                raise RetargetError(
                    "model.learning_rate", f"training diverged to NaN at epoch {end + 1}; lower the learning rate"
                )
            done = stop
            if callback is not None:
                eval_mse = {name: float(net.curves[1 + k, done - 1]) for k, name in enumerate(evals)}
                if callback(done, float(net.curves[0, done - 1]), eval_mse if named else eval_mse.get("eval")):
                    break
        new_coefs, new_intercepts = net.weights()
        coefs[:], intercepts[:] = new_coefs, new_intercepts
        self.pass_curve_ = net.pass_curve[:done].copy()
        return list(net.curves[0, :done]), {name: list(net.curves[1 + k, :done]) for k, name in enumerate(evals)}

    def predict(self, X) -> np.ndarray:
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        net = getattr(self, "_net", None)
        if net is None:  # e.g. weights loaded from a file: rebuild the cache
            net = self._net = _MLP(self.coefs_, self.intercepts_, self.activation)
        with torch.no_grad(), _torch_threads(1):  # tiny matrices: threads only add synchronisation (see fit)
            out = net(torch.tensor(X)).numpy()
        return out.ravel() if self.y_ndim_ == 1 else out

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags
