"""PyBrain's per-sample backpropagation (`BackpropTrainer(learningrate, momentum=0., batchlearning=False)`),
compiled with numba: the `trainer="online"` of `ANNRegressor` and of `train_population`.

One epoch, as PyBrain's `BackpropTrainer.train()` does it:
1. the training samples in a fresh random order (`epoch_orders`: ours come from the network's seed; PyBrain
   uses Python's `random.shuffle`);
2. for each sample x, y in that order: the forward pass h_0 = x, h_k = g(h_k-1 @ W_k + b_k), a linear output
   o = h_K-1 @ W_K + b_K; the output error e = o - y; the back-propagation with the weights as they are
   (delta_K = e, delta_k = (delta_k+1 @ W_k+1^T) * g'(h_k)); then every weight moves at once by
   -lr * h_k-1^T delta_k (and every bias by -lr * delta_k): the gradient of 0.5 * sum(e^2), this one
   sample's loss. PyBrain writes the same step as params += lr * derivs with derivs the gradient of
   0.5 * sum((y - o)^2) taken with the opposite sign;
3. the error of the pass: PyBrain's `train()` returns sum over the samples of 0.5 * sum(e^2), divided by
   n * m, each sample's e measured *before its own update* (so during the pass, the weights changing as it
   goes). `pass_curve` here is that sum without the 0.5: the mean squared error seen during the pass, which is
   2x what PyBrain prints;
4. (ours, not PyBrain's) the MSE of the updated network on the training rows and on each eval set, from a
   forward pass after the epoch: the curves every trainer reports (`train_curve_`).

sigmoid(a) = 1 / (1 + exp(-a)) (PyBrain clips a to [-500, 500] first, which changes nothing below 1e-200),
sigmoid' = h (1 - h), tanh' = 1 - h^2, both from the layer's output h, as PyBrain does.

`train_online_kernel` trains one network, all its weights in one flat vector theta (`pack` / `unpack`):
`ANNRegressor` calls it. `train_lanes_kernel` trains LANES = 4 networks with the same sample orders and layer
sizes at once, one network per SIMD lane (`OnlineLanes`): `train_population` calls it. Each lane does exactly
the operations of `train_online_kernel`, in the same order, so a population's networks are bit-identical to
the same networks trained alone, for any number of worker threads (tests/unit/test_population.py). No fastmath:
only independent operations are put in one vector (the lanes, independent output units), never a sum
reordered, so the numbers do not depend on the arrays' alignment or on which lane a network is in. The lanes'
sigmoid computes exp with `_exp_fast`, glibc's own exp algorithm written out (the same bits as np.exp, checked
on the machine by `exact_exp()`; np.exp where that check fails), so that it vectorises too.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

ACTIVATION_CODES = {"sigmoid": 0, "tanh": 1}


def epoch_orders(seed: int, n: int, epochs: int) -> np.ndarray:
    """(epochs, n) int64: the order of the n training samples in every epoch, a fresh permutation each epoch
    from numpy's PCG64 seeded with `seed`. Row t depends only on (seed, n, t): a longer run, or one stopped
    early, sees the same orders in the epochs they share (the draws stream row by row)."""
    keys = np.random.default_rng(seed).random((epochs, n))
    return np.argsort(keys, axis=1, kind="stable")


def pack(coefs: Sequence[np.ndarray], intercepts: Sequence[np.ndarray]) -> np.ndarray:
    """One flat float64 vector: per layer, W ((fan_in, fan_out), row-major), then b."""
    return np.concatenate([a.ravel() for w, b in zip(coefs, intercepts, strict=True) for a in (w, b)]).astype(
        np.float64
    )


def unpack(theta: np.ndarray, sizes: Sequence[int]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The inverse of `pack` for layer sizes [n_in, *hidden, n_out] (copies)."""
    coefs, intercepts, o = [], [], 0
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        coefs.append(theta[o : o + fan_in * fan_out].reshape(fan_in, fan_out).copy())
        o += fan_in * fan_out
        intercepts.append(theta[o : o + fan_out].copy())
        o += fan_out
    return coefs, intercepts


@numba.njit(cache=True, nogil=True)
def _layer(theta, o, fan_in, fan_out, h_in, h_out):
    """h_out = h_in @ W + b, W at theta[o:], b after it: b first, then the inputs in order, each added to
    every output (the loop over outputs is independent per output, so it vectorises without reordering)."""
    b = o + fan_in * fan_out
    for j in range(fan_out):
        h_out[j] = theta[b + j]
    for i in range(fan_in):
        x = h_in[i]
        row = o + i * fan_out
        for j in range(fan_out):
            h_out[j] += x * theta[row + j]


