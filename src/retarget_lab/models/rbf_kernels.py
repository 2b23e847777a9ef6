"""The RBF kernels phi(r, eps) of `scipy.interpolate.Rbf`, shared by the RBF network and its batched grid search.

`models.rbfn` fits one network per shape value; `models.rbfn_batched` solves a whole shape grid at once. Both
evaluate these formulas, so they live here, below both (neither imports the other's internals).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.special import xlogy

from retarget_lab.errors import RetargetError

# phi(r, eps): scipy.interpolate.Rbf's formulas. Only the first three use the shape parameter eps.
KERNELS: dict[str, Callable[[np.ndarray, float], np.ndarray]] = {
    "multiquadric": lambda r, eps: np.sqrt((r / eps) ** 2 + 1),
    "inverse": lambda r, eps: 1.0 / np.sqrt((r / eps) ** 2 + 1),
    "gaussian": lambda r, eps: np.exp(-((r / eps) ** 2)),
    "linear": lambda r, eps: r,
    "cubic": lambda r, eps: r**3,
    "quintic": lambda r, eps: r**5,
    "thin_plate": lambda r, eps: xlogy(r**2, r),  # r^2 log r, and 0 at r = 0
}
SHAPED_KERNELS = ("multiquadric", "inverse", "gaussian")


def check_kernel(kernel: str) -> None:
    """A one-line `model.kernel` error unless `kernel` is one of KERNELS."""
    if kernel not in KERNELS:
        raise RetargetError("model.kernel", f"unknown kernel {kernel!r} (choose from {', '.join(KERNELS)})")
