"""Constraints applied after any model (the `postprocess.*` config group): clip to [0, 1], or a temporal filter.

    none      the model's output as it is (the default; the paper applies nothing)
    clip      every weight clipped to [0, 1], the range a blendshape slider accepts
    savgol    a Savitzky-Golay filter (scipy.signal.savgol_filter: `window` frames, polynomial `order`), then clip
    one_euro  the one-euro filter (Casiez et al., CHI 2012: `min_cutoff` Hz, `beta`, `d_cutoff` Hz, at the
              take's frame rate), then clip

A temporal filter needs contiguous frames. `apply` filters each column group (a region's shapes, NaN in the same
frames) over each contiguous run of finite frames on its own, never across a NaN gap; a run shorter than the
Savitzky-Golay window gets the largest odd window it holds (> order), and a run of `order + 1` frames or fewer
is left as is. The one-euro filter is causal (it starts afresh at each run's first frame); Savitzky-Golay is
centred (scipy's `mode="interp"` at the ends). Both filters clip after filtering, as a retargeted take does.

How an experiment measures a labelled frame under a temporal filter (experiments/run.py): the model predicts
every frame of the take the labelled frame comes from, the filter runs over that take, and the labelled
frame's filtered value is what its MSE measures: the value `retarget-lab-retarget` would write for it.

Also here, the sparsity measure reported beside the weight MSE: `active_weights`, the mean number of weights per
frame whose magnitude exceeds ACTIVE_THRESHOLD (Racković et al. 2023 count non-zero weights; 0.01 is a
hundredth of a slider's range).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import savgol_filter

from retarget_lab.pipeline.params import POSTPROCESS

NAMES = tuple(POSTPROCESS)  # declared once, with their keys, in pipeline/params.py
TEMPORAL = ("savgol", "one_euro")
ACTIVE_THRESHOLD = 0.01  # a weight above this (in magnitude) counts as active


@dataclass(frozen=True)
class Postprocess:
    """One `postprocess.*` config: its name and parameters (conf/postprocess/<name>.yaml, checked by
    pipeline.params.postprocess_options)."""

    name: str = "none"
    params: Mapping = field(default_factory=dict)

    @classmethod
    def from_options(cls, options: Mapping | None) -> Postprocess:
        options = dict(options or {"name": "none"})
        return cls(options.pop("name", "none"), options)

    @property
    def temporal(self) -> bool:
        return self.name in TEMPORAL

    def as_dict(self) -> dict:
        return {"name": self.name, **dict(self.params)}

    def apply(
        self, weights: np.ndarray, rate: float, groups: Sequence[np.ndarray] | None = None, clip: bool = True
    ) -> np.ndarray:
        """The (T, B) weights of consecutive frames at `rate` Hz postprocessed; NaN stays NaN. `groups`: column
        index arrays whose columns are NaN in the same frames (default: every column on its own). clip=False:
        the filter only (`retarget-lab-retarget --no-clip`)."""
        if self.name == "none":
            return weights
        out = np.asarray(weights, dtype=float)
        if self.temporal:
            groups = [np.array([j]) for j in range(out.shape[1])] if groups is None else groups
            out = filter_runs(out, groups, lambda block: self._filter(block, rate))
        return np.clip(out, 0.0, 1.0) if clip else out

    def _filter(self, block: np.ndarray, rate: float) -> np.ndarray:
        p = self.params
        if self.name == "savgol":
            return savgol(block, int(p["window"]), int(p["order"]))
        return one_euro(block, rate, float(p["min_cutoff"]), float(p["beta"]), float(p["d_cutoff"]))


def filter_runs(weights: np.ndarray, groups: Sequence[np.ndarray], filt) -> np.ndarray:
    """`filt` applied to each contiguous run of finite frames of each column group on its own."""
    out = weights.copy()
    for cols in groups:
        cols = np.asarray(cols)
        block = weights[:, cols]
        valid = np.isfinite(block).all(axis=1)
        for start, stop in _runs(valid):
            out[start:stop, cols] = filt(block[start:stop])
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


def savgol(block: np.ndarray, window: int, order: int) -> np.ndarray:
    """scipy's Savitzky-Golay filter along the frames; a run shorter than `window` gets the largest odd window
    it holds, and one too short for a window > order is returned as it is."""
    n = len(block)
    w = min(window, n if n % 2 else n - 1)
    if w <= order:
        return block
    return savgol_filter(block, w, order, axis=0, mode="interp")


def _alpha(cutoff: np.ndarray | float, rate: float) -> np.ndarray | float:
    """The smoothing factor of an exponential filter with `cutoff` Hz at `rate` Hz (Casiez et al., eq. 2)."""
    tau = 1.0 / (2 * np.pi * cutoff)
    return 1.0 / (1.0 + tau * rate)


def one_euro(block: np.ndarray, rate: float, min_cutoff: float, beta: float, d_cutoff: float) -> np.ndarray:
    """The one-euro filter along the frames, every column at once: an exponential filter whose cutoff rises
    with the filtered speed (cutoff = min_cutoff + beta |dx/dt|), the speed itself filtered at d_cutoff."""
    x = np.asarray(block, dtype=float)
    out = np.empty_like(x)
    if not len(x):
        return out
    out[0] = prev = x[0]
    speed = np.zeros(x.shape[1:])
    a_d = _alpha(d_cutoff, rate)
    for t in range(1, len(x)):
        speed = a_d * (x[t] - prev) * rate + (1 - a_d) * speed
        a = _alpha(min_cutoff + beta * np.abs(speed), rate)
        prev = out[t] = a * x[t] + (1 - a) * prev
    return out


def active_weights(weights: np.ndarray, threshold: float = ACTIVE_THRESHOLD) -> float | None:
    """The mean number of weights per frame with |w| > threshold, over the frames with every weight finite."""
    w = np.asarray(weights, dtype=float)
    ok = np.isfinite(w).all(axis=1)
    return float(np.mean(np.sum(np.abs(w[ok]) > threshold, axis=1))) if ok.any() else None