@numba.njit(cache=True, nogil=True)
def _activate(h, width, act):
    if act == 0:
        for j in range(width):
            h[j] = 1.0 / (1.0 + np.exp(-h[j]))
    else:
        for j in range(width):
            h[j] = np.tanh(h[j])


@numba.njit(cache=True, nogil=True)
def _forward(theta, sizes, offsets, act, x, H):
    """Every layer's output for one input row x into H[k, :sizes[k]] (H[0] = x); the output layer is linear."""
    L = len(sizes) - 1
    for i in range(sizes[0]):
        H[0, i] = x[i]
    for k in range(L):
        _layer(theta, offsets[k], sizes[k], sizes[k + 1], H[k], H[k + 1])
        if k < L - 1:
            _activate(H[k + 1], sizes[k + 1], act)


@numba.njit(cache=True, nogil=True)
def _dot_row_step(theta, row, d, n, lr, x):
    """sum_j theta[row + j] * d[j] over the row's weights before they move, and their step
    theta -= lr * (x * d) in the same pass (each weight read once): the back-propagated sum of one unit and the
    update of its outgoing weights. The sum runs in four interleaved partial sums (a fixed order: the same bits
    every time, and four independent additions in flight instead of one chain)."""
    a0 = a1 = a2 = a3 = 0.0
    j = 0
    while j + 4 <= n:
        w0, w1, w2, w3 = theta[row + j], theta[row + j + 1], theta[row + j + 2], theta[row + j + 3]
        a0 += w0 * d[j]
        a1 += w1 * d[j + 1]
        a2 += w2 * d[j + 2]
        a3 += w3 * d[j + 3]
        theta[row + j] = w0 - lr * (x * d[j])
        theta[row + j + 1] = w1 - lr * (x * d[j + 1])
        theta[row + j + 2] = w2 - lr * (x * d[j + 2])
        theta[row + j + 3] = w3 - lr * (x * d[j + 3])
        j += 4
    while j < n:
        w = theta[row + j]
        a0 += w * d[j]
        theta[row + j] = w - lr * (x * d[j])
        j += 1
    return (a0 + a1) + (a2 + a3)


@numba.njit(cache=True, nogil=True)
def _split_mse(theta, sizes, offsets, act, XT, YT, bounds, A, curves, t):
    """The network on every row at once, rows innermost (long loops that vectorise): A[k] holds layer k's
    outputs transposed, (width, rows); curves[s, t] = the MSE on rows bounds[s]:bounds[s+1]."""
    L = len(sizes) - 1
    R = XT.shape[1]
    for k in range(L):
        o, fan_in, fan_out = offsets[k], sizes[k], sizes[k + 1]
        src = XT if k == 0 else A[k - 1]
        out = A[k]
        b = o + fan_in * fan_out
        for j in range(fan_out):
            bj = theta[b + j]
            for r in range(R):
                out[j, r] = bj
        for i in range(fan_in):
            row = o + i * fan_out
            for j in range(fan_out):
                w = theta[row + j]
                for r in range(R):
                    out[j, r] += src[i, r] * w
        if k < L - 1:
            for j in range(fan_out):
                if act == 0:
                    for r in range(R):
                        out[j, r] = 1.0 / (1.0 + np.exp(-out[j, r]))
                else:
                    for r in range(R):
                        out[j, r] = np.tanh(out[j, r])
    out = A[L - 1]
    m = sizes[L]
    for split in range(len(bounds) - 1):
        acc = 0.0
        for j in range(m):
            for r in range(bounds[split], bounds[split + 1]):
                e = out[j, r] - YT[j, r]
                acc += e * e
        curves[split, t] = acc / ((bounds[split + 1] - bounds[split]) * m)


