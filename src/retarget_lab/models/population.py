"""Train a whole population of small MLPs at once, as batched array operations (the paper's ANN search).

Every network is the one `ANNRegressor` would train with the same hyper-parameters and seed: the same initial
weights (`init_weights`), the same full-batch loss, the same SGD or Adam step, the same per-epoch curves.
Only the arithmetic is arranged differently.

How the networks are batched, top to bottom:
1. Networks are grouped by what cannot be padded away: depth, activation, optimiser, and the numbers of
   training and evaluation samples.
2. Inside a group, networks are sorted by size and cut into "buckets" (a dynamic programme over the sorted
   list trades the work wasted on padding against the fixed cost of one more bucket per epoch).
3. A bucket is one batched network: weights W_l of shape (P, d_l, d_l+1), biases (P, 1, d_l+1), where d_l is
   the largest layer l in the bucket. A smaller network sits in the top-left corner of those arrays, zeros
   around it. Padded inputs and targets are zero, and padded hidden units are multiplied by a 0/1 mask after
   the activation (sigmoid(0) = 0.5 would leak otherwise). Then every padded weight gets an exactly zero
   gradient, so it stays zero under SGD and Adam alike, and every network computes exactly its own function.
4. Each epoch, per bucket: one backward pass on the training rows (gradients by hand, the math below),
   the update, then one forward pass on the training *and* evaluation rows at once, which gives the train
   and eval MSE of the updated networks and the errors the next epoch differentiates.

Why numpy on the CPU: on these tiny stacked matrices, numpy's `matmul` (OpenBLAS) ran 3-4x faster than
torch's `bmm` (MKL) on the development machine, and `scipy.special.expit` / `np.tanh` several times faster
than torch's. The same code runs on torch tensors for `device="cuda"` (`backend="torch"` also runs it on the
CPU, which is how the tests check that path).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from retarget_lab.errors import RetargetError
from retarget_lab.models.ann import ANNRegressor, init_weights

BETA1, BETA2, ADAM_EPS = 0.9, 0.999, 1e-8  # torch.optim.Adam's defaults, which ANNRegressor uses
# The fixed cost of one bucket per epoch (Python and array dispatch, ~20 array operations), expressed in
# multiply-adds of the matrix products: a bucket must save at least this much padding to be worth it.
BUCKET_OVERHEAD_MACS = 1e6

# callback(epoch, train_mse (P,), {eval name: mse (P,)}) -> networks to stop (bool (P,)) or None.
# Entries of networks that are no longer training are NaN.
PopulationCallback = Callable[[int, np.ndarray, dict[str, np.ndarray]], "np.ndarray | None"]


@dataclass(frozen=True)
class NetSpec:
    """One network of the population: `ANNRegressor`'s hyper-parameters (hidden is a tuple of sizes here).
    `epochs` None trains for train_population's `epochs`."""

    hidden: tuple[int, ...]
    activation: str = "sigmoid"
    optimizer: str = "sgd"
    learning_rate: float = 0.01
    loss_reduction: str = "sum"
    init: str = "uniform"
    seed: int = 0
    epochs: int | None = None


@dataclass
class PopulationResult:
    """A trained network: weights as ANNRegressor stores them ((in, out) and (out,) float64 arrays), the train
    MSE after every epoch, each eval set's MSE after every epoch, and why it stopped: "epochs", "callback"
    or "diverged" (the curves then end before the epoch whose train MSE was not finite)."""

    spec: NetSpec
    coefs: list[np.ndarray]
    intercepts: list[np.ndarray]
    train_curve: np.ndarray
    eval_curves: dict[str, np.ndarray]
    stop_reason: str
    y_ndim: int = 2

    @property
    def n_epochs_trained(self) -> int:
        return len(self.train_curve)

    def to_estimator(self) -> ANNRegressor:
        """A fitted ANNRegressor holding these weights and curves (predict, save, use in a Retargeter)."""
        s = self.spec
        est = ANNRegressor(
            hidden=s.hidden, activation=s.activation, optimizer=s.optimizer, learning_rate=s.learning_rate,
            epochs=len(self.train_curve), loss_reduction=s.loss_reduction, init=s.init, seed=s.seed,
        )  # fmt: skip
        est.hidden_layers_ = tuple(s.hidden)
        est.coefs_ = [w.copy() for w in self.coefs]
        est.intercepts_ = [b.copy() for b in self.intercepts]
        est.train_curve_ = self.train_curve.copy()
        est.eval_curves_ = {k: v.copy() for k, v in self.eval_curves.items()}
        est.eval_curve_ = next(iter(est.eval_curves_.values()), None)
        est.n_epochs_trained_ = len(self.train_curve)
        est.n_features_in_ = self.coefs[0].shape[0]
        est.y_ndim_ = self.y_ndim
        return est

    def predict(self, X) -> np.ndarray:
        return self.to_estimator().predict(X)


