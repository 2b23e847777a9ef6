"""Is a take's marker data something the model can be trusted on? Checks before a take is retargeted.

A model fitted on a few dozen training poses extrapolates wildly from an input unlike any of them: a marker at
1e30, or at (0, 0, 0) (how many exporters write a lost marker), or a take in centimetres for a model in
millimetres, gives confident weights pinned at 0 or 1. So every frame is compared with what the training
frames make plausible, from statistics the Retargeter keeps (`fit_plausibility`, saved with the model):

- `marker_mean_` (M, 3): each marker's mean stabilised training position, and `marker_spread_` (M,): the
  farthest any training frame took it from there (the range of motion the model has seen).
- A marker sample exactly at (0, 0, 0) is missing (the lost-marker convention of many exporters).
- Units: the median over frames of the rigid markers' mean pairwise distance, over the same in
  `marker_mean_`. Outside [1/UNITS_RATIO, UNITS_RATIO] the take is refused with one line: it is in other
  units than declared (x10 for cm, x25.4 for inches) or not this marker set.
- A stabilised marker sample is implausible when it lies more than
  `threshold * (marker_spread_ + FLOOR * face radius)` from its training mean (the floor keeps a marker that
  barely moves in training, e.g. on the nose, from tripping on noise). Implausible samples become missing
  and are then gap-filled like any occlusion, or flagged (`implausible_<region>`).
- Labels: a marker implausible in more than LABEL_FRACTION of the frames it is visible in (at least
  MIN_FRAMES) means swapped or wrong labels: the take is refused with one line naming the markers.

The default threshold (DEFAULT_THRESHOLD) never trips on the embedded clips or the rig session
(tests/unit/test_plausibility.py; the largest ratios measured are in docs/reliability.md).
"""

from __future__ import annotations

import warnings

import numpy as np

from retarget_lab.errors import RetargetError

DEFAULT_THRESHOLD = 3.0
FLOOR = 0.05  # of the face radius (the median distance of a marker's mean from the markers' centroid)
UNITS_RATIO = 1.5
LABEL_FRACTION = 0.5
MIN_FRAMES = 10
FAR = 20.0  # face radii: a sample this far from the frame's markers is junk even before stabilisation
TRAIN_LIMIT = 2.0  # face radii: a stabilised training sample this far from the marker's median is no pose


