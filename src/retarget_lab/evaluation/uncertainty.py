"""How far a number from few frames or few seeds can be trusted: per-frame errors, bootstrap intervals over
frames (or blocks of neighbouring frames), and a median with its range over replicates.

The paper selects and compares on 9 labelled test frames. A mean over 9 frames moves a lot when one frame is
swapped for another, so every MSE a report shows should carry the interval of that mean over resampled frames,
and every claim number the spread over seeds. Neighbouring frames of one take (the rig session's 80 test frames
in 3 blocks) make alike errors, so they are resampled together: the interval is of the model's expected MSE on
new frames like these, not of these frames' noise (docs/reliability.md#intervals). These three functions are the
one place that computes them.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from retarget_lab.pipeline.session import Layout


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


# How neighbouring labelled frames are told apart from independent ones (docs/reliability.md#intervals):
RUN_GAP = 2.0  # a gap over RUN_GAP x its take's median gap between labelled frames ends a run of neighbours
MIN_PAIRS = 10  # neighbour pairs needed to estimate the autocorrelation; with fewer, frames count as independent
ACF_BAND = 2.0  # a lag's autocorrelation is "gone" below ACF_BAND / sqrt(its pairs) (the white-noise band)


class Interval(tuple):
    """A bootstrap interval: unpacks as (lo, hi); `.unit` says in words what was resampled (printed beside it),
    `.short` the same for a table cell ("9 frames", "6 blocks", "9 frames, no keys"), `.n_segments` how many
    units were resampled and `.block` the block length in labelled frames (1: single frames)."""

    def __new__(cls, lo: float, hi: float, unit: str, n_segments: int, block: int, keyed: bool = True):
        self = super().__new__(cls, (float(lo), float(hi)))
        self.unit, self.n_segments, self.block = unit, n_segments, block
        self.short = f"{n_segments} blocks" if block > 1 else f"{n_segments} frames" + ("" if keyed else ", no keys")
        return self


def bootstrap_interval(
    per_frame: np.ndarray,
    takes: np.ndarray | list | None = None,
    frames: np.ndarray | list | None = None,
    *,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> Interval:
    """Expanded percentile bootstrap interval of the mean of `per_frame` (NaN frames left out) that resamples
    the unit the frames are independent in: the a/2 and 1 - a/2 quantiles of `n_boot` resampled means, where
    a/2 = Phi(-sqrt(n / (n-1)) * t_{(1-level)/2, n-1}) (`expanded_alpha`) and n is the number of resampled
    units (frames, or segments in a block bootstrap). Why not the plain (1-level)/2 quantiles: over few units
    the bootstrap's spread of the mean is too small by sqrt((n-1)/n) and its percentiles by the normal's
    quantile where a t's belongs, so a percentile interval of a mean of 9 skewed errors covers well under
    `level` (the upper region's 0.80 for 95 %, tests/unit/test_interval_coverage.py); expanding both
    corrections into the quantile's level fixes that (Hesterberg 2015, "What teachers should know about the
    bootstrap", The American Statistician 69(4)). For 95 %: n = 9 takes the 0.0072 and 0.9928 quantiles,
    n = 27 the 0.018 and 0.982; at n = 3 a/2 is 7e-8 and at n = 2 1e-72, so the interval is (all
    but) the smallest and largest of the resampled means.

    With each frame's take and frame number (`takes`, `frames`), neighbouring labelled frames of a take whose
    errors are correlated are resampled together (a block bootstrap): a take's labelled frames, in frame order,
    fall into runs (a gap over RUN_GAP x the take's median gap starts a new run); the block length b is the first
    lag, counted in labelled frames within runs, whose autocorrelation of the error falls inside the white-noise
    band ACF_BAND / sqrt(pairs); each run is cut into ceil(len / b) consecutive segments, and the segments are
    resampled with replacement (the mean is their frames' total over their count). b = 1, or too few neighbour
    pairs to estimate it (MIN_PAIRS), resamples single frames. Without keys (a run stored before they were),
    frames are resampled one by one as if independent, and `.unit` says so. No finite frame, or a single segment
    of a block bootstrap, gives NaN; a single frame gives its own value as both ends (a = 0, the limit n -> 1).

    The estimand: the model's expected MSE on new frames like these (docs/reliability.md#intervals)."""
    values = np.asarray(per_frame, dtype=float)
    finite = np.isfinite(values)
    if takes is None or frames is None:
        segments, block, n_takes = [np.array([i]) for i in np.flatnonzero(finite)], 1, None
    else:
        segments, block, n_takes = _segments(values, np.asarray(takes, dtype=object), np.asarray(frames), finite)
    unit, keyed = _unit(len(segments), block, n_takes), n_takes is not None
    if len(segments) == 0 or (len(segments) == 1 and block > 1):
        return Interval(np.nan, np.nan, unit, len(segments), block, keyed)
    sums = np.array([values[s].sum() for s in segments])
    counts = np.array([len(s) for s in segments], dtype=float)
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, len(segments), size=(n_boot, len(segments)))
    means = values[finite][pick].mean(axis=1) if block == 1 else sums[pick].sum(axis=1) / counts[pick].sum(axis=1)
    half = expanded_alpha(len(segments), level) / 2
    lo, hi = np.quantile(means, [half, 1 - half])
    return Interval(lo, hi, unit, len(segments), block, keyed)


def expanded_alpha(n: int, level: float = 0.95) -> float:
    """The a whose a/2 and 1 - a/2 bootstrap quantiles make Hesterberg's expanded percentile interval at `level`
    over n resampled units: 2 Phi(-sqrt(n / (n-1)) * t_{(1-level)/2, n-1}); 0 for n < 2 (the limit as the t's
    degrees of freedom go to 0: the extremes of the resampled means)."""
    if n < 2:
        return 0.0
    return float(2 * stats.norm.cdf(np.sqrt(n / (n - 1)) * stats.t.ppf((1 - level) / 2, n - 1)))


def _segments(values: np.ndarray, takes: np.ndarray, frames: np.ndarray, finite: np.ndarray):
    """(segments: index arrays into `values`, block length, number of takes) of the finite frames."""
    if not len(values) == len(takes) == len(frames):
        raise ValueError(f"per_frame, takes and frames differ in length: {len(values)}, {len(takes)}, {len(frames)}")
    runs = []
    for take in dict.fromkeys(takes[finite]):
        idx = np.flatnonzero(finite & (takes == take))
        idx = idx[np.argsort(frames[idx], kind="stable")]
        gaps = np.diff(frames[idx])
        breaks = np.flatnonzero(gaps > RUN_GAP * np.median(gaps)) + 1 if len(gaps) else []
        runs += np.split(idx, breaks)
    n_takes = len(dict.fromkeys(takes[finite]))
    block = block_length(values, runs)
    if block == 1:  # single frames, in their given order (the frames' own bootstrap, draw for draw)
        return [np.array([i]) for i in np.flatnonzero(finite)], 1, n_takes
    return [s for run in runs for s in np.array_split(run, -(-len(run) // block))], block, n_takes


def block_length(values: np.ndarray, runs: list[np.ndarray]) -> int:
    """The first lag k (in labelled frames, within runs) at which the error's autocorrelation, pooled over the
    runs about the overall mean, is inside the white-noise band ACF_BAND / sqrt(pairs at lag k); 1 when there
    are fewer than MIN_PAIRS neighbour pairs; the longest run's length when it never gets there."""
    if not runs:
        return 1
    x = np.concatenate(runs)
    mean, var = values[x].mean(), values[x].var()
    longest = max(len(r) for r in runs)
    if var == 0:
        return 1
    for k in range(1, longest):
        pairs = [(values[r[:-k]] - mean) * (values[r[k:]] - mean) for r in runs if len(r) > k]
        n_pairs = sum(len(p) for p in pairs)
        if n_pairs < MIN_PAIRS:
            return 1 if k == 1 else longest
        if np.concatenate(pairs).mean() / var < ACF_BAND / np.sqrt(n_pairs):
            return k
    return max(longest, 1)


def _unit(n_segments: int, block: int, n_takes: int | None) -> str:
    """What an interval resampled, as the user reads it beside the interval."""
    if n_takes is None:
        return f"bootstrap over {n_segments} frames, as if independent: no take/frame keys stored"
    takes = f"{n_takes} take" + ("s" if n_takes != 1 else "")
    if block == 1:
        return f"bootstrap over {n_segments} independent frames of {takes}"
    return f"block bootstrap over {n_segments} segments of {takes}, blocks of {block} neighbouring frames"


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