@numba.njit(cache=True, nogil=True)
def train_online_kernel(theta, sizes, offsets, act, lr, X, Y, n_train, bounds, orders, t0, t1, curves, pass_curve):
    """Epochs t0 .. t1-1 (0-based rows of `orders`) of per-sample backprop on the first n_train rows of X, Y,
    updating theta in place. After each epoch t: curves[s, t] = the MSE on rows bounds[s]:bounds[s+1]
    (split 0: the training rows), pass_curve[t] = the squared error of the pass (see the module docstring),
    summed, divided by n_train * n_out. Returns the first epoch whose training MSE is not finite (then
    theta is that epoch's, the curves of that epoch are written), or t1 if there was none."""
    L = len(sizes) - 1
    m = sizes[L]
    width = 0
    for k in range(L + 1):
        width = max(width, sizes[k])
    H = np.zeros((L + 1, width))  # layer outputs for one sample
    D = np.zeros((L + 1, width))  # dLoss / d(layer input) for one sample: delta_k
    XT, YT = np.ascontiguousarray(X.T), np.ascontiguousarray(Y.T)
    A = np.zeros((L, width, X.shape[0]))  # every row's layer outputs, transposed, for the curves
    for t in range(t0, t1):
        sse = 0.0
        for s in range(n_train):
            r = orders[t, s]
            _forward(theta, sizes, offsets, act, X[r], H)
            for j in range(m):
                e = H[L, j] - Y[r, j]
                D[L, j] = e
                sse += e * e
            # Top down: layer k's weights give delta_k-1 (read before they move), then take their step
            # W -= lr * h_k-1^T delta_k, b -= lr * delta_k. Layer k-1's weights are still this sample's old ones.
            for k in range(L - 1, -1, -1):
                o, fan_in, fan_out = offsets[k], sizes[k], sizes[k + 1]
                d = D[k + 1]
                for i in range(fan_in):
                    row = o + i * fan_out
                    x = H[k, i]
                    if k > 0:
                        acc = _dot_row_step(theta, row, d, fan_out, lr, x)
                        D[k, i] = acc * (x * (1.0 - x) if act == 0 else 1.0 - x * x)
                    else:
                        for j in range(fan_out):
                            theta[row + j] -= lr * (x * d[j])
                b = o + fan_in * fan_out
                for j in range(fan_out):
                    theta[b + j] -= lr * d[j]
        pass_curve[t] = sse / (n_train * m)
        _split_mse(theta, sizes, offsets, act, XT, YT, bounds, A, curves, t)  # the updated network: the curves
        if not np.isfinite(curves[0, t]):
            return t
    return t1


# ------------------------------------------------------------------------------------------ exp, as glibc does it
# numba's np.exp is a call to the C library's exp for one number at a time: with the division after it, the
# lanes' sigmoid was about half of the lanes kernel's time (docs/ann_training.md, "Speed").
# `glibc_exp` is glibc's own algorithm (sysdeps/ieee754/dbl-64/e_exp.c, 2.28 and later: exp(x) = 2^(k/128) *
# exp(r) from a 128-entry table and a degree-5 polynomial), written out with the very fused multiply-adds of the
# x86-64 build glibc picks on a CPU with FMA (__exp_fma, read from its disassembly), so it gives the same bits
# as np.exp for every x in its fast range 2^-54 <= |x| < 512; other x (0, tiny, huge, inf, nan) go to np.exp
# itself. Inlined, the loop over a layer's units vectorises. `exact_exp()` checks it against np.exp on this
# machine once (a C library that computes exp otherwise, or a CPU without FMA, fails the check) and the
# kernels then use np.exp as before.
def _glibc_exp_table() -> np.ndarray:
    """__exp_data.tab: for k < 128, 2^(k/128) ~= H * (1 + T) with H = 2^(k/128) rounded, T = (2^(k/128) - H) / H
    rounded; tab[2k] = the bits of T, tab[2k+1] = the bits of H - (k << 45) (as glibc stores them)."""
    from decimal import Decimal, localcontext

    tab = np.zeros(256, dtype=np.int64)
    with localcontext() as ctx:
        ctx.prec = 60
        ln2 = Decimal(2).ln()
        for k in range(128):
            v = (ln2 * k / 128).exp()
            h = float(v)
            tab[2 * k] = np.float64((v - Decimal(h)) / Decimal(h)).view(np.int64)
            tab[2 * k + 1] = np.float64(h).view(np.int64) - (k << 45)
    return tab


