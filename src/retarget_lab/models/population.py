"""Train a whole population of small MLPs at once (the paper's ANN search).

Every network is the one `ANNRegressor` would train with the same hyper-parameters and seed: the same initial
weights (`init_weights`), the same loss, the same SGD or Adam step, the same per-epoch curves.

`trainer="online"` networks (PyBrain's per-sample backprop) are trained four at a time by the compiled lanes
kernel of `models.online` (networks with the same seed, rows, layer sizes but the inputs, activation and epoch
limit: one network per SIMD lane, each lane doing exactly what `ANNRegressor(trainer="online")`'s kernel does),
so they are bit-identical to the same networks trained alone; `workers` threads train different groups side
by side (the kernel releases the GIL). Each network has its own sample orders, from its own seed
(`epoch_orders`); networks with the same seed and number of training rows share them. The rest of this
docstring is about `trainer="batch"` networks, whose arithmetic is arranged differently from ANNRegressor's
(to 1e-5, not bitwise):

How the networks are batched, top to bottom:
1. Networks are grouped by what cannot be padded away: depth, activation, optimiser, and the numbers of
   training and evaluation samples.
2. Inside a group, networks are sorted by size and cut into "buckets" (a dynamic programme over the sorted
   list trades the work wasted on padding against the fixed cost of one more bucket per epoch).
3. A bucket is one batched network, laid out rows first (see `_Bucket`): networks that share an input
   matrix (the same region and PCA variance) compute their first layer as ONE product X @ [W_1 | ... | W_q],
   and its gradient as one X^T @ [delta_1 | ... | delta_q]; later layers are stacked products, zero-padded
   to the bucket's largest sizes. Padded weights have learning rate 0, so every network computes exactly
   its own function and its own weights get exactly their own gradients.
4. Each epoch, per bucket: one backward pass on the training rows (gradients by hand, the math in
   `_Bucket`), the update, then one forward pass on the training *and* evaluation rows at once, which gives
   the train and eval MSE of the updated networks and the errors the next epoch differentiates. Each bucket
   runs all its epochs (or, with a callback, all those up to the callback's next epoch) before the next
   bucket starts: its arrays stay in the caches.

Why numpy on the CPU: on these tiny stacked matrices, numpy's `matmul` (OpenBLAS) ran 3-4x faster than
torch's `bmm` (MKL) on the development machine, and `scipy.special.expit` / `np.tanh` several times faster
than torch's. The same code runs on torch tensors for `device="cuda"` (`backend="torch"` also runs it on the
CPU, which is how the tests check that path).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from functools import partial

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from retarget_lab.errors import RetargetError
from retarget_lab.models.ann import PAPER_ANN, ANNRegressor, init_weights
from retarget_lab.models.online import LANES, OnlineLanes, epoch_orders

BETA1, BETA2, ADAM_EPS = 0.9, 0.999, 1e-8  # torch.optim.Adam's defaults, which ANNRegressor uses
# The fixed cost of one bucket per epoch (Python and array dispatch, ~20 array operations), expressed in
# multiply-adds of the matrix products: a bucket must save at least this much padding to be worth it.
BUCKET_OVERHEAD_MACS = 1e6
RUN_OVERHEAD_MACS = 1e5  # one more run (input matrix) in a bucket: two more products per epoch
# Bias into a hidden layer's constant unit: sigmoid(50) and tanh(50) are exactly 1.0, their derivatives 0.
CONSTANT_BIAS = 50.0
ELEMENTWISE_MACS = 30  # one hidden unit on one row: ~8 elementwise passes (exp the dearest), in multiply-adds

# callback(epoch, train_mse (P,), {eval name: mse (P,)}) -> networks to stop (bool (P,)) or None.
# Entries of networks that are no longer training are NaN.
PopulationCallback = Callable[[int, np.ndarray, dict[str, np.ndarray]], "np.ndarray | None"]


@dataclass(frozen=True)
class NetSpec:
    """One network of the population: `ANNRegressor`'s hyper-parameters (hidden is a tuple of sizes here).
    `epochs` None trains for train_population's `epochs`. The defaults are those of the full-batch search
    (not ANNRegressor()'s); the paper's PyBrain setup is trainer="online", init="pybrain"."""

    hidden: tuple[int, ...]
    activation: str = "sigmoid"
    optimizer: str = "sgd"
    learning_rate: float = 0.01
    loss_reduction: str = "sum"
    init: str = "uniform"
    seed: int = 0
    epochs: int | None = None
    trainer: str = "batch"

    @classmethod
    def paper(cls, hidden: Sequence[int], **overrides) -> NetSpec:
        """The paper's preset (`PAPER_ANN`: online, pybrain init, SGD at 0.01) for these hidden layers."""
        preset = {k: v for k, v in PAPER_ANN.items() if k not in ("hidden", "epochs")}
        return cls(tuple(hidden), **{**preset, **overrides})


@dataclass
class PopulationResult:
    """A trained network: weights as ANNRegressor stores them ((in, out) and (out,) float64 arrays), the train
    MSE after every epoch, each eval set's MSE after every epoch, and why it stopped: "epochs", "callback"
    or "diverged" (the curves then end before the epoch whose train MSE was not finite). pass_curve: online
    networks only, the MSE seen during each epoch's pass (ANNRegressor's pass_curve_)."""

    spec: NetSpec
    coefs: list[np.ndarray]
    intercepts: list[np.ndarray]
    train_curve: np.ndarray
    eval_curves: dict[str, np.ndarray]
    stop_reason: str
    y_ndim: int = 2
    pass_curve: np.ndarray | None = None

    @property
    def n_epochs_trained(self) -> int:
        return len(self.train_curve)

    def to_estimator(self) -> ANNRegressor:
        """A fitted ANNRegressor holding these weights and curves (predict, save, use in a Retargeter)."""
        s = self.spec
        est = ANNRegressor(
            hidden=s.hidden, activation=s.activation, trainer=s.trainer, optimizer=s.optimizer,
            learning_rate=s.learning_rate, epochs=len(self.train_curve), loss_reduction=s.loss_reduction,
            init=s.init, seed=s.seed,
        )  # fmt: skip
        est.hidden_layers_ = tuple(s.hidden)
        est.coefs_ = [w.copy() for w in self.coefs]
        est.intercepts_ = [b.copy() for b in self.intercepts]
        est.train_curve_ = self.train_curve.copy()
        est.eval_curves_ = {k: v.copy() for k, v in self.eval_curves.items()}
        est.eval_curve_ = next(iter(est.eval_curves_.values()), None)
        est.n_epochs_trained_ = len(self.train_curve)
        est.pass_curve_ = None if self.pass_curve is None else self.pass_curve.copy()
        est.n_features_in_ = self.coefs[0].shape[0]
        est.y_ndim_ = self.y_ndim
        return est

    def predict(self, X) -> np.ndarray:
        return self.to_estimator().predict(X)


# ------------------------------------------------------------------------------------------ array backends
def _sigmoid_(a: np.ndarray) -> np.ndarray:
    """1 / (1 + exp(-a)) in place (3x faster than scipy's expit here): exactly 0 at -inf, 1 at +inf."""
    np.negative(a, out=a)
    np.exp(a, out=a)
    a += 1.0
    return np.divide(1.0, a, out=a)  # np.reciprocal is 2x slower (not vectorised for float64)


def _tanh_(a: np.ndarray) -> np.ndarray:
    return np.tanh(a, out=a)


def _sigmoid_grad_(delta: np.ndarray, h: np.ndarray, tmp: np.ndarray) -> None:
    """delta *= sigmoid'(a) = h (1 - h), in place; tmp: scratch of delta's shape."""
    np.subtract(1.0, h, out=tmp)
    tmp *= h
    delta *= tmp


def _tanh_grad_(delta: np.ndarray, h: np.ndarray, tmp: np.ndarray) -> None:
    """delta *= tanh'(a) = 1 - h^2, in place."""
    np.multiply(h, h, out=tmp)
    np.subtract(1.0, tmp, out=tmp)
    delta *= tmp


class _NumpyBackend:
    name = "numpy"
    act = {"sigmoid": _sigmoid_, "tanh": _tanh_}
    act_grad = {"sigmoid": _sigmoid_grad_, "tanh": _tanh_grad_}

    def asarray(self, a: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(a, dtype=np.float64)

    def numpy(self, a: np.ndarray) -> np.ndarray:
        return a

    matmul = staticmethod(np.matmul)  # matmul(a, b, out): strided views in and out go straight to BLAS

    sqrt = staticmethod(np.sqrt)

    @contextmanager
    def threads(self, n: int | None) -> Iterator[None]:
        with np.errstate(all="ignore"), threadpool_limits(n):  # a diverging network overflows: reported
            yield


class _TorchBackend:
    name = "torch"
    act = {"sigmoid": torch.Tensor.sigmoid_, "tanh": torch.Tensor.tanh_}
    act_grad = {
        "sigmoid": lambda delta, h, tmp: delta.mul_(h * (1 - h)),
        "tanh": lambda delta, h, tmp: delta.mul_(1 - h * h),
    }

    def __init__(self, device: str) -> None:
        self.device = torch.device(device)

    def asarray(self, a: np.ndarray) -> torch.Tensor:
        return torch.tensor(a, dtype=torch.float64, device=self.device)

    def numpy(self, a: torch.Tensor) -> np.ndarray:
        return a.cpu().numpy()

    @staticmethod
    def matmul(a: torch.Tensor, b: torch.Tensor, out: torch.Tensor) -> None:
        out.copy_(a @ b)  # out is a strided view; torch's out= would not write through it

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
    """P networks of one depth, activation and optimiser, trained as one batched network.

    Layer k (k = 0 .. K-1) has c_k columns per network: a hidden layer D_k + 1 (D_k its largest size in the
    bucket, plus one constant unit, below), the output layer M (the largest output count). Rows: the n
    training rows, then each eval set's rows, R in all.

    Layout, rows first: layer k's outputs for the whole bucket are ONE (R, P * c_k) array H_k, network p in
    columns [p c_k, (p + 1) c_k). The training rows are then a prefix, every elementwise pass runs over one
    contiguous array, and
    - layer 0 of the networks that share an input matrix X (same region and PCA variance: a "run", side by
      side in the bucket) is ONE product X @ [W_a | ... | W_b], and its gradient ONE product
      X^T @ [delta_a | ... | delta_b]: inputs are never padded;
    - every later layer is a stacked product over the networks, (P, R, c_k-1) @ (P, c_k-1, c_k), on views.

    Biases and padding, without masks: each hidden layer ends with a constant unit whose output, 1, is the
    next layer's bias input (the last row of W holds the biases: H @ W = h @ W + b, and H^T delta includes the
    bias gradient). Its only nonzero weight in is its bias, CONSTANT_BIAS, where sigmoid and tanh round to
    exactly 1 (and their derivatives to exactly 0). The units between a network's own and the constant one
    are padding: all their weights in and out are 0, so whatever they output (sigmoid(0) = 0.5), they add 0
    to the next layer, and get a zero delta back. Every weight that is not one of a network's own (padding,
    the constant units' weights in) has learning rate 0, so it never moves, under SGD and Adam alike: each
    network computes exactly its own function, and its own weights get exactly their own gradients.

    All weights live in one flat vector theta (gradient, learning rates and Adam moments alike: one update
    per bucket); W0 (one (d + 1, (b - a) c_0) matrix per run) and W (k >= 1: (P, c_k-1, c_k)) are views of
    it. WT holds copies of the W^T, refreshed after each update (delta @ W^T is 1.6x faster from them)."""

    def __init__(self, xp, ids, specs, data, inputs, sizes, n_train: int, n_eval: list[int]):
        """ids: the networks, sorted so that equal `inputs` (index of the input matrix) are side by side;
        data[i] = (X, Y) on every row; sizes: [n_in, *hidden, n_out] per network."""
        spec = specs[ids[0]]
        self.xp, self.ids, self.sizes = xp, np.array(ids), sizes
        self.g, self.g_grad = xp.act[spec.activation], xp.act_grad[spec.activation]
        self.adam = spec.optimizer == "adam"
        self.n, self.n_eval = n_train, n_eval
        self.P = P = len(ids)
        R, K = n_train + sum(n_eval), len(sizes[0]) - 1
        dims = [max(col) for col in zip(*sizes)]
        self.c = c = [d + 1 for d in dims[1:-1]] + [dims[-1]]

        # Runs [a, b) of networks with one input matrix, which gets a ones column (layer 0's bias input).
        self.runs, a = [], 0
        for b in range(1, P + 1):
            if b == P or inputs[ids[b]] != inputs[ids[a]]:
                self.runs.append((a, b, np.hstack([data[ids[a]][0], np.ones((R, 1))])))
                a = b
        blocks = [np.zeros((x.shape[1], b - a, c[0])) for a, b, x in self.runs]  # layer 0, per run
        blocks += [np.zeros((P, ci, co)) for ci, co in zip(c[:-1], c[1:])]  # layers 1 .. K-1
        owner = [np.zeros(w.shape, dtype=int) - 1 for w in blocks]  # which network a weight is of; -1: none
        Y = np.zeros((R, P, c[-1]))
        self.m_out = np.array([s[-1] for s in sizes], dtype=float)  # real outputs, for the MSE
        scale = np.ones(P)  # d(0.5 * sum of squares)/d(output) = err ("sum"); mean of squares: 2 err / (n m)
        for r, (a, b, _) in enumerate(self.runs):
            for p in range(a, b):
                i, size = ids[p], sizes[p]
                Y[:, p, : size[-1]] = data[i][1]
                coefs, intercepts = init_weights(size, specs[i].init, specs[i].seed)
                for k, (w, bias) in enumerate(zip(coefs, intercepts)):
                    j = r if k == 0 else len(self.runs) + k - 1
                    Wk, own = (blocks[j][:, p - a], owner[j][:, p - a]) if k == 0 else (blocks[j][p], owner[j][p])
                    Wk[: w.shape[0], : w.shape[1]], Wk[-1, : w.shape[1]] = w, bias  # (c_k-1, c_k), biases last
                    own[: w.shape[0], : w.shape[1]], own[-1, : w.shape[1]] = p, p
                    if k < K - 1:  # a hidden layer: its constant unit (the padded units' weights stay 0)
                        Wk[-1, -1] = CONSTANT_BIAS
                if specs[i].loss_reduction == "mean":
                    scale[p] = 2.0 / (n_train * self.m_out[p])

        self.owner = np.concatenate([o.ravel() for o in owner])
        self.cost = R * (len(self.owner) + ELEMENTWISE_MACS * P * sum(c[:-1]))  # ~multiply-adds per epoch
        self.theta = xp.asarray(np.concatenate([w.ravel() for w in blocks]))
        self.grad = xp.asarray(np.zeros(len(self.owner)))
        self.W0, self.G0 = self._views(self.theta, blocks, 0), self._views(self.grad, blocks, 0)
        self.W, self.G = self._views(self.theta, blocks, 1), self._views(self.grad, blocks, 1)
        self.WT = [None, *(xp.asarray(np.ascontiguousarray(W.mT)) for W in blocks[len(self.runs) :])]
        self.X = [xp.asarray(x) for _, _, x in self.runs]
        self.Y = xp.asarray(Y.reshape(R, -1))
        self.H = [xp.asarray(np.zeros((R, P * ck))) for ck in c]  # layer outputs (the last: output, then error)
        self.D = [xp.asarray(np.zeros((n_train, P * ck))) for ck in c[:-1]]  # hidden layers' deltas
        self.tmp = [xp.asarray(np.zeros((n_train, P * ck))) for ck in c[:-1]]
        self.scale = None if np.all(scale == 1) else xp.asarray(np.repeat(scale, c[-1])[None, :])
        # Row k of `splits` picks split k's rows (train, then each eval set): splits @ err^2 sums them.
        bounds = np.cumsum([0, n_train, *n_eval])
        splits = np.zeros((len(bounds) - 1, R))
        for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
            splits[k, a:b] = 1.0
        self.splits = xp.asarray(splits)
        # The views the products read and write, made once (no copies): stacked (P, rows, c_k) views of
        # the buffers, layer 0's outputs and deltas per run, and the delta of each layer's outputs.
        st, n = self._stacked, n_train
        self.err = self.H[-1]
        self.delta_out = self.err[:n] if self.scale is None else xp.asarray(np.zeros((n, P * c[-1])))
        deltas = [*self.D, self.delta_out]
        self.H_st = [st(h, k) for k, h in enumerate(self.H)]
        self.HnT_st = [st(h[:n], k).mT for k, h in enumerate(self.H)]  # training rows, transposed: H^T
        self.delta_st = [st(d, k) for k, d in enumerate(deltas)]
        self.run_out = [self.H[0][:, a * c[0] : b * c[0]] for a, b, _ in self.runs]
        self.run_delta = [deltas[0][:, a * c[0] : b * c[0]] for a, b, _ in self.runs]
        self.XnT = [x[:n].T for x in self.X]
        self.split_counts = np.diff(bounds)
        self.lr_np = np.array([specs[i].learning_rate for i in ids], dtype=float)
        self.set_active(np.ones(P, dtype=bool))
        if self.adam:
            self.m, self.v = xp.asarray(np.zeros(len(self.owner))), xp.asarray(np.zeros(len(self.owner)))
        self.forward()

    def _views(self, flat, blocks: list[np.ndarray], k: int) -> list:
        """Views of `flat` shaped like the blocks: k = 0, layer 0's matrices per run, (d + 1, (b - a) c_0);
        k = 1: [None, W_1, ..., W_K-1] (stacked per network)."""
        offsets = np.cumsum([0, *(w.size for w in blocks)])
        views = [flat[o : o + w.size].reshape(w.shape) for o, w in zip(offsets, blocks)]
        if k == 0:
            return [v.reshape(v.shape[0], -1) for v in views[: len(self.runs)]]
        return [None, *views[len(self.runs) :]]

    def _stacked(self, a, k: int):
        """(rows, P c_k) -> (P, rows, c_k): layer k's per-network matrices, as a view."""
        return a.reshape(a.shape[0], self.P, self.c[k]).swapaxes(0, 1)

    def set_active(self, active: np.ndarray) -> None:
        """Per-weight learning rates: the owner's, 0 for padding and for stopped networks (their weights
        freeze; their curves are cut afterwards)."""
        self.active = active
        self.lr = self.xp.asarray(np.append(self.lr_np * active, 0.0)[self.owner])  # owner -1: the 0 appended

    def forward(self) -> None:
        """H_k = g(H_k-1 @ W_k) through the hidden layers (activations in place), then a linear output layer;
        keeps the layer outputs H and the output error (in H[-1]) on every row."""
        for X, W, out in zip(self.X, self.W0, self.run_out):  # layer 0: X @ [W_a | ... | W_b] per run
            self.xp.matmul(X, W, out)
        for k in range(1, len(self.c)):
            self.g(self.H[k - 1])
            self.xp.matmul(self.H_st[k - 1], self.W[k], self.H_st[k])
        self.err -= self.Y  # err is H[-1]

    def gradients(self) -> None:
        """Back-propagation of each network's own loss on the training rows into self.grad (dLoss/dtheta):
        dLoss/dW_k = H_k-1^T delta_k, and delta_k-1 = (delta_k @ W_k^T) * g'(a_k-1)."""
        xp, n = self.xp, self.n
        if self.scale is not None:  # dLoss / d(output): err, or err * 2 / (n m) for the mean
            self.delta_out[...] = self.err[:n] * self.scale
        for k in range(len(self.c) - 1, 0, -1):
            xp.matmul(self.HnT_st[k - 1], self.delta_st[k], self.G[k])  # H_k-1^T delta_k
            xp.matmul(self.delta_st[k], self.WT[k], self.delta_st[k - 1])  # delta_k @ W_k^T, into D[k-1]
            self.g_grad(self.D[k - 1], self.H[k - 1][:n], self.tmp[k - 1])  # sigmoid' = h (1 - h), tanh' = 1 - h^2
        for XT, delta, G in zip(self.XnT, self.run_delta, self.G0):  # X^T @ [delta_a | ... | delta_b] per run
            xp.matmul(XT, delta, G)

    def epoch(self, t: int) -> np.ndarray:
        """One full-batch step, then the forward pass of the updated networks; returns the MSE of every network
        (columns) on the training rows and each eval set (rows): (1 + eval sets, P)."""
        self.gradients()
        theta, grad = self.theta, self.grad
        if self.adam:  # torch.optim.Adam, elementwise per weight, so batched as is
            self.m *= BETA1
            self.m += (1 - BETA1) * grad
            self.v *= BETA2
            self.v += (1 - BETA2) * grad * grad
            denom = self.xp.sqrt(self.v) / math.sqrt(1 - BETA2**t) + ADAM_EPS
            theta -= (self.lr / (1 - BETA1**t)) * self.m / denom
        else:
            grad *= self.lr
            theta -= grad
        for W, WT in zip(self.W[1:], self.WT[1:]):
            WT[...] = W.mT
        self.forward()
        sse = (self.splits @ (self.err * self.err)).reshape(len(self.splits), self.P, -1).sum(axis=2)
        return self.xp.numpy(sse) / (self.split_counts[:, None] * self.m_out[None, :])

    def weights(self, p: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Network p's own weights and biases, cut out of the padded arrays."""
        size = self.sizes[p]
        r = next(r for r, (a, b, _) in enumerate(self.runs) if a <= p < b)
        a, b, x = self.runs[r]
        mats = [self.W0[r].reshape(x.shape[1], b - a, self.c[0])[:, p - a], *(W[p] for W in self.W[1:])]
        coefs = [self.xp.numpy(W[:fan_in, :fan_out]).copy() for W, fan_in, fan_out in zip(mats, size[:-1], size[1:])]
        intercepts = [self.xp.numpy(W[-1, :fan_out]).copy() for W, fan_out in zip(mats, size[1:])]
        return coefs, intercepts


# ------------------------------------------------------------------------------------------ bucketing
def _bucket_cost(dims, n_nets, in_rows, n_runs, rows: int, n_train: int):
    """Estimated cost of one bucket epoch in multiply-adds: layer 0 per run (in_rows: the networks' input
    sizes + 1, summed; forward on every row, the gradient on the training rows), the later layers padded to
    `dims` (forward, weight gradient, delta back), the elementwise passes over the hidden units, and the
    fixed costs of the bucket and of each run. Works elementwise on arrays (dims: one per layer size)."""
    c = [d + 1 for d in dims[1:-1]] + [dims[-1]]
    first = in_rows * c[0] * (rows + n_train)
    later = sum(a * b for a, b in zip(c[:-1], c[1:])) * (rows + 2 * n_train)
    elementwise = ELEMENTWISE_MACS * sum(c[:-1]) * rows
    return BUCKET_OVERHEAD_MACS + RUN_OVERHEAD_MACS * n_runs + first + n_nets * (later + elementwise)


def _plan_buckets(sizes: list[list[int]], inputs: list[int], rows: int, n_train: int) -> list[list[int]]:
    """Cut networks of one group (same depth) into buckets: sort by size, then choose the contiguous cuts that
    minimise the summed `_bucket_cost` (a dynamic programme, O(P^2), each step vectorised over the possible
    starts of the last bucket). inputs[k]: network k's input matrix; each bucket comes back sorted by it
    (networks sharing an input side by side)."""
    order = sorted(range(len(sizes)), key=lambda i: sizes[i][::-1])  # outputs first: regions stay together
    S = np.array([sizes[i] for i in order])
    best = np.zeros(len(order) + 1)  # best[j]: cost of the first j networks
    cut = [0] * (len(order) + 1)
    for j in range(1, len(order) + 1):
        # The last bucket is order[i:j]; row r of these arrays is i = j - 1 - r.
        dims = np.maximum.accumulate(S[j - 1 :: -1], axis=0)
        in_rows = np.cumsum(S[j - 1 :: -1, 0] + 1)
        runs, seen = [], set()
        for i in range(j - 1, -1, -1):
            seen.add(inputs[order[i]])
            runs.append(len(seen))
        cost = best[j - 1 :: -1] + _bucket_cost(dims.T, np.arange(1, j + 1), in_rows, np.array(runs), rows, n_train)
        r = int(np.argmin(cost))
        best[j], cut[j] = cost[r], j - 1 - r
    buckets, j = [], len(order)
    while j > 0:
        buckets.append(sorted(order[cut[j] : j], key=lambda k: inputs[k]))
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


def _check_spec(spec: NetSpec, epochs: int, device: str) -> None:
    ANNRegressor(
        hidden=spec.hidden,
        activation=spec.activation,
        trainer=spec.trainer,
        optimizer=spec.optimizer,
        learning_rate=spec.learning_rate,
        epochs=spec.epochs or epochs,
        loss_reduction=spec.loss_reduction,
        init=spec.init,
        seed=spec.seed,
    ).check_params()  # the same checks and messages as a single network
    if isinstance(spec.hidden, str):
        raise RetargetError("model.hidden", f"a population needs explicit layer sizes, got {spec.hidden!r}")
    if spec.trainer == "online" and device != "cpu":
        raise RetargetError("model.device", "the online trainer runs on the CPU only")


def _run_epochs(bucket: _Bucket, epochs: range, curves, trained, reason, active, limits) -> None:
    """Train `bucket` through `epochs`, recording its curves; networks that diverge (train MSE not finite) or
    reach their own epoch limit stop (their weights freeze, their curves stay NaN from there)."""
    ids = bucket.ids
    first_limit = limits[ids].min()
    for t in epochs:
        act = active[ids]
        if not act.any():
            return
        now = bucket.epoch(t)
        if act.all() and t < first_limit and np.isfinite(now[0]).all():
            curves[:, t - 1, ids] = now  # the common case: nothing to decide
            trained[ids] = t
            continue
        now[:, ~act] = np.nan
        curves[:, t - 1, ids] = now
        diverged = act & ~np.isfinite(now[0])
        reason[ids[diverged]] = "diverged"
        act &= ~diverged
        trained[ids[act]] = t
        act &= limits[ids] > t
        active[ids] = act
        if not np.array_equal(bucket.active, act):
            bucket.set_active(act)


def _run_lanes(lanes: OnlineLanes, ids: list[int], epochs: range, curves, trained, reason, active, limits) -> None:
    """Train online networks ids (lanes of `lanes`, one epoch limit) through `epochs` (1-based), as
    `_run_epochs` does a bucket: curves recorded, each stopped when it diverges (curves cut before that
    epoch), reaches its limit or was stopped (its weights then stay as they were)."""
    for p, i in enumerate(ids):
        if not active[i]:
            lanes.stop(p)
    t0, t1 = epochs.start - 1, min(epochs.stop - 1, int(limits[ids[0]]))
    if not active[ids].any() or t1 <= t0:
        return
    ends = lanes.run(t0, t1)  # 0-based, per lane: epochs t0 .. end-1 had a finite train MSE
    for p, i in enumerate(ids):
        if not active[i]:
            continue
        end = int(ends[p])
        curves[:, t0:end, i] = lanes.curves[:, t0:end, p]
        trained[i] = end
        if end < t1:
            reason[i] = "diverged"
        if end < t1 or end >= limits[i]:
            active[i] = False


def train_population(
    specs: Sequence[NetSpec],
    X_train,
    Y_train,
    evals: Mapping[str, tuple] | None = None,
    epochs: int = 1500,
    callback: PopulationCallback | None = None,
    callback_epochs: Sequence[int] | None = None,
    device: str = "cpu",
    backend: str | None = None,
    threads: int | None = 1,
    workers: int = 1,
) -> list[PopulationResult]:
    """Train every network of `specs` together; returns one PopulationResult per spec, in order.

    X_train / Y_train: one (n, d) / (n, m) array for all networks, or a list with one per spec (networks may
    differ in inputs and outputs, e.g. regions and PCA variances). `evals` = {name: (X, Y)}, each shared or
    per spec like the training data; every name gets a curve. `epochs` is the default of specs whose
    `epochs` is None. `callback(epoch, train_mse, eval_mse)` sees the whole population after every epoch
    and returns the networks to stop (e.g. pruning); `callback_epochs` (e.g. every 250th) limits the calls to
    those epochs, which lets the buckets run the epochs between alone (faster). A network whose train MSE
    stops being finite is stopped with stop_reason "diverged" (ANNRegressor raises instead; a population
    goes on).

    device "cpu" (numpy, or torch with backend="torch") or "cuda"; `threads`: BLAS / torch threads during
    training (None leaves the current setting; 1 was fastest on the 2-core development machine); `workers`:
    threads that train different buckets side by side (2 on 2 cores: ~1.3x faster here; the results are
    the same for any number, as each bucket is computed alone)."""
    xp = _backend(device, backend)
    if not (isinstance(workers, (int, np.integer)) and workers >= 1):
        raise RetargetError("workers", f"must be an integer >= 1, got {workers!r}")
    if not (isinstance(epochs, (int, np.integer)) and epochs >= 1):
        raise RetargetError("model.epochs", f"must be an integer >= 1, got {epochs!r}")
    specs = [NetSpec(**{**spec.__dict__, "hidden": tuple(spec.hidden)}) for spec in specs]
    for spec in specs:
        _check_spec(spec, epochs, device)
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
    # Networks with the same input rows (one region and PCA variance, say) share layer 0's products.
    input_ids: dict[tuple, int] = {}
    inputs = [input_ids.setdefault((x.shape, x.tobytes()), len(input_ids)) for x, _ in data]
    limits = np.array([spec.epochs or epochs for spec in specs])
    E = int(limits.max()) if P else 0
    y_ndim = [np.ndim(y) for y in _per_spec(Y_train, P, "Y_train")]

    # Online networks: LANES at a time through one kernel (`OnlineLanes`), those that share their sample orders
    # (seed and rows), layer sizes but the inputs, activation and epoch limit; each lane is bit for bit the
    # network trained alone.
    lane_groups: dict[tuple, list[int]] = {}
    for i, spec in enumerate(specs):
        if spec.trainer == "online":
            n_eval = tuple(len(evals_data[name][i][0]) for name in names)
            key = (spec.seed, len(data[i][0]), n_eval, spec.hidden, data[i][1].shape[1], spec.activation, limits[i])
            lane_groups.setdefault(key, []).append(i)
    online: list[tuple[OnlineLanes, list[int]]] = []
    orders: dict[tuple[int, int], np.ndarray] = {}
    for (seed, rows, n_eval, *_), members in lane_groups.items():
        n = rows - sum(n_eval)
        if (seed, n) not in orders:
            orders[seed, n] = epoch_orders(seed, n, E)
        for a in range(0, len(members), LANES):
            ids = members[a : a + LANES]
            nets = []
            for i in ids:
                x, y = data[i]
                coefs, intercepts = init_weights(
                    [x.shape[1], *specs[i].hidden, y.shape[1]], specs[i].init, specs[i].seed
                )
                nets.append(dict(coefs=coefs, intercepts=intercepts, learning_rate=specs[i].learning_rate, X=x, Y=y))
            online.append((OnlineLanes(nets, specs[ids[0]].activation, orders[seed, n], n_eval, E), ids))
    is_online = {i for _, ids in online for i in ids}

    # Groups: what cannot be padded away; then buckets inside each group.
    groups: dict[tuple, list[int]] = {}
    for i, spec in enumerate(specs):
        if i in is_online:
            continue
        sizes = (len(train[i][0]), *(len(evals_data[n][i][0]) for n in names))
        groups.setdefault((len(spec.hidden), spec.activation, spec.optimizer, sizes), []).append(i)

    with xp.threads(threads):
        buckets = []
        for (_, _, _, sizes), ids in groups.items():
            layer_sizes = [[data[i][0].shape[1], *specs[i].hidden, data[i][1].shape[1]] for i in ids]
            for part in _plan_buckets(layer_sizes, [inputs[i] for i in ids], sum(sizes), sizes[0]):
                members, member_sizes = [ids[k] for k in part], [layer_sizes[k] for k in part]
                buckets.append(_Bucket(xp, members, specs, data, inputs, member_sizes, sizes[0], list(sizes[1:])))
        curves = np.full((1 + len(names), E, P), np.nan)  # [train, *evals] x epoch x network
        trained = np.zeros(P, dtype=int)  # epochs completed (with finite train MSE)
        reason = np.array(["epochs"] * P, dtype=object)
        active = np.ones(P, dtype=bool)
        # Between two epochs at which the callback is due (all epochs, or `callback_epochs`), networks do not
        # depend on each other, so each bucket runs that stretch of epochs alone and its arrays stay in the
        # CPU caches (cycling through every bucket each epoch made the search ~1.5x slower). At a due epoch the
        # callback sees the whole population.
        due: list[int] = []
        if callback is not None:
            due = list(range(1, E + 1)) if callback_epochs is None else sorted({int(e) for e in callback_epochs})
            due = [t for t in due if 1 <= t <= E]
        due_set = set(due)
        # Buckets and online networks are independent between two callback epochs: `workers` threads train
        # them side by side (numpy, BLAS and the online kernel release the GIL), dearest first so the stretch
        # ends evenly.
        jobs = [(bucket.cost, partial(_run_epochs, bucket)) for bucket in buckets]
        jobs += [(lanes.cost, partial(_run_lanes, lanes, ids)) for lanes, ids in online]
        order = [job for _, job in sorted(jobs, key=lambda job: -job[0])]
        # numpy's error state is per thread: the workers ignore overflow as xp.threads makes this thread do
        # (a saturating sigmoid overflows exp to inf and gives exactly 0; divergence is reported, not warned)
        quiet = partial(np.seterr, all="ignore")
        pool = ThreadPoolExecutor(workers, initializer=quiet) if workers > 1 and len(jobs) > 1 else None
        try:
            start = 0
            for end in sorted({*due, E}):
                stretch = range(start + 1, end + 1)
                args = (stretch, curves, trained, reason, active, limits)
                if pool is None:
                    for job in order:
                        job(*args)
                else:
                    for future in [pool.submit(job, *args) for job in order]:
                        future.result()
                if end in due_set and (trained == end).any():
                    now = trained == end  # the networks that trained this epoch
                    train_now = np.where(now, curves[0, end - 1], np.nan)
                    evals_now = {n: np.where(now, curves[1 + k, end - 1], np.nan) for k, n in enumerate(names)}
                    stop = callback(end, train_now, evals_now)
                    if stop is not None:
                        stop = now & np.asarray(stop, dtype=bool)
                        reason[stop] = "callback"
                        active &= ~stop
                        for bucket in buckets:
                            if not np.array_equal(bucket.active, active[bucket.ids]):
                                bucket.set_active(active[bucket.ids])
                start = end
                if not active.any():
                    break
        finally:
            if pool is not None:
                pool.shutdown()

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
        for lanes, ids in online:
            for p, i in enumerate(ids):
                coefs, intercepts = lanes.weights(p)
                results[i] = PopulationResult(
                    spec=specs[i],
                    coefs=coefs,
                    intercepts=intercepts,
                    train_curve=curves[0, : trained[i], i].copy(),
                    eval_curves={n: curves[1 + k, : trained[i], i].copy() for k, n in enumerate(names)},
                    stop_reason=str(reason[i]),
                    y_ndim=y_ndim[i],
                    pass_curve=lanes.pass_curve[: trained[i], p].copy(),
                )
    return results