def fit_plausibility(aligned: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(marker_mean_, marker_spread_) of stabilised training frames (n, M, 3); a NaN sample (a rigid marker the
    frame's fit left out) is not counted; every marker must have one."""
    mean = np.nanmean(aligned, axis=0)
    spread = np.nanmax(np.linalg.norm(aligned - mean, axis=-1), axis=0)
    return mean, spread


def sample_problems(frames: np.ndarray, marker_names, mean: np.ndarray | None = None) -> list[str | None]:
    """Per frame (n, M, 3), why its marker data cannot be trusted as a pose, or None: a marker exactly at the
    origin (how exporters write a lost marker) or farther than FAR face radii from the frame's other markers.
    The face radius is the frames' own (their median over markers and frames) unless `mean` gives the model's.
    Labelled frames of every split go through it, the training frames first: a training pose with such a
    marker would be fitted and would widen the saved plausibility range until the check meant nothing."""
    frames = np.asarray(frames, dtype=float)
    zero = zero_samples(frames)
    if mean is None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmedian(frames, axis=0)
    far = far_samples(frames, mean) & ~zero
    out: list[str | None] = []
    for z, f in zip(zero, far):
        if z.any():
            out.append(f"{marker_names[int(np.argmax(z))]} at the origin")
        elif f.any():
            out.append(f"{marker_names[int(np.argmax(f))]} far from the other markers")
        else:
            out.append(None)
    return out


def displaced_samples(aligned: np.ndarray) -> np.ndarray:
    """(n, M) bool: stabilised training samples more than TRAIN_LIMIT face radii from the marker's median over
    the frames: farther than any expression moves a marker (the largest seen is 0.73 radii on the embedded
    session, 0.60 on the rig), so a ghost, a marker of another object or a swapped label, not a pose."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        median = np.nanmedian(aligned, axis=0)
    with np.errstate(invalid="ignore"):
        return np.linalg.norm(aligned - median, axis=-1) > TRAIN_LIMIT * face_radius(median)


def face_radius(mean: np.ndarray) -> float:
    return float(np.nanmedian(np.linalg.norm(mean - np.nanmean(mean, axis=0), axis=-1)))


def zero_samples(frames: np.ndarray) -> np.ndarray:
    """(T, M) bool: samples written as exactly (0, 0, 0)."""
    return (frames == 0).all(axis=-1)


def far_samples(frames: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """(T, M) bool: samples farther than FAR face radii from the median of the frame's visible markers (1e30,
    a marker of another object); found before stabilisation, which such a sample would wreck."""
    with warnings.catch_warnings():  # a fully occluded frame: its centre is NaN, and so are its distances
        warnings.simplefilter("ignore", RuntimeWarning)
        centre = np.nanmedian(frames, axis=1, keepdims=True) if frames.size else frames
    with np.errstate(invalid="ignore", over="ignore"):
        dist = np.linalg.norm(frames - centre, axis=-1)
        return dist > FAR * face_radius(mean)


def check_units(frames: np.ndarray, mean: np.ndarray, rigid_index: np.ndarray, name: str, units: str) -> None:
    """Refuse a take whose size is not the model's: the rigid markers' median spacing over the model's."""
    idx = rigid_index if len(rigid_index) >= 2 else np.arange(mean.shape[0])
    ref = _mean_spacing(mean[idx][None])[0]
    rigid = frames[:, idx]
    complete = np.isfinite(rigid).all(axis=(1, 2))
    if not complete.any() or not ref > 0:
        return
    ratio = float(np.median(_mean_spacing(rigid[complete]))) / ref
    if not 1 / UNITS_RATIO <= ratio <= UNITS_RATIO:
        raise RetargetError(
            name,
            f"the rigid markers are {ratio:.3g} times as far apart as in the model's training data: the take "
            f"is not in the declared units ({units!r}) or not this marker set",
        )


def _mean_spacing(points: np.ndarray) -> np.ndarray:
    """(n,) mean pairwise distance of each frame's K points (n, K, 3): K^2 per frame, K small (rigid set)."""
    d = np.linalg.norm(points[:, :, None] - points[:, None], axis=-1)
    k = points.shape[1]
    return d.sum(axis=(1, 2)) / (k * (k - 1))


def implausible_samples(aligned: np.ndarray, mean: np.ndarray, spread: np.ndarray, threshold: float) -> np.ndarray:
    """(T, M) bool: stabilised samples too far from the training distribution (NaN samples are not)."""
    limit = threshold * (spread + FLOOR * face_radius(mean))
    with np.errstate(invalid="ignore"):
        return np.linalg.norm(aligned - mean, axis=-1) > limit


def check_labels(bad: np.ndarray, visible: np.ndarray, marker_names, name: str) -> None:
    """Refuse a take in which some marker is implausible in most of the frames it is visible in."""
    seen = visible.sum(axis=0)
    fraction = bad.sum(axis=0) / np.maximum(seen, 1)
    wrong = np.flatnonzero((seen >= MIN_FRAMES) & (fraction > LABEL_FRACTION))
    if len(wrong):
        listed = ", ".join(f"{marker_names[i]} ({fraction[i]:.0%})" for i in wrong[:3])
        more = f" and {len(wrong) - 3} more" if len(wrong) > 3 else ""
        raise RetargetError(
            name,
            f"markers far from where the model puts them in most frames: {listed}{more}; "
            f"are the labels swapped or wrong?",
        )
