"""The capture step both virtual sessions share: markers in the head frame become a mocap take, then labels.

The embedded session (`retarget_lab.data.embedded`) and the rig session (`retarget_lab.data.rig_session`) make
their markers differently (a muscle model, a blendshape rig), then capture them the same way:
- rigid head motion (`head_path`): the head wanders about the stance of the take (its yaw), at a place in the
  capture volume; each session brings its own wander (slow sinusoids, low-passed noise) and rotation order;
- marker noise (`add_noise`): independent Gaussian noise on every coordinate;
- the artist's labels (`label_table`): labelling noise on the shapes in use, clipped to [0, 1];
- occlusion gaps (`occlude`): NaN runs in the takes, never near a labelled frame, always leaving
  `MIN_RIGID` rigid markers visible (stabilisation needs 3);
- the knobs of these steps, declared once (`knob`, `Knobs`: frozen dataclasses that check themselves; the shared
  rules `SEED`, `NON_NEGATIVE`, ...), one-line `data.<knob>` errors.

Every function draws from the caller's generator in a fixed order, so a session stays deterministic for its seed.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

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


# ------------------------------------------------------------------------------------------- knobs
def is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def is_num(v) -> bool:
    return (is_int(v) or isinstance(v, (float, np.floating))) and bool(np.isfinite(v))


@dataclass(frozen=True)
class Rule:
    """What a knob's value must be: `ok(value)`, else the one-line error `data.<knob>: <what>, got <value>`."""

    ok: Callable[[Any], bool]
    what: str


def knob(default: Any, rule: Rule | None = None, recorded: bool = True) -> Any:
    """A knob of a session generator, typed once: the field's annotation, its default and its rule.
    `recorded`: kept in the session's meta["knobs"] (and so in an exported session.yaml)."""
    return field(default=default, metadata={"rule": rule, "recorded": recorded})


class Knobs:
    """The base of a generator's knobs (a frozen dataclass of `knob` fields): every value checked on creation,
    in field order, so a wrong one never starts a generation."""

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type] - subclasses are dataclasses
            rule, value = f.metadata.get("rule"), getattr(self, f.name)
            if rule is not None and not rule.ok(value):
                raise RetargetError(f"data.{f.name}", f"{rule.what}, got {value!r}")

    def recorded(self) -> dict[str, Any]:
        """The knobs a session records in meta["knobs"], in field order."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.metadata.get("recorded", True)}  # type: ignore[arg-type]


def keyword_signature(function: Callable, knobs: type) -> inspect.Signature:
    """`function`'s signature with its `**knobs` spelled out as the knobs' fields (keyword-only, with their
    defaults): what `help()`, `inspect` and the app's unknown-key check (`data.sed`) read."""
    params = [p for p in inspect.signature(function).parameters.values() if p.kind != p.VAR_KEYWORD]
    named = [inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default) for f in fields(knobs)]
    return inspect.signature(function).replace(parameters=[*params, *named])


# The rules of the shared capture steps' knobs (each session checks its rate, with its own reason for the bounds)
SEED = Rule(lambda v: is_int(v) and v >= 0, "must be a non-negative integer")
MAX_GAP_FRAMES = Rule(lambda v: is_int(v) and v >= 1, "must be an integer >= 1")
NON_NEGATIVE = Rule(lambda v: is_num(v) and v >= 0, "must be a number >= 0")  # noise_mm, head_translation_mm, gap_rate
HEAD_DEGREES = Rule(lambda v: is_num(v) and 0 <= v <= 45, "must be a number of degrees in [0, 45]")
LABEL_NOISE = Rule(lambda v: is_num(v) and 0 <= v <= 0.5, "must be a number in [0, 0.5] (std of weight errors)")


def integer_at_least(low: int, why: str = "") -> Rule:
    return Rule(lambda v: is_int(v) and v >= low, f"must be an integer >= {low}{why}")


def frame_rate(why: str = "") -> Rule:
    return Rule(lambda v: is_num(v) and 24 <= v <= 2000, f"must be a frame rate in Hz in [24, 2000]{why}")
