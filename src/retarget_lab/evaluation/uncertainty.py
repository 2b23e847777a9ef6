"""How far a number from few frames or few seeds can be trusted: per-frame errors, bootstrap intervals over
frames, and a median with its range over replicates.

The paper selects and compares on 9 labelled test frames. A mean over 9 frames moves a lot when one frame is
swapped for another, so every MSE a report shows should carry the interval of that mean over resampled frames,
and every claim number the spread over seeds. These three functions are the one place that computes them.
"""

from __future__ import annotations

import numpy as np

from retarget_lab.data.session import Layout


def frame_errors(predicted: np.ndarray, truth: np.ndarray, layout: Layout) -> dict[str, np.ndarray]:
    """Squared error per frame, averaged over the shapes of each region: {"overall": (n,), region: (n,)}.
    The mean of a region's array over its finite frames is `evaluate.region_mse` for that region; a frame with
    a NaN prediction is NaN here, so a resample never counts it as an error of 0."""
    predicted = np.asarray(predicted, dtype=float)
    truth = np.asarray(truth, dtype=float)
    out = {"overall": _per_frame(predicted, truth)}
    for region in layout.regions:
        idx = layout.shape_index(layout.shapes_in(region))
        out[region] = _per_frame(predicted[:, idx], truth[:, idx])
    return out


def bootstrap_interval(
    per_frame: np.ndarray, *, n_boot: int = 2000, level: float = 0.95, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of `per_frame` (NaN frames left out): resample the frames
    with replacement `n_boot` times and take the (1-level)/2 and (1+level)/2 quantiles of the resampled means.
    One frame gives a zero-width interval, which is why reports also print n."""
    values = np.asarray(per_frame, dtype=float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, values.size, size=(n_boot, values.size))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def median_range(values: np.ndarray) -> tuple[float, float, float]:
    """(median, min, max) over replicates such as seeds, NaN left out: the form every claim number takes."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan"), float("nan")
    return float(np.median(v)), float(v.min()), float(v.max())


def _per_frame(predicted: np.ndarray, truth: np.ndarray) -> np.ndarray:
    err = np.mean((predicted - truth) ** 2, axis=1)
    err[~np.isfinite(predicted).all(axis=1)] = np.nan
    return err
