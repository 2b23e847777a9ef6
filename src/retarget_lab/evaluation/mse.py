"""Mean squared error in weight units, per region and over the whole face, and the mean-predictor baseline."""

from __future__ import annotations

import numpy as np

from retarget_lab.pipeline.session import Layout


def region_mse(predicted: np.ndarray, truth: np.ndarray, layout: Layout) -> dict[str, float]:
    """MSE over frames and shapes: {"overall": ..., region: ...}. Frames with a NaN prediction are left out
    of the regions they affect (they were flagged upstream), so a missing marker never counts as an error of 0."""
    predicted = np.asarray(predicted, dtype=float)
    truth = np.asarray(truth, dtype=float)
    out = {"overall": _mse(predicted, truth)}
    for region in layout.regions:
        idx = layout.shape_index(layout.shapes_in(region))
        out[region] = _mse(predicted[:, idx], truth[:, idx])
    return out


def mean_baseline(train_weights: np.ndarray, n: int) -> np.ndarray:
    """The prediction of a model that learned nothing: the mean training pose, for every frame."""
    return np.repeat(np.asarray(train_weights, dtype=float).mean(axis=0, keepdims=True), n, axis=0)


def _mse(predicted: np.ndarray, truth: np.ndarray) -> float:
    rows = np.isfinite(predicted).all(axis=1)
    if not rows.any():
        return float("nan")
    return float(np.mean((predicted[rows] - truth[rows]) ** 2))
