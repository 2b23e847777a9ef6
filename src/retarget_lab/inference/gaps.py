"""Occlusion gaps: fill short interior gaps of each marker's trajectory, leave everything else missing.

Optical capture loses a marker for a few frames when a lip or an eyelid hides it. Before stabilisation, every
run of missing frames of one marker that is

- interior (the marker is visible in the frame before and the frame after the run), and
- at most `max_gap` frames long (default 0.1 s: 12 frames at 120 Hz),

is filled from that marker's visible samples. Longer gaps, and gaps at the start or end of a take (nothing to
interpolate towards), stay NaN: the retargeter then flags the frames and outputs NaN for the regions that need
the marker, instead of inventing a pose.

Methods:
- "cubic" (default): a not-a-knot cubic spline (scipy `CubicSpline`) through all visible samples of the
  marker, evaluated in the gaps. This is the "spline fill" of mocap tools: smooth across the gap, and local in
  practice (a sample's influence on the spline decays by a factor of about 3.7 per sample of distance).
  A marker with fewer than 4 visible samples falls back to "linear".
- "linear": straight lines between the samples either side of each gap (`np.interp`).

A sample counts as missing when any of its three coordinates is NaN (readers make all three NaN).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from retarget_lab.errors import RetargetError

DEFAULT_MAX_GAP_S = 0.1
METHODS = ("cubic", "linear")


def max_gap_frames(seconds: float, rate: float) -> int:
    """The longest gap, in whole frames, that `seconds` covers at `rate` Hz (0.1 s at 120 Hz -> 12)."""
    if not (np.isfinite(seconds) and seconds >= 0):
        raise RetargetError("max_gap", f"must be a non-negative number of seconds, got {seconds}")
    return int(np.floor(seconds * rate + 1e-9))  # 0.1 * 120 is 11.999... in floating point


def fill_gaps(positions: np.ndarray, max_gap: int = 12, method: str = "cubic") -> tuple[np.ndarray, np.ndarray]:
    """Fill interior gaps of at most `max_gap` frames per marker.

    positions: (T, M, 3), NaN where a marker is occluded. Returns (filled (T, M, 3), filled_mask (T, M) bool:
    the samples that were filled). The input is not modified; max_gap 0 fills nothing.
    """
    if method not in METHODS:
        raise RetargetError("fill_method", f"unknown method {method!r} (choose from {', '.join(METHODS)})")
    if int(max_gap) != max_gap or max_gap < 0:
        raise RetargetError("max_gap", f"must be a whole number of frames >= 0, got {max_gap}")
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise RetargetError("positions", f"expected shape (frames, markers, 3), got {positions.shape}")
    missing = ~np.isfinite(positions).all(axis=2)  # (T, M)
    fill = fillable_gaps(missing, int(max_gap))
    filled = positions.copy()
    frames = np.arange(len(positions))
    for m in np.flatnonzero(fill.any(axis=0)):
        seen = ~missing[:, m]
        t, x = frames[seen], positions[seen, m]
        want = frames[fill[:, m]]
        if method == "cubic" and len(t) >= 4:
            filled[want, m] = CubicSpline(t, x, axis=0)(want)
        else:
            filled[want, m] = np.stack([np.interp(want, t, x[:, k]) for k in range(3)], axis=1)
    return filled, fill


def fillable_gaps(missing: np.ndarray, max_gap: int) -> np.ndarray:
    """(T, M) bool: the missing samples in interior runs of at most `max_gap` frames (whole-array run search)."""
    T, M = missing.shape
    padded = np.zeros((T + 2, M), dtype=np.int8)
    padded[1:-1] = missing
    step = np.diff(padded, axis=0)  # (T + 1, M): +1 where a run starts, -1 one past where it ends
    marker, starts = np.nonzero(step.T == 1)  # sorted by (marker, time), as the ends: runs pair up in order
    ends = np.nonzero(step.T == -1)[1]
    keep = (starts > 0) & (ends < T) & (ends - starts <= max_gap)
    marks = np.zeros((T + 1, M), dtype=np.int32)
    np.add.at(marks, (starts[keep], marker[keep]), 1)
    np.add.at(marks, (ends[keep], marker[keep]), -1)
    return np.cumsum(marks, axis=0)[:T] > 0
