"""The capture step both virtual sessions share: markers in the head frame become a mocap take, then labels.

The embedded session (`retarget_lab.data.embedded`) and the rig session (`retarget_lab.data.rig_session`) make
their markers differently (a muscle model, a blendshape rig), then capture them the same way:
- rigid head motion (`head_path`): the head wanders about the stance of the take (its yaw), at a place in the
  capture volume; each session brings its own wander (slow sinusoids, low-passed noise) and rotation order;
- marker noise (`add_noise`): independent Gaussian noise on every coordinate;
- the artist's labels (`label_table`): labelling noise on the shapes in use, clipped to [0, 1];
- occlusion gaps (`occlude`): NaN runs in the takes, never near a labelled frame, always leaving
  `MIN_RIGID` rigid markers visible (stabilisation needs 3);
- the knob checks of these steps (`check_capture_knobs`), one-line `data.<knob>` errors.

Every function draws from the caller's generator in a fixed order, so a session stays deterministic for its seed.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pandas as pd

from retarget_lab.errors import RetargetError

STANCE_DEG = 15.0  # each take faces its own way: a yaw uniform in +- this
MIN_RIGID = 3  # rigid markers a gap must leave visible: the stabilisation's least


# ------------------------------------------------------------------------------------------- head motion
def head_path(
    rng: np.random.Generator, wander: Callable[[float], np.ndarray], degrees: float, mm: float
) -> tuple[np.ndarray, float, np.ndarray]:
    """(angles (T, 3) yaw, pitch, roll in degrees, the take's stance yaw in degrees, translations (T, 3) in mm).

    wander(amplitude) -> (T, 3): the session's smooth motion peaking at about `amplitude`, drawn once for the
    angles and once for the translation. The head stands at a place in the capture volume: x and z within
    300 mm of its centre, 1.6 m (+- 50 mm) above the floor."""
    angles = wander(degrees)
    stance = rng.uniform(-STANCE_DEG, STANCE_DEG)
    where = np.array([rng.uniform(-300, 300), 1600 + rng.uniform(-50, 50), rng.uniform(-300, 300)])
    return angles, stance, where + wander(mm)


def add_noise(rng: np.random.Generator, markers: np.ndarray, noise_mm: float) -> np.ndarray:
    """The markers with independent Gaussian noise of std `noise_mm` on every coordinate."""
    return markers + rng.normal(0.0, noise_mm, markers.shape)


# ------------------------------------------------------------------------------------------- labels
def label_table(
    rng: np.random.Generator,
    rows: list[tuple[str, int, str]],
    weights: np.ndarray,
    shape_names: list[str],
    label_noise: float,
) -> pd.DataFrame:
    """The labels: one row per (take, frame, split) of `rows` with its weights (n, S), plus the artist's error
    (std `label_noise`) on the shapes in use (weight > 0), clipped to [0, 1]."""
    weights = np.clip(weights + label_noise * rng.standard_normal(weights.shape) * (weights > 0), 0.0, 1.0)
    labels = pd.DataFrame(weights, columns=shape_names)
    labels.insert(0, "split", [r[2] for r in rows])
    labels.insert(0, "frame", [int(r[1]) for r in rows])
    labels.insert(0, "take", [r[0] for r in rows])
    return labels


def labelled_frames(labels: pd.DataFrame) -> dict[str, list[int]]:
    """take -> its labelled frames (the frames a gap must keep away from)."""
    keep: dict[str, list[int]] = {}
    for take, frame in zip(labels["take"], labels["frame"], strict=True):
        keep.setdefault(take, []).append(int(frame))
    return keep


# ------------------------------------------------------------------------------------------- gaps
def occlude(
    rng: np.random.Generator,
    takes: dict[str, np.ndarray],
    keep: dict[str, list[int]],
    rigid: list[int],
    gap_rate: float,
    rate: float,
    max_len: int,
) -> None:
    """Punch NaN runs into the takes in place: Poisson(gap_rate * seconds of capture) tries, each a random
    marker of a take drawn by length, 3..max_len frames long; a try is dropped where it would come within 3
    frames of a `keep` frame or leave fewer than MIN_RIGID of the `rigid` markers visible."""
    names = list(takes)
    lengths = np.array([len(takes[k]) for k in names], dtype=float)
    n_gaps = int(rng.poisson(gap_rate * lengths.sum() / rate))
    for _ in range(n_gaps):
        take = names[rng.choice(len(names), p=lengths / lengths.sum())]
        arr = takes[take]
        m, length = int(rng.integers(arr.shape[1])), int(rng.integers(min(3, max_len), max_len + 1))
        start = int(rng.integers(0, max(1, len(arr) - length)))
        span = slice(start, start + length)
        if any(start - 3 <= f < start + length + 3 for f in keep.get(take, ())):
            continue
        if m in rigid and (len(rigid) - np.isnan(arr[span][:, rigid, 0]).sum(1) - 1).min() < MIN_RIGID:
            continue
        arr[span, m] = np.nan


# ------------------------------------------------------------------------------------------- knob checks
def need(knobs: dict, name: str, ok: bool, what: str) -> None:
    """Raise `data.<name>: <what>, got <value>` unless ok."""
    if not ok:
        raise RetargetError(f"data.{name}", f"{what}, got {knobs[name]!r}")


def is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def is_num(v) -> bool:
    return (is_int(v) or isinstance(v, (float, np.floating))) and bool(np.isfinite(v))


def check_capture_knobs(knobs: dict) -> None:
    """The knobs of the shared capture steps: seed, max_gap_frames, noise_mm, head_translation_mm, gap_rate,
    head_rotation_deg, label_noise (each session checks its rate, with its own reason for the bounds)."""
    need(knobs, "seed", is_int(knobs["seed"]) and knobs["seed"] >= 0, "must be a non-negative integer")
    max_gap = knobs["max_gap_frames"]
    need(knobs, "max_gap_frames", is_int(max_gap) and max_gap >= 1, "must be an integer >= 1")
    for name in ("noise_mm", "head_translation_mm", "gap_rate"):
        need(knobs, name, is_num(knobs[name]) and knobs[name] >= 0, "must be a number >= 0")
    degrees = knobs["head_rotation_deg"]
    need(knobs, "head_rotation_deg", is_num(degrees) and 0 <= degrees <= 45, "must be a number of degrees in [0, 45]")
    noise = knobs["label_noise"]
    need(
        knobs, "label_noise", is_num(noise) and 0 <= noise <= 0.5, "must be a number in [0, 0.5] (std of weight errors)"
    )
