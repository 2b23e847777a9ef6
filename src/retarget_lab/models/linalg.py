"""Linear solves whose verdicts do not depend on the machine: "singular" decided by an estimated condition
number, and BLAS pinned to one thread where the project promises the same bits for any thread count.

Why a condition number and not a zero pivot: in floating point a numerically singular matrix almost never
produces an exactly zero pivot, and whether it does depends on the CPU's BLAS kernels (an RBF system with a
condition number of ~1e31 factorised with one zero pivot on an Intel machine and none on an AMD one, where it
was then "solved" with a training error of 6.6). LAPACK's `dgecon` estimates the reciprocal 1-norm condition
number rcond = 1 / (|A|_1 |A^-1|_1) from the LU factors in O(N^2); the relative error of a backward-stable
solve is bounded by about eps / rcond (eps = 2.2e-16). Below `RCOND_MIN` = 1e-12 that bound is 2e-4 or more:
the system is not the exact interpolant the tool promises, so it is refused (a single fit) or scored
unusable (a grid value). The verdict moves only for a matrix within a factor of a few of the threshold,
whatever the CPU; the paper's shape grids on both shipped sessions stay above 1e-9 (docs/reliability.md).

Why one BLAS thread: OpenBLAS splits a product or a factorisation differently for another thread count, so
the last bits of a sum change with OPENBLAS_NUM_THREADS. The RBF systems are small (tens to hundreds of
poses), so one thread costs nothing measurable and makes the bits a function of the inputs and the BLAS build
alone.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
from scipy.linalg import lapack
from threadpoolctl import ThreadpoolController

RCOND_MIN = 1e-12  # below it a solve may have lost all but ~4 of float64's 16 digits: not "exact"

_controller: ThreadpoolController | None = None
_lock = threading.Lock()
_depth = 0
_limit = None


@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with every loaded BLAS (OpenBLAS, MKL, BLIS) limited to one thread; nested and
    concurrent uses share one limit, restored when the last one leaves."""
    global _controller, _depth, _limit
    with _lock:
        if _depth == 0:
            if _controller is None:
                _controller = ThreadpoolController()
            _limit = _controller.limit(limits=1, user_api="blas")
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                _limit.restore_original_limits()
                _limit = None


def rcond(A: np.ndarray) -> np.ndarray | float:
    """LAPACK's estimate of the reciprocal 1-norm condition number of each square matrix in A ((N, N) or a
    stack (..., N, N)): 1 for the identity, 0 for an exactly singular or non-finite matrix."""
    A = np.asarray(A, dtype=np.float64)
    stack = A.reshape(-1, *A.shape[-2:])
    out = np.empty(len(stack))
    with one_blas_thread():
        for g, M in enumerate(stack):
            out[g] = _rcond_one(M)
    return float(out[0]) if A.ndim == 2 else out.reshape(A.shape[:-2])


def _rcond_one(M: np.ndarray) -> float:
    if not np.all(np.isfinite(M)):
        return 0.0
    lu, _, info = lapack.dgetrf(M)
    return 0.0 if info != 0 else lu_rcond(lu, M)  # info > 0: an exactly zero pivot


def lu_rcond(lu: np.ndarray, A: np.ndarray) -> float:
    """rcond of A from its LU factors (`scipy.linalg.lu_factor`'s first output): no second factorisation."""
    if not (np.all(np.isfinite(lu)) and np.all(np.diag(lu) != 0)):
        return 0.0
    value, info = lapack.dgecon(lu, float(np.abs(A).sum(axis=0).max()), norm="1")
    return float(value) if info == 0 and np.isfinite(value) else 0.0


def is_well_conditioned(A: np.ndarray) -> np.ndarray | bool:
    """rcond(A) >= RCOND_MIN, per matrix of a stack."""
    return rcond(A) >= RCOND_MIN
