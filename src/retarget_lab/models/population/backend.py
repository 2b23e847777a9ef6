"""The array backends a population trains on: numpy on the CPU, torch on the CPU or CUDA, one interface.

A bucket (`bucket.Bucket`) only calls what a backend offers: `asarray` / `numpy` to move arrays in and out,
`matmul(a, b, out)` into strided views, in-place activations and their derivatives (`act`, `act_grad`),
`sqrt`, and `threads(n)` around the training (BLAS / torch threads, numpy's error state, torch's no_grad).

Why numpy on the CPU: on these tiny stacked matrices, numpy's `matmul` (OpenBLAS) ran 3-4x faster than
torch's `bmm` (MKL) on the development machine, and `scipy.special.expit` / `np.tanh` several times faster
than torch's. The same code runs on torch tensors for `device="cuda"` (`backend="torch"` also runs it on the
CPU, which is how the tests check that path).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from retarget_lab.errors import RetargetError
from retarget_lab.models.online import exact_exp, exp_test_points, glibc_exp, sigmoid_glibc_flat


def _sigmoid_(a: np.ndarray) -> np.ndarray:
    """1 / (1 + exp(-a)) in place (3x faster than scipy's expit here): exactly 0 at -inf, 1 at +inf."""
    np.negative(a, out=a)
    np.exp(a, out=a)
    a += 1.0
    return np.divide(1.0, a, out=a)  # np.reciprocal is 2x slower (not vectorised for float64)


def _sigmoid_glibc_(a: np.ndarray) -> np.ndarray:
    """`_sigmoid_` with `online.glibc_exp` in one compiled, vectorised loop: the same operations (negate, exp,
    + 1, 1 / x), so the same bits wherever `numpy_exp_is_glibc()` (numpy's float64 exp is then the C library's,
    one number at a time, and this loop ~2x faster over a bucket's arrays); any other layout than C-contiguous
    (no bucket array has one) goes to `_sigmoid_`."""
    if not a.flags.c_contiguous:  # reshape would copy, and the result would not reach `a`
        return _sigmoid_(a)
    sigmoid_glibc_flat(a.reshape(-1))
    return a


_NUMPY_EXP_IS_GLIBC: bool | None = None


def numpy_exp_is_glibc() -> bool:
    """Whether np.exp gives `glibc_exp`'s bits here, checked once on `exp_test_points()` (where `exact_exp()`
    holds too: the lanes kernels' own check). numpy uses its own vectorised float64 exp on AVX-512 CPUs, whose
    last bits may differ: there the buckets keep np.exp, which is fast on such CPUs anyway."""
    global _NUMPY_EXP_IS_GLIBC
    if _NUMPY_EXP_IS_GLIBC is None:
        x = exp_test_points()
        with np.errstate(over="ignore"):
            same = np.array_equal(glibc_exp(x).view(np.int64), np.exp(x).view(np.int64))
        _NUMPY_EXP_IS_GLIBC = bool(same and exact_exp())
    return _NUMPY_EXP_IS_GLIBC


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


class NumpyBackend:
    name = "numpy"
    act_grad = {"sigmoid": _sigmoid_grad_, "tanh": _tanh_grad_}

    def __init__(self) -> None:
        # The sigmoid's exp was about a third of a bucket epoch on an AVX2 CPU (numpy's scalar exp there).
        self.act = {"sigmoid": _sigmoid_glibc_ if numpy_exp_is_glibc() else _sigmoid_, "tanh": _tanh_}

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


class TorchBackend:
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


def array_backend(device: str, backend: str | None) -> NumpyBackend | TorchBackend:
    """The arrays a population trains on: numpy on the CPU, torch for backend="torch" or device="cuda"."""
    if device != "cpu" and not str(device).startswith("cuda"):
        raise RetargetError("model.device", f"must be 'cpu' or 'cuda', got {device!r}")
    if device != "cpu" and not torch.cuda.is_available():
        raise RetargetError("model.device", "CUDA is not available")
    if backend not in (None, "numpy", "torch"):
        raise RetargetError("backend", f"must be 'numpy' or 'torch', got {backend!r}")
    if device != "cpu" and backend == "numpy":
        raise RetargetError("backend", "numpy runs on the CPU only; use backend='torch' with device='cuda'")
    if backend == "torch" or device != "cpu":
        return TorchBackend(device)
    return NumpyBackend()
