"""One bucket: P batch-trained networks of one depth, activation and optimiser, trained as one batched network.

A bucket is laid out rows first (see `Bucket`): networks that share an input matrix (the same region and PCA
variance) compute their first layer as ONE product X @ [W_1 | ... | W_q], and its gradient as one
X^T @ [delta_1 | ... | delta_q]; later layers are stacked products, zero-padded to the bucket's largest
sizes. Padded weights have learning rate 0, so every network computes exactly its own function and its own
weights get exactly their own gradients.

Each epoch (`Bucket.epoch`): one backward pass on the training rows (gradients by hand, `Bucket.gradients`),
the update (SGD, or Adam as torch.optim.Adam), then one forward pass on the training *and* evaluation rows at
once, which gives the train and eval MSE of the updated networks and the errors the next epoch
differentiates.
"""

from __future__ import annotations

import math

import numpy as np

from retarget_lab.models.ann import init_weights
from retarget_lab.models.population.plan import ELEMENTWISE_MACS

BETA1, BETA2, ADAM_EPS = 0.9, 0.999, 1e-8  # torch.optim.Adam's defaults, which ANNRegressor uses
# Bias into a hidden layer's constant unit: sigmoid(50) and tanh(50) are exactly 1.0, their derivatives 0.
CONSTANT_BIAS = 50.0


class Bucket:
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
        self.c = [d + 1 for d in dims[1:-1]] + [dims[-1]]

        # Runs [a, b) of networks with one input matrix, which gets a ones column (layer 0's bias input).
        self.runs, a = [], 0
        for b in range(1, P + 1):
            if b == P or inputs[ids[b]] != inputs[ids[a]]:
                self.runs.append((a, b, np.hstack([data[ids[a]][0], np.ones((R, 1))])))
                a = b
        self.m_out = np.array([s[-1] for s in sizes], dtype=float)  # real outputs, for the MSE
        blocks, owner, Y, scale = self._initial_weights(specs, data, R, K)
        self._buffers(blocks, owner, Y, scale, R, specs)
        self.forward()

    def _initial_weights(self, specs, data, R: int, K: int):
        """Every network's initial weights (`init_weights`) in the padded blocks (layer 0 per run, then the
        stacked later layers), which network each weight is of (-1: padding or a constant unit's), the targets
        (R, P, M) and each network's loss scale."""
        ids, sizes, P, c = self.ids, self.sizes, self.P, self.c
        n_train = self.n
        blocks = [np.zeros((x.shape[1], b - a, c[0])) for a, b, x in self.runs]  # layer 0, per run
        blocks += [np.zeros((P, ci, co)) for ci, co in zip(c[:-1], c[1:])]  # layers 1 .. K-1
        owner = [np.zeros(w.shape, dtype=int) - 1 for w in blocks]  # which network a weight is of; -1: none
        Y = np.zeros((R, P, c[-1]))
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
        return blocks, owner, Y, scale

    def _buffers(self, blocks, owner, Y, scale, R: int, specs) -> None:
        """The flat parameter vector and its views, the layer buffers, and the views the products read and write
        (made once: no copies per epoch)."""
        xp, P, c, n_train, ids = self.xp, self.P, self.c, self.n, self.ids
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
        bounds = np.cumsum([0, n_train, *self.n_eval])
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