_EXP_TAB = _glibc_exp_table()
_INV_LN2_N = float.fromhex("0x1.71547652b82fep+7")  # 128 / ln 2
_NEG_LN2_HI_N = float.fromhex("-0x1.62e42fefa0000p-8")  # -ln 2 / 128, high and low parts
_NEG_LN2_LO_N = float.fromhex("-0x1.cf79abc9e3b3ap-47")
_SHIFT = float.fromhex("0x1.8p52")
_C2, _C3 = float.fromhex("0x1.ffffffffffdbdp-2"), float.fromhex("0x1.555555555543cp-3")
_C4, _C5 = float.fromhex("0x1.55555cf172b91p-5"), float.fromhex("0x1.1111167a4d017p-7")


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c rounded once (LLVM's fma: one vfmadd instruction on a CPU with FMA)."""

    def codegen(context, builder, signature, args):
        f64 = ir.DoubleType()
        fma = builder.module.declare_intrinsic("llvm.fma", [f64], ir.FunctionType(f64, [f64, f64, f64]))
        return builder.call(fma, args)

    return types.float64(types.float64, types.float64, types.float64), codegen


@intrinsic
def _bits(typingctx, x):
    """The float64's bits as an int64."""

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _double(typingctx, u):
    """The int64's bits as a float64."""

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


@numba.njit(cache=True, nogil=True, inline="always")
def _exp_fast(x):
    """glibc's exp(x) for 2^-54 <= |x| < 512, operation for operation (see above)."""
    kd = _fma(x, _INV_LN2_N, _SHIFT)  # k = round(x * 128 / ln 2) in the low bits of kd
    ki = _bits(kd)
    kd = kd - _SHIFT
    r = _fma(kd, _NEG_LN2_LO_N, _fma(kd, _NEG_LN2_HI_N, x))  # x - k ln2 / 128, |r| <= ln2 / 256
    idx = 2 * (ki & 127)
    tail = _double(_EXP_TAB[idx])
    scale = _double(_EXP_TAB[idx + 1] + (ki << 45))  # 2^(k/128) ~= scale * (1 + tail)
    r2 = r * r
    tmp = _fma(r2 * r2, _fma(r, _C5, _C4), _fma(_fma(r, _C3, _C2), r2, r + tail))
    return _fma(scale, tmp, scale)


@numba.njit(cache=True, nogil=True, inline="always")
def _exp_fast_range(x):
    """2^-54 <= |x| < 512 (glibc's test on the exponent bits): x's exp is `_exp_fast`'s."""
    return ((_bits(x) >> 52) & 0x7FF) - 0x3C9 < 0x3F and ((_bits(x) >> 52) & 0x7FF) >= 0x3C9


@numba.njit(cache=True, nogil=True)
def glibc_exp(x: np.ndarray) -> np.ndarray:
    """exp of every element: `_exp_fast` where it applies, np.exp elsewhere."""
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = _exp_fast(x[i]) if _exp_fast_range(x[i]) else np.exp(x[i])
    return out


@numba.njit(cache=True, nogil=True)
def _numba_exp(x: np.ndarray) -> np.ndarray:
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = np.exp(x[i])
    return out


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _sigmoid_fast(h, n):
    """h[:n] = 1 / (1 + _exp_fast(-h[:n])), every -h known to be in _exp_fast's range (or exactly 0)."""
    q = 0
    while q + 4 <= n:  # four at a time, written out: LLVM's SLP vectoriser puts them in one vector
        e0, e1, e2, e3 = _exp_fast(-h[q]), _exp_fast(-h[q + 1]), _exp_fast(-h[q + 2]), _exp_fast(-h[q + 3])
        h[q], h[q + 1], h[q + 2], h[q + 3] = 1.0 / (1.0 + e0), 1.0 / (1.0 + e1), 1.0 / (1.0 + e2), 1.0 / (1.0 + e3)
        q += 4
    while q < n:
        h[q] = 1.0 / (1.0 + _exp_fast(-h[q]))
        q += 1


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _sigmoid_glibc(h, n):
    """h[:n] = 1 / (1 + exp(-h[:n])) with `_exp_fast` when every -h is in its range (one vectorised loop),
    else one element at a time, np.exp for those outside."""
    fast = True
    for q in range(n):
        fast &= _exp_fast_range(-h[q])
    if fast:
        _sigmoid_fast(h, n)
    else:
        for q in range(n):
            x = -h[q]
            h[q] = 1.0 / (1.0 + (_exp_fast(x) if _exp_fast_range(x) else np.exp(x)))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def sigmoid_glibc_flat(h):
    """`_sigmoid_glibc` over a whole flat array, with 0 allowed on the fast path: the buckets' padded hidden
    units are exactly 0, and _exp_fast(+-0) is exactly 1, np.exp's value (their sigmoid is 0.5 either way)."""
    n, fast = h.size, True
    for q in range(n):
        fast &= _exp_fast_range(-h[q]) | (h[q] == 0.0)
    if not fast:
        _sigmoid_glibc(h, n)  # element by element where some -h is outside the range
        return
    _sigmoid_fast(h, n)


_EXACT_EXP: bool | None = None


def exact_exp() -> bool:
    """Whether `glibc_exp` gives np.exp's bits (numba's np.exp: the C library's exp) on this machine: checked
    once, on 2^18 numbers spread over the fast range on a log scale, both signs, and on every power of two
    and its neighbours there (where the table index and the range test change)."""
    global _EXACT_EXP
    if _EXACT_EXP is None:
        x = exp_test_points()
        _EXACT_EXP = bool(np.array_equal(glibc_exp(x).view(np.int64), _numba_exp(x).view(np.int64)))
    return _EXACT_EXP


def exp_test_points() -> np.ndarray:
    """The numbers `exact_exp` checks `glibc_exp` on (also `population.backend`'s check against numpy's exp)."""
    rng = np.random.default_rng(0)
    mags = np.exp2(rng.uniform(-54, 9, 1 << 18))
    edges = np.exp2(np.arange(-56, 11, dtype=np.float64))
    edges = np.concatenate([edges, np.nextafter(edges, 0), np.nextafter(edges, np.inf)])
    x = np.concatenate([mags, edges, rng.uniform(-40, 40, 1 << 16), [0.0, -0.0, 512.0, -745.2, 709.8]])
    return np.concatenate([x, -x])


# ------------------------------------------------------------------------------------------ four networks at once
LANES = 4  # networks stepped together: one AVX2 vector of float64 per weight (a constant: the lane loops unroll)


@numba.njit(cache=True, nogil=True)
def _lanes_layer(theta, o, fan_in, fan_out, h_in, h_out):
    """`_layer` for LANES networks at once: h_out[j, p] = b[j, p], then += h_in[i, p] * W[i, j, p] for the
    inputs in order: per lane the very operations of `_layer`, in its order. (Every lane is written out, its
    loads before its stores: the arrays may alias as far as the compiler knows, so this is what lets it put
    the four lanes in one vector.)"""
    b = o + fan_in * fan_out
    for j in range(fan_out):
        h_out[j, 0], h_out[j, 1], h_out[j, 2], h_out[j, 3] = (
            theta[b + j, 0],
            theta[b + j, 1],
            theta[b + j, 2],
            theta[b + j, 3],
        )
    for i in range(fan_in):
        row = o + i * fan_out
        x0, x1, x2, x3 = h_in[i, 0], h_in[i, 1], h_in[i, 2], h_in[i, 3]
        for j in range(fan_out):
            w0, w1, w2, w3 = theta[row + j, 0], theta[row + j, 1], theta[row + j, 2], theta[row + j, 3]
            a0, a1, a2, a3 = h_out[j, 0], h_out[j, 1], h_out[j, 2], h_out[j, 3]
            h_out[j, 0], h_out[j, 1], h_out[j, 2], h_out[j, 3] = a0 + x0 * w0, a1 + x1 * w1, a2 + x2 * w2, a3 + x3 * w3


@numba.njit(cache=True, nogil=True)
def _lanes_activate(h, width, act):
    """h[:width] = g(h[:width]) in every lane; act 2 is the sigmoid with `glibc_exp` (the same bits as act 0)."""
    if act == 0:
        for j in range(width):
            for p in range(LANES):
                h[j, p] = 1.0 / (1.0 + np.exp(-h[j, p]))
    elif act == 2:
        _sigmoid_glibc(h.reshape(h.size), width * LANES)
    else:
        for j in range(width):
            for p in range(LANES):
                h[j, p] = np.tanh(h[j, p])


@numba.njit(cache=True, nogil=True)
def _lanes_step(theta, row, d, lr, x, j):
    """theta[row + j, p] -= lr[p] * (x[p] * d[j, p]) for every lane, and returns the old weights."""
    w0, w1, w2, w3 = theta[row + j, 0], theta[row + j, 1], theta[row + j, 2], theta[row + j, 3]
    d0, d1, d2, d3 = d[j, 0], d[j, 1], d[j, 2], d[j, 3]
    theta[row + j, 0], theta[row + j, 1], theta[row + j, 2], theta[row + j, 3] = (
        w0 - lr[0] * (x[0] * d0),
        w1 - lr[1] * (x[1] * d1),
        w2 - lr[2] * (x[2] * d2),
        w3 - lr[3] * (x[3] * d3),
    )
    return w0 * d0, w1 * d1, w2 * d2, w3 * d3


@numba.njit(cache=True, nogil=True)
def _lanes_dot_row_step(theta, row, d, n, lr, x, out):
    """`_dot_row_step` per lane (the same four partial sums, the same order): out[p] = the sum, and the step."""
    a00 = a01 = a02 = a03 = a10 = a11 = a12 = a13 = a20 = a21 = a22 = a23 = a30 = a31 = a32 = a33 = 0.0
    j = 0
    while j + 4 <= n:
        p0, p1, p2, p3 = _lanes_step(theta, row, d, lr, x, j)
        a00, a01, a02, a03 = a00 + p0, a01 + p1, a02 + p2, a03 + p3
        p0, p1, p2, p3 = _lanes_step(theta, row, d, lr, x, j + 1)
        a10, a11, a12, a13 = a10 + p0, a11 + p1, a12 + p2, a13 + p3
        p0, p1, p2, p3 = _lanes_step(theta, row, d, lr, x, j + 2)
        a20, a21, a22, a23 = a20 + p0, a21 + p1, a22 + p2, a23 + p3
        p0, p1, p2, p3 = _lanes_step(theta, row, d, lr, x, j + 3)
        a30, a31, a32, a33 = a30 + p0, a31 + p1, a32 + p2, a33 + p3
        j += 4
    while j < n:
        p0, p1, p2, p3 = _lanes_step(theta, row, d, lr, x, j)
        a00, a01, a02, a03 = a00 + p0, a01 + p1, a02 + p2, a03 + p3
        j += 1
    out[0], out[1], out[2], out[3] = (
        (a00 + a10) + (a20 + a30),
        (a01 + a11) + (a21 + a31),
        (a02 + a12) + (a22 + a32),
        (a03 + a13) + (a23 + a33),
    )


@numba.njit(cache=True, nogil=True)
def _lanes_split_mse(theta, sizes, offsets, act, XT, YT, bounds, A, curves, t):
    """`_split_mse` per lane: XT (inputs, rows, LANES), A[k] (width, rows, LANES); curves[s, t, p]."""
    L = len(sizes) - 1
    R = XT.shape[1]
    for k in range(L):
        o, fan_in, fan_out = offsets[k], sizes[k], sizes[k + 1]
        src = XT if k == 0 else A[k - 1]
        out = A[k]
        b = o + fan_in * fan_out
        for j in range(fan_out):
            b0, b1, b2, b3 = theta[b + j, 0], theta[b + j, 1], theta[b + j, 2], theta[b + j, 3]
            for r in range(R):
                out[j, r, 0], out[j, r, 1], out[j, r, 2], out[j, r, 3] = b0, b1, b2, b3
        for i in range(fan_in):
            row = o + i * fan_out
            for j in range(fan_out):
                w0, w1, w2, w3 = theta[row + j, 0], theta[row + j, 1], theta[row + j, 2], theta[row + j, 3]
                for r in range(R):
                    s0, s1, s2, s3 = src[i, r, 0], src[i, r, 1], src[i, r, 2], src[i, r, 3]
                    a0, a1, a2, a3 = out[j, r, 0], out[j, r, 1], out[j, r, 2], out[j, r, 3]
                    out[j, r, 0], out[j, r, 1], out[j, r, 2], out[j, r, 3] = (
                        a0 + s0 * w0,
                        a1 + s1 * w1,
                        a2 + s2 * w2,
                        a3 + s3 * w3,
                    )
        if k < L - 1:
            for j in range(fan_out):
                _lanes_activate(out[j], R, act)
    out = A[L - 1]
    m = sizes[L]
    for split in range(len(bounds) - 1):
        e0 = e1 = e2 = e3 = 0.0
        for j in range(m):
            for r in range(bounds[split], bounds[split + 1]):
                d0, d1, d2, d3 = (
                    out[j, r, 0] - YT[j, r, 0],
                    out[j, r, 1] - YT[j, r, 1],
                    out[j, r, 2] - YT[j, r, 2],
                    out[j, r, 3] - YT[j, r, 3],
                )
                e0, e1, e2, e3 = e0 + d0 * d0, e1 + d1 * d1, e2 + d2 * d2, e3 + d3 * d3
        n = (bounds[split + 1] - bounds[split]) * m
        curves[split, t, 0], curves[split, t, 1], curves[split, t, 2], curves[split, t, 3] = (
            e0 / n,
            e1 / n,
            e2 / n,
            e3 / n,
        )


@numba.njit(cache=True, nogil=True)
def train_lanes_kernel(
    theta, sizes, offsets, act, lr, X, Y, n_train, bounds, orders, t0, t1, curves, pass_curve, alive, ends, frozen
):
    """`train_online_kernel` for LANES networks with the same layer sizes (inputs zero-padded at the end:
    a padded input is 0 with weights 0, which adds +0 to each sum after the real terms, and stays 0) and the
    same sample orders, lane p in the last axis of theta (params, LANES), X (rows, inputs, LANES),
    Y (rows, outputs, LANES), curves (splits, epochs, LANES), pass_curve (epochs, LANES). Each lane computes
    exactly what `train_online_kernel` computes for its network alone (each lane's loads before its stores,
    in one vector: `_compiled` turns LLVM's SLP vectoriser on). Lanes with alive[p] set: at the first epoch t
    whose training MSE is not finite, alive[p] = 0, ends[p] = t and frozen[:, p] = theta[:, p] as of that
    epoch (the other lanes go on; a dead lane is still computed, and ignored). Returns the lanes alive."""
    L = len(sizes) - 1
    m = sizes[L]
    width = 0
    for k in range(L + 1):
        width = max(width, sizes[k])
    H = np.zeros((L + 1, width, LANES))
    D = np.zeros((L + 1, width, LANES))
    XT = np.ascontiguousarray(X.transpose(1, 0, 2))
    YT = np.ascontiguousarray(Y.transpose(1, 0, 2))
    A = np.zeros((L, width, X.shape[0], LANES))
    dot = np.zeros(LANES)
    sse = np.zeros(LANES)
    n_alive = 0
    for p in range(LANES):
        n_alive += alive[p]
    for t in range(t0, t1):
        if n_alive == 0:
            break
        sse[:] = 0.0
        for s in range(n_train):
            r = orders[t, s]
            for i in range(sizes[0]):
                for p in range(LANES):
                    H[0, i, p] = X[r, i, p]
            for k in range(L):
                _lanes_layer(theta, offsets[k], sizes[k], sizes[k + 1], H[k], H[k + 1])
                if k < L - 1:
                    _lanes_activate(H[k + 1], sizes[k + 1], act)
            for j in range(m):
                for p in range(LANES):
                    e = H[L, j, p] - Y[r, j, p]
                    D[L, j, p] = e
                    sse[p] += e * e
            for k in range(L - 1, -1, -1):
                o, fan_in, fan_out = offsets[k], sizes[k], sizes[k + 1]
                d = D[k + 1]
                for i in range(fan_in):
                    row = o + i * fan_out
                    x = H[k, i]
                    if k > 0:
                        _lanes_dot_row_step(theta, row, d, fan_out, lr, x, dot)
                        for p in range(LANES):
                            xp = x[p]
                            D[k, i, p] = dot[p] * (xp * (1.0 - xp) if act != 1 else 1.0 - xp * xp)  # act 0, 2: sigmoid
                    else:
                        for j in range(fan_out):
                            _lanes_step(theta, row, d, lr, x, j)
                b = o + fan_in * fan_out
                for j in range(fan_out):
                    for p in range(LANES):
                        theta[b + j, p] -= lr[p] * d[j, p]
        for p in range(LANES):
            pass_curve[t, p] = sse[p] / (n_train * m)
        _lanes_split_mse(theta, sizes, offsets, act, XT, YT, bounds, A, curves, t)
        for p in range(LANES):
            if alive[p] and not np.isfinite(curves[0, t, p]):
                alive[p] = 0
                n_alive -= 1
                ends[p] = t
                frozen[:, p] = theta[:, p]
    return n_alive


_COMPILE_LOCK = threading.Lock()


def _compiled(kernel, args: tuple):
    """The kernel compiled for these argument types with LLVM's SLP vectoriser on: numba leaves it off
    (NUMBA_SLP_VECTORIZE=0), which leaves the fixed groups of independent operations here scalar (the four
    partial sums of `_dot_row_step`, ...); with it the epoch is ~1.5x faster. SLP vectorisation only packs
    operations that are already independent into one vector instruction (without fastmath LLVM reorders no
    floating-point sum), so the numbers are the same bits. The flag is read when numba builds its
    optimisation passes, so it is set only while this compiles (or loads from numba's cache, which is
    keyed by the source, not the flag), under a lock: other numba code is compiled as numba compiles it."""
    sig = tuple(numba.typeof(a) for a in args)
    if sig not in kernel.overloads:
        with _COMPILE_LOCK:
            if sig not in kernel.overloads:
                slp = numba.config.SLP_VECTORIZE
                numba.config.SLP_VECTORIZE = 1
                try:
                    kernel.compile(sig)
                finally:
                    numba.config.SLP_VECTORIZE = slp
    return kernel


class OnlineNet:
    """One network's state for `train_online_kernel`: its flat weights, its rows (training rows first, then
    each eval set's), its per-epoch sample orders and its curves, trained a stretch of epochs at a time."""

    def __init__(
        self,
        coefs: Sequence[np.ndarray],
        intercepts: Sequence[np.ndarray],
        activation: str,
        learning_rate: float,
        seed: int,
        X: np.ndarray,
        Y: np.ndarray,
        n_eval: Sequence[int],
        epochs: int,
        orders: np.ndarray | None = None,
    ) -> None:
        """X, Y: every row (the n training rows, then each eval set's n_eval rows); `orders` (epochs, n) may
        be shared between networks with the same seed and n (it is only read)."""
        self.sizes = np.array([coefs[0].shape[0], *(w.shape[1] for w in coefs)], dtype=np.int64)
        self.offsets = np.cumsum([0, *(w.size + b.size for w, b in zip(coefs, intercepts))])[:-1].astype(np.int64)
        self.theta = pack(coefs, intercepts)
        self.act, self.lr = ACTIVATION_CODES[activation], float(learning_rate)
        self.X, self.Y = np.ascontiguousarray(X, dtype=np.float64), np.ascontiguousarray(Y, dtype=np.float64)
        self.n = len(X) - int(sum(n_eval))
        self.bounds = np.cumsum([0, self.n, *n_eval]).astype(np.int64)
        self.orders = epoch_orders(seed, self.n, epochs) if orders is None else orders
        self.curves = np.full((len(self.bounds) - 1, epochs), np.nan)
        self.pass_curve = np.full(epochs, np.nan)
        # ~multiply-adds per epoch, for scheduling the dearest networks first
        macs = int(np.dot(self.sizes[:-1], self.sizes[1:]))
        self.cost = macs * (3 * self.n + len(X))

    def run(self, t0: int, t1: int) -> int:
        """Train epochs t0 .. t1-1 (0-based); returns the first diverged epoch, or t1."""
        args = (
            self.theta, self.sizes, self.offsets, self.act, self.lr, self.X, self.Y, self.n, self.bounds,
            self.orders, t0, t1, self.curves, self.pass_curve,
        )  # fmt: skip
        return _compiled(train_online_kernel, args)(*args)

    def weights(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        return unpack(self.theta, self.sizes)


class OnlineLanes:
    """Up to LANES online networks stepped together by `train_lanes_kernel`: the same hidden and output
    sizes, activation, seed (sample orders), rows and epochs; inputs may differ in number (zero-padded to
    the largest). Lane p is bit for bit the `OnlineNet` of the same network. Unused lanes are zeros, dead."""

    def __init__(self, nets: Sequence[dict], activation: str, orders: np.ndarray, n_eval: Sequence[int], epochs: int):
        """nets: per network coefs, intercepts, learning_rate, X, Y (every row: training rows first)."""
        if not 1 <= len(nets) <= LANES:
            raise ValueError(f"1 to {LANES} networks per OnlineLanes, got {len(nets)}")
        self.k = len(nets)
        self.d = [net["coefs"][0].shape[0] for net in nets]
        rows = len(nets[0]["X"])
        sizes = [max(self.d), *(w.shape[1] for w in nets[0]["coefs"])]
        self.sizes = np.array(sizes, dtype=np.int64)
        self.offsets = np.cumsum([0, *(a * b + b for a, b in zip(sizes[:-1], sizes[1:]))])[:-1].astype(np.int64)
        n_params = sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:]))
        self.theta = np.zeros((n_params, LANES))
        self.X, self.Y = np.zeros((rows, sizes[0], LANES)), np.zeros((rows, sizes[-1], LANES))
        self.lr = np.zeros(LANES)
        for p, net in enumerate(nets):
            coefs = [np.vstack([net["coefs"][0], np.zeros((sizes[0] - self.d[p], sizes[1]))]), *net["coefs"][1:]]
            self.theta[:, p] = pack(coefs, net["intercepts"])
            self.X[:, : self.d[p], p], self.Y[:, :, p] = net["X"], net["Y"]
            self.lr[p] = float(net["learning_rate"])
        self.act = ACTIVATION_CODES[activation]
        if self.act == 0 and exact_exp():
            self.act = 2  # the sigmoid with `glibc_exp`: the same bits, vectorised
        self.n = rows - int(sum(n_eval))
        self.bounds = np.cumsum([0, self.n, *n_eval]).astype(np.int64)
        self.orders = orders
        self.curves = np.full((len(self.bounds) - 1, epochs, LANES), np.nan)
        self.pass_curve = np.full((epochs, LANES), np.nan)
        self.alive = np.zeros(LANES, dtype=np.int64)
        self.alive[: self.k] = 1
        self.ends = np.full(LANES, -1, dtype=np.int64)  # per lane: the epoch it diverged at, -1: none
        self.frozen = self.theta.copy()  # a dead lane's weights, as they were when it stopped
        macs = int(np.dot(self.sizes[:-1], self.sizes[1:]))
        self.cost = macs * (3 * self.n + rows) * 2  # ~multiply-adds per epoch (4 lanes cost ~2 networks)

    def stop(self, p: int) -> None:
        """Lane p trains no more: its weights stay as they are now."""
        if self.alive[p]:
            self.alive[p] = 0
            self.frozen[:, p] = self.theta[:, p]

    def run(self, t0: int, t1: int) -> np.ndarray:
        """Train epochs t0 .. t1-1 (0-based); returns, per lane, the first diverged epoch or t1."""
        args = (
            self.theta, self.sizes, self.offsets, self.act, self.lr, self.X, self.Y, self.n, self.bounds,
            self.orders, t0, t1, self.curves, self.pass_curve, self.alive, self.ends, self.frozen,
        )  # fmt: skip
        _compiled(train_lanes_kernel, args)(*args)
        return np.where(self.ends >= t0, self.ends, t1)

    def weights(self, p: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
        coefs, intercepts = unpack(self.theta[:, p] if self.alive[p] else self.frozen[:, p], self.sizes)
        coefs[0] = coefs[0][: self.d[p]].copy()
        return coefs, intercepts