# ------------------------------------------------------------------------------------------ array backends
def _sigmoid_(a: np.ndarray) -> np.ndarray:
    """1 / (1 + exp(-a)) in place (3x faster than scipy's expit here); exp overflows to inf for a << 0: 0."""
    np.negative(a, out=a)
    np.exp(a, out=a)
    a += 1.0
    return np.reciprocal(a, out=a)


def _tanh_(a: np.ndarray) -> np.ndarray:
    return np.tanh(a, out=a)


class _NumpyBackend:
    name = "numpy"
    act = {"sigmoid": _sigmoid_, "tanh": _tanh_}

    def asarray(self, a: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(a, dtype=np.float64)

    def numpy(self, a: np.ndarray) -> np.ndarray:
        return a

    sqrt = staticmethod(np.sqrt)

    @contextmanager
    def threads(self, n: int | None) -> Iterator[None]:
        with np.errstate(all="ignore"), threadpool_limits(n):  # a diverging network overflows: reported
            yield


class _TorchBackend:
    name = "torch"
    act = {"sigmoid": torch.sigmoid, "tanh": torch.tanh}

    def __init__(self, device: str) -> None:
        self.device = torch.device(device)

    def asarray(self, a: np.ndarray) -> torch.Tensor:
        return torch.tensor(a, dtype=torch.float64, device=self.device)

    def numpy(self, a: torch.Tensor) -> np.ndarray:
        return a.cpu().numpy()

    sqrt = staticmethod(torch.sqrt)

    @contextmanager
    def threads(self, n: int | None) -> Iterator[None]:
        old = torch.get_num_threads()
        if n is not None and self.device.type == "cpu":
            torch.set_num_threads(n)
        try:
            with torch.no_grad():
                yield
        finally:
            torch.set_num_threads(old)


def _backend(device: str, backend: str | None):
    if device != "cpu" and not str(device).startswith("cuda"):
        raise RetargetError("model.device", f"must be 'cpu' or 'cuda', got {device!r}")
    if device != "cpu" and not torch.cuda.is_available():
        raise RetargetError("model.device", "CUDA is not available")
    if backend not in (None, "numpy", "torch"):
        raise RetargetError("backend", f"must be 'numpy' or 'torch', got {backend!r}")
    if device != "cpu" and backend == "numpy":
        raise RetargetError("backend", "numpy runs on the CPU only; use backend='torch' with device='cuda'")
    if backend == "torch" or device != "cpu":
        return _TorchBackend(device)
    return _NumpyBackend()


# ------------------------------------------------------------------------------------------ one bucket
class _Bucket:
    """P networks of one depth, activation and optimiser, zero-padded to the bucket's largest sizes, trained
    as one batched network. Rows of X and Y: the n training rows, then each eval set's rows.

    A bias is a weight from a constant-1 input: every layer's input H_l carries a last column of ones and
    W_l (P, d_l + 1, d_l+1) holds the biases in its last row, so H_l @ W_l = h_l @ W + b, and the bias
    gradient is part of H_l^T delta. The H_l are allocated once; each forward pass writes into them."""

    def __init__(self, xp, ids: list[int], specs, data, sizes: list[list[int]], n_train: int, n_eval: list[int]):
        self.xp, self.ids, self.sizes = xp, ids, sizes
        self.sigmoid = specs[ids[0]].activation == "sigmoid"
        self.g = xp.act[specs[ids[0]].activation]
        self.adam = specs[ids[0]].optimizer == "adam"
        self.n, self.n_eval = n_train, n_eval
        P, rows = len(ids), n_train + sum(n_eval)
        self.dims = [max(col) for col in zip(*sizes)]  # the padded layer sizes

        H = [np.ones((P, rows, d + 1)) for d in self.dims[:-1]]  # layer inputs, with the ones column
        H[0][..., :-1] = 0.0
        Y = np.zeros((P, rows, self.dims[-1]))
        W = [np.zeros((P, a + 1, b)) for a, b in zip(self.dims[:-1], self.dims[1:])]
        masks = [np.zeros((P, 1, d)) for d in self.dims[1:-1]]
        self.m_out = np.array([s[-1] for s in sizes], dtype=float)  # real outputs, for the MSE
        scale = np.ones(P)  # d(0.5 * sum of squares)/d(output) = err ("sum"); mean of squares: 2 err / (n m)
        for p, (i, size) in enumerate(zip(ids, sizes)):
            x, y = data[i]
            H[0][p, :, : size[0]], Y[p, :, : size[-1]] = x, y
            coefs, intercepts = init_weights(size, specs[i].init, specs[i].seed)
            for l, (w, b) in enumerate(zip(coefs, intercepts)):
                W[l][p, : w.shape[0], : w.shape[1]] = w
                W[l][p, -1, : b.shape[0]] = b
            for l, d in enumerate(size[1:-1]):
                masks[l][p, 0, :d] = 1.0
            if specs[i].loss_reduction == "mean":
                scale[p] = 2.0 / (n_train * self.m_out[p])
        self.H, self.Y, self.W = [xp.asarray(h) for h in H], xp.asarray(Y), [xp.asarray(w) for w in W]
        self.masks = [xp.asarray(m) for m in masks]
        self.scale = None if np.all(scale == 1) else xp.asarray(scale[:, None, None])
        # Row k of `splits` picks split k's rows (train, then each eval set): splits @ err^2 sums them.
        bounds = np.cumsum([0, n_train, *n_eval])
        splits = np.zeros((1, len(bounds) - 1, rows))
        for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
            splits[0, k, a:b] = 1.0
        self.splits = xp.asarray(splits)
        self.split_counts = np.diff(bounds)
        self.lr_np = np.array([specs[i].learning_rate for i in ids], dtype=float)
        self.set_active(np.ones(P, dtype=bool))
        if self.adam:
            self.m = [xp.asarray(np.zeros(w.shape)) for w in W]
            self.v = [xp.asarray(np.zeros(w.shape)) for w in W]
        self.forward()

    def set_active(self, active: np.ndarray) -> None:
        """Stopped networks get a zero step size: their weights freeze (their curves are cut afterwards)."""
        self.active = active
        self.lr = self.xp.asarray((self.lr_np * active)[:, None, None])

    def forward(self) -> None:
        """h_l = g(H_l-1 @ W_l) * mask_l through the hidden layers, then a linear output layer; keeps the layer
        inputs H and the output error on every row."""
        for l, mask in enumerate(self.masks):
            h = self.g(self.H[l] @ self.W[l])
            self.H[l + 1][..., :-1] = h * mask if self.sigmoid else h  # padded units: tanh(0) is already 0
        self.err = self.H[-1] @ self.W[-1] - self.Y

    def gradients(self) -> list:
        """Back-propagation of each network's own loss on the training rows: dLoss/dW_l for every layer."""
        n = self.n
        delta = self.err[:, :n] if self.scale is None else self.err[:, :n] * self.scale  # dLoss / d(output)
        grads = []
        for l in reversed(range(len(self.W))):
            H = self.H[l][:, :n]
            grads.append(H.mT @ delta)
            if l > 0:  # back through W_l (not its bias row) and the activation
                h = H[..., :-1]
                dg = h * (1 - h) if self.sigmoid else 1 - h * h  # sigmoid' = h (1 - h), tanh' = 1 - h^2
                delta = (delta @ self.W[l][:, :-1].mT) * dg
        return grads[::-1]

    def epoch(self, t: int) -> tuple[np.ndarray, list[np.ndarray]]:
        """One full-batch step, then the forward pass of the updated networks; returns (train MSE (P,),
        [eval MSE (P,) per eval set])."""
        for l, grad in enumerate(self.gradients()):
            if self.adam:  # torch.optim.Adam, elementwise per weight, so batched as is
                self.m[l] = BETA1 * self.m[l] + (1 - BETA1) * grad
                self.v[l] = BETA2 * self.v[l] + (1 - BETA2) * grad * grad
                denom = self.xp.sqrt(self.v[l]) / math.sqrt(1 - BETA2**t) + ADAM_EPS
                self.W[l] -= (self.lr / (1 - BETA1**t)) * self.m[l] / denom
            else:
                self.W[l] -= self.lr * grad
        self.forward()
        sse = self.xp.numpy((self.splits @ (self.err * self.err)).sum(axis=2))  # (P, splits): sum of squares
        mse = sse / (self.split_counts[None, :] * self.m_out[:, None])
        return mse[:, 0], [mse[:, k] for k in range(1, mse.shape[1])]

    def weights(self, p: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Network p's own weights and biases, cut out of the padded arrays."""
        size = self.sizes[p]
        coefs = [self.xp.numpy(W[p, :a, :b]).copy() for W, a, b in zip(self.W, size[:-1], size[1:])]
        intercepts = [self.xp.numpy(W[p, -1, :b]).copy() for W, b in zip(self.W, size[1:])]
        return coefs, intercepts


# ------------------------------------------------------------------------------------------ bucketing
def _macs(dims: Sequence[int], rows: int, n_train: int) -> float:
    """Multiply-adds of one padded network per epoch: forward on every row, two products back on the
    training rows."""
    return sum(a * b for a, b in zip(dims[:-1], dims[1:])) * (rows + 2 * n_train)


def _plan_buckets(sizes: list[list[int]], rows: int, n_train: int) -> list[list[int]]:
    """Cut networks of one group (same depth) into buckets: sort by size, then choose the contiguous cuts that
    minimise the padded work plus BUCKET_OVERHEAD_MACS per bucket (a dynamic programme, O(P^2))."""
    order = sorted(range(len(sizes)), key=lambda i: sizes[i][::-1])  # outputs first: regions stay together
    best = [0.0] + [math.inf] * len(order)  # best[j]: cost of the first j networks
    cut = [0] * (len(order) + 1)
    for j in range(1, len(order) + 1):
        dims = [0] * len(sizes[order[0]])
        for i in range(j - 1, -1, -1):  # bucket = order[i:j]
            dims = [max(a, b) for a, b in zip(dims, sizes[order[i]])]
            cost = best[i] + BUCKET_OVERHEAD_MACS + (j - i) * _macs(dims, rows, n_train)
            if cost < best[j]:
                best[j], cut[j] = cost, i
    buckets, j = [], len(order)
    while j > 0:
        buckets.append([order[k] for k in range(cut[j], j)])
        j = cut[j]
    return buckets[::-1]


# ------------------------------------------------------------------------------------------ the trainer
def _per_spec(value, n: int, where: str) -> list:
    """One array shared by every spec, or a sequence with one array per spec."""
    if isinstance(value, np.ndarray) or not isinstance(value, Sequence):
        return [value] * n
    if len(value) != n:
        raise RetargetError(where, f"needs one array per network ({n}), got {len(value)}")
    return list(value)


def _check_data(X, Y, where: str) -> tuple[np.ndarray, np.ndarray]:
    X = np.asarray(X, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    Y = Y.reshape(len(Y), -1) if Y.ndim == 1 else Y
    if X.ndim != 2 or Y.ndim != 2 or len(X) != len(Y) or len(X) == 0:
        raise RetargetError(where, f"needs X (n, d) and Y (n, m) with the same n >= 1, got {X.shape}, {Y.shape}")
    if not (np.isfinite(X).all() and np.isfinite(Y).all()):
        raise RetargetError(where, "contains NaN or infinite values")
    return X, Y


def _check_spec(spec: NetSpec, epochs: int) -> None:
    ANNRegressor(
        hidden=spec.hidden,
        activation=spec.activation,
        optimizer=spec.optimizer,
        learning_rate=spec.learning_rate,
        epochs=spec.epochs or epochs,
        loss_reduction=spec.loss_reduction,
        init=spec.init,
        seed=spec.seed,
    )._check_params()  # the same checks and messages as a single network
    if isinstance(spec.hidden, str):
        raise RetargetError("model.hidden", f"a population needs explicit layer sizes, got {spec.hidden!r}")


def train_population(
    specs: Sequence[NetSpec],
    X_train,
    Y_train,
    evals: Mapping[str, tuple] | None = None,
    epochs: int = 1500,
    callback: PopulationCallback | None = None,
    device: str = "cpu",
    backend: str | None = None,
    threads: int | None = 1,
) -> list[PopulationResult]:
    """Train every network of `specs` together; returns one PopulationResult per spec, in order.

    X_train / Y_train: one (n, d) / (n, m) array for all networks, or a list with one per spec (networks may
    differ in inputs and outputs, e.g. regions and PCA variances). `evals` = {name: (X, Y)}, each shared or
    per spec like the training data; every name gets a curve. `epochs` is the default of specs whose
    `epochs` is None. `callback(epoch, train_mse, eval_mse)` sees the whole population after every epoch
    and returns the networks to stop (e.g. pruning). A network whose train MSE stops being finite is stopped
    with stop_reason "diverged" (ANNRegressor raises instead; a population goes on).

    device "cpu" (numpy, or torch with backend="torch") or "cuda"; `threads`: BLAS / torch threads during
    training (None leaves the current setting; 1 was fastest on the 2-core development machine)."""
    xp = _backend(device, backend)
    if not (isinstance(epochs, (int, np.integer)) and epochs >= 1):
        raise RetargetError("model.epochs", f"must be an integer >= 1, got {epochs!r}")
    specs = [NetSpec(**{**spec.__dict__, "hidden": tuple(spec.hidden)}) for spec in specs]
    for spec in specs:
        _check_spec(spec, epochs)
    P = len(specs)
    names = list(evals or {})
    train = [
        _check_data(x, y, "X_train") for x, y in zip(_per_spec(X_train, P, "X_train"), _per_spec(Y_train, P, "Y_train"))
    ]
    evals_data = {
        name: [
            _check_data(x, y, f"evals.{name}")
            for x, y in zip(_per_spec(evals[name][0], P, f"evals.{name}"), _per_spec(evals[name][1], P, name))
        ]
        for name in names
    }
    # Each network's rows: training rows, then each eval set's rows (one forward pass computes them all).
    data = []
    for i in range(P):
        x, y = train[i]
        for name in names:
            xe, ye = evals_data[name][i]
            if xe.shape[1] != x.shape[1] or ye.shape[1] != y.shape[1]:
                raise RetargetError(f"evals.{name}", f"network {i}: eval data has other dimensions than X_train")
        data.append(
            (
                np.vstack([x, *(evals_data[n][i][0] for n in names)]),
                np.vstack([y, *(evals_data[n][i][1] for n in names)]),
            )
        )
    limits = np.array([spec.epochs or epochs for spec in specs])
    E = int(limits.max()) if P else 0
    y_ndim = [np.ndim(y) for y in _per_spec(Y_train, P, "Y_train")]

    # Groups: what cannot be padded away; then buckets inside each group.
    groups: dict[tuple, list[int]] = {}
    for i, spec in enumerate(specs):
        sizes = (len(train[i][0]), *(len(evals_data[n][i][0]) for n in names))
        groups.setdefault((len(spec.hidden), spec.activation, spec.optimizer, sizes), []).append(i)

    with xp.threads(threads):
        buckets = []
        for (_, _, _, sizes), ids in groups.items():
            layer_sizes = [[data[i][0].shape[1], *specs[i].hidden, data[i][1].shape[1]] for i in ids]
            for part in _plan_buckets(layer_sizes, sum(sizes), sizes[0]):
                members, member_sizes = [ids[k] for k in part], [layer_sizes[k] for k in part]
                buckets.append(_Bucket(xp, members, specs, data, member_sizes, sizes[0], list(sizes[1:])))
        curves = np.full((1 + len(names), E, P), np.nan)  # [train, *evals] x epoch x network
        trained = np.zeros(P, dtype=int)
        reason = np.array(["epochs"] * P, dtype=object)
        active = np.ones(P, dtype=bool)
        for t in range(1, E + 1):
            for bucket in buckets:
                if not bucket.active.any():
                    continue
                train_mse, eval_mse = bucket.epoch(t)
                curves[0, t - 1, bucket.ids] = train_mse
                for k, mse in enumerate(eval_mse):
                    curves[1 + k, t - 1, bucket.ids] = mse
            now = curves[:, t - 1]
            now[:, ~active] = np.nan
            diverged = active & ~np.isfinite(now[0])
            reason[diverged] = "diverged"
            active &= ~diverged
            trained[active] = t
            if callback is not None and active.any():
                train_now = np.where(active, now[0], np.nan)
                stop = callback(t, train_now, {n: np.where(active, now[1 + k], np.nan) for k, n in enumerate(names)})
                if stop is not None:
                    stop = active & np.asarray(stop, dtype=bool)
                    reason[stop] = "callback"
                    active &= ~stop
            active &= limits > t
            for bucket in buckets:
                if not np.array_equal(bucket.active, active[bucket.ids]):
                    bucket.set_active(active[bucket.ids])
            if not active.any():
                break

        results: list[PopulationResult | None] = [None] * P
        for bucket in buckets:
            for p, i in enumerate(bucket.ids):
                coefs, intercepts = bucket.weights(p)
                results[i] = PopulationResult(
                    spec=specs[i],
                    coefs=coefs,
                    intercepts=intercepts,
                    train_curve=curves[0, : trained[i], i].copy(),
                    eval_curves={n: curves[1 + k, : trained[i], i].copy() for k, n in enumerate(names)},
                    stop_reason=str(reason[i]),
                    y_ndim=y_ndim[i],
                )
    return results
