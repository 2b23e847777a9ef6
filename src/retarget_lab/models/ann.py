"""Multi-layer perceptron (paper section 3.2): sigmoid or tanh hidden layers, a linear output layer,
trained by full-batch gradient descent. The paper built on PyBrain (`buildNetwork` + `BackpropTrainer`);
the defaults here are the batch equivalent of that setup (see `loss_reduction`).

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

from retarget_lab.errors import RetargetError
from retarget_lab.models.topology import huang_topology

ACTIVATIONS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "sigmoid": torch.sigmoid,
    "tanh": torch.tanh,
}
OPTIMIZERS = {"sgd": torch.optim.SGD, "adam": torch.optim.Adam}
INITS = ("uniform", "normal")
REDUCTIONS = ("sum", "mean")

# callback(epoch, train_mse, eval_mse) -> stop?
Callback = Callable[[int, float, "float | None"], bool]


class _MLP(torch.nn.Module):
    """h = g(h @ W + b) through the hidden layers, then a linear output layer (PyBrain's default outclass)."""

    def __init__(
        self, coefs: Sequence[np.ndarray], intercepts: Sequence[np.ndarray], activation: str
    ) -> None:
        super().__init__()
        self.W = torch.nn.ParameterList(
            [torch.nn.Parameter(torch.tensor(w, dtype=torch.float64)) for w in coefs]
        )
        self.b = torch.nn.ParameterList(
            [torch.nn.Parameter(torch.tensor(b, dtype=torch.float64)) for b in intercepts]
        )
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
    "normal": N(0, 1) for everything, PyBrain's `randomize()` default (the paper's networks)."""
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


class ANNRegressor(RegressorMixin, BaseEstimator):
    """Feed-forward network trained by full-batch gradient descent on all outputs at once.

    Parameters
    ----------
    hidden : "huang" (Huang 2003's two layers for the training set's m outputs and n samples, resolved in
        fit into hidden_layers_) or a sequence of layer sizes (>= 1 each; empty = a linear model).
    activation : "sigmoid" or "tanh" for the hidden layers; the output layer is linear.
    optimizer : "sgd" (plain gradient descent, the paper) or "adam".
    learning_rate : step size (> 0); the paper used 0.01.
    epochs : number of full-batch updates (>= 1); the paper settled on 1500.
    loss_reduction : "sum" minimises 0.5 * sum over samples and outputs of the squared error, "mean" the MSE.
        PyBrain's BackpropTrainer makes one online update per sample with the gradient of 0.5 * the sum of
        squared errors over the outputs; summing those gradients over the samples is the full-batch
        equivalent of one such epoch, so "sum" with learning rate 0.01 is the paper's training step.
        "mean" divides the step by n_samples * n_outputs.
    init : "uniform" (torch's default) or "normal" (PyBrain's); see `init_weights`.
    seed : seeds the weight initialisation; the same seed gives bitwise identical results on the CPU.
    device : "cpu" or "cuda" (or "cuda:N") for training; predict always runs on the CPU.

    Learned: coefs_ / intercepts_ (lists of float64 arrays, (in, out) and (out,)), hidden_layers_,
    train_curve_ (train MSE after every epoch, in y's units), eval_curve_ / eval_curves_ (with eval_set),
    n_epochs_trained_,
    n_features_in_, y_ndim_.
    """

    def __init__(
        self,
        hidden: str | Sequence[int] = "huang",
        activation: str = "sigmoid",
        optimizer: str = "sgd",
        learning_rate: float = 0.01,
        epochs: int = 1500,
        loss_reduction: str = "sum",
        init: str = "uniform",
        seed: int = 0,
        device: str = "cpu",
    ) -> None:
        self.hidden = hidden
        self.activation = activation
        self.optimizer = optimizer
        self.learning_rate = learning_rate
        self.epochs = epochs
        self.loss_reduction = loss_reduction
        self.init = init
        self.seed = seed
        self.device = device

    def _check_params(self) -> torch.device:
        for where, value, choices in (
            ("model.activation", self.activation, ACTIVATIONS),
            ("model.optimizer", self.optimizer, OPTIMIZERS),
            ("model.loss_reduction", self.loss_reduction, REDUCTIONS),
            ("model.init", self.init, INITS),
        ):
            if value not in choices:
                raise RetargetError(where, f"unknown value {value!r} (choose from {', '.join(choices)})")
        if not self.learning_rate > 0:
            raise RetargetError("model.learning_rate", f"must be > 0, got {self.learning_rate}")
        if not (isinstance(self.epochs, (int, np.integer)) and self.epochs >= 1):
            raise RetargetError("model.epochs", f"must be an integer >= 1, got {self.epochs!r}")
        if isinstance(self.hidden, str):
            if self.hidden != "huang":
                raise RetargetError(
                    "model.hidden", f"must be 'huang' or a list of sizes, got {self.hidden!r}"
                )
        elif not all(isinstance(h, (int, np.integer)) and h >= 1 for h in self.hidden):
            raise RetargetError("model.hidden", f"layer sizes must be integers >= 1, got {list(self.hidden)}")
        if self.device != "cpu" and not str(self.device).startswith("cuda"):
            raise RetargetError("model.device", f"must be 'cpu' or 'cuda', got {self.device!r}")
        if self.device != "cpu" and not torch.cuda.is_available():
            raise RetargetError("model.device", "CUDA is not available")
        return torch.device(self.device)

    def fit(self, X, y, eval_set: tuple | dict | None = None, callback: Callback | None = None) -> ANNRegressor:
        """Train for `epochs` full-batch steps. `eval_set=(X_eval, y_eval)` records eval_curve_; a dict
        {name: (X_eval, y_eval)} records eval_curves_[name] for each (and passes the callback a dict of MSEs);
        `callback(epoch, train_mse, eval_mse)` runs after every epoch (epoch counts from 1, so
        train_mse == train_curve_[epoch - 1]) and stops training by returning True (e.g. Optuna pruning)."""
        device = self._check_params()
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

        net = _MLP(*init_weights([X.shape[1], *hidden, m], self.init, self.seed), self.activation).to(device)
        opt = OPTIMIZERS[self.optimizer](net.parameters(), lr=self.learning_rate)
        # The matrices are tiny (tens of rows): on the CPU, intra-op threads only add synchronisation, and
        # when cores are shared (parallel sweeps) they made 1500 epochs 10x slower. Train on one thread.
        with _torch_threads(1 if device.type == "cpu" else None):
            train_curve, eval_curves = self._train(net, opt, tensor(X), tensor(Y), evals, named, callback)

        self.hidden_layers_ = hidden
        self.coefs_ = [w.detach().cpu().numpy().copy() for w in net.W]
        self.intercepts_ = [b.detach().cpu().numpy().copy() for b in net.b]
        self.train_curve_ = np.array(train_curve)
        self.eval_curves_ = {name: np.array(curve) for name, curve in eval_curves.items()}
        self.eval_curve_ = next(iter(self.eval_curves_.values()), None)
        self.n_epochs_trained_ = len(train_curve)
        self.y_ndim_ = y.ndim
        self._net = _MLP(self.coefs_, self.intercepts_, self.activation)  # CPU cache, from exactly the arrays
        return self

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
            if callback is not None and callback(
                epoch, train_mse, eval_mse if named else eval_mse.get("eval")
            ):
                break
        return train_curve, eval_curves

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
