"""The RBF kernels phi(r, eps) of `scipy.interpolate.Rbf`, shared by the RBF network and its batched grid search,
and those of `RBFInterpolator` (models.rbfi); the two tables are also the names `models.params` declares.

`models.rbfn` fits one network per shape value; `models.rbfn_batched` solves a whole shape grid at once. Both
evaluate these formulas, so they live here, below both (neither imports the other's internals).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.special import xlogy

from retarget_lab.checks import choice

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

# phi(r) of scipy's RBFInterpolator kernels (models.rbfi), r = eps * distance
RBFI_KERNELS = {
    "thin_plate_spline": lambda r: xlogy(r**2, r),
    "cubic": lambda r: r**3,
    "quintic": lambda r: -(r**5),
    "linear": lambda r: -r,
    "multiquadric": lambda r: -np.sqrt(r**2 + 1),
    "inverse_multiquadric": lambda r: 1 / np.sqrt(r**2 + 1),
    "inverse_quadratic": lambda r: 1 / (r**2 + 1),
    "gaussian": lambda r: np.exp(-(r**2)),
}


def check_kernel(kernel: str) -> None:
    """A one-line `model.kernel` error unless `kernel` is one of KERNELS."""
    choice(tuple(KERNELS), "kernel")("model.kernel", kernel)
