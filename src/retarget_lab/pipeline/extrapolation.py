"""Extrapolation flags: frames where a model is answering outside what its labelled poses taught it.

A fitted model knows the face only through its labelled training poses. Where a frame's model input (the
region's stabilised, standardised, PCA-reduced, whitened and scaled markers: `Retargeter.encode`) lies far
from every one of them, the model extrapolates and its weights are confident but unfounded. Two advisory
flags per frame and region say so; they never make a weight NaN (unless `retarget-lab-retarget --strict`).

- `extrapolated_<region>`: the Euclidean distance from the frame's model input to the nearest labelled pose
  (`nearest_distances`, the distance `retarget-lab-suggest-poses` ranks frames by) exceeds the region's
  `limit`. The limit is calibrated on the training poses themselves: `EXTRAPOLATION_MULTIPLE` times the
  largest of their leave-one-out nearest-neighbour distances (`loo_nearest`: each pose's distance to its
  nearest other pose). On the clean data the largest frame-to-pose distance measured is 1.45 times that
  maximum (embedded clips) and 1.59 times (rig session, every frame): a multiple of 2 flags none of them
  (docs/retargeting.md#extrapolation-flags).
- `pinned_<region>`: more than `PIN_FRACTION` of the region's shapes have a raw model output (before the
  optional filter and the clip to [0, 1]) below -`PIN_TOLERANCE` or above 1 + `PIN_TOLERANCE` at once: the
  model is pushing many sliders against their stops, which clipping would hide. On the clean data at most 2
  of 5 (upper), 4 of 16 (eyes) and 4 of 30 (lower) shapes are out by more than 0.1 in one frame.

The calibration (a limit per region, and the training inputs of a model that keeps none, such as the ANN) is
fitted with the models (`Retargeter.fit_models`), kept in `Retargeter.extrapolation_limit_` and
`extrapolation_poses_`, and saved with the model (docs/model_format.md). A model whose training inputs are
unknown (an ANN saved before these fields) has no `extrapolated_<region>` flag, and `unavailable` says so.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.spatial.distance import cdist

EXTRAPOLATION_MULTIPLE = 2.0  # times the largest leave-one-out nearest distance of the training poses
PIN_TOLERANCE = 0.1  # weight units beyond [0, 1]
PIN_FRACTION = 0.5  # of the region's shapes, at once
TRAINING_INPUTS = ("centres_", "X_fit_", "X_train_")  # RBFN and RBFI, KRR, GP
ADVISORY = ("extrapolated_", "pinned_")  # flag prefixes that keep their frames' weights


class ExtrapolationWarning(UserWarning):
    """The extrapolation flag is unavailable for a region, or its calibration was rebuilt on load."""


def nearest_distances(x: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(n,) Euclidean distance from each row of `x` to its nearest row of `poses` (NaN for a row with NaN)."""
    x = np.asarray(x, dtype=float)
    out = np.full(len(x), np.nan)
    ok = np.isfinite(x).all(axis=1)
    if ok.any() and len(poses):
        out[ok] = cdist(x[ok], poses).min(axis=1)
    return out


def loo_nearest(poses: np.ndarray) -> np.ndarray:
    """(n,) each pose's distance to its nearest *other* pose (leave-one-out); empty for fewer than 2 poses."""
    if len(poses) < 2:
        return np.zeros(0)
    d = cdist(poses, poses)
    np.fill_diagonal(d, np.inf)
    return d.min(axis=1)


def model_training_inputs(model) -> np.ndarray | None:
    """The labelled poses (model-input space) a fitted model keeps, or None (the ANN keeps none)."""
    name = next((a for a in TRAINING_INPUTS if hasattr(model, a)), None)
    return None if name is None else np.asarray(getattr(model, name), dtype=float)


def extrapolation_limit(poses: np.ndarray) -> float | None:
    """The region's limit on a frame's nearest distance: EXTRAPOLATION_MULTIPLE x the largest leave-one-out
    nearest distance of its poses; None when it cannot be calibrated (fewer than 2 distinct poses)."""
    loo = loo_nearest(np.asarray(poses, dtype=float))
    if not len(loo) or not loo.max() > 0:
        return None
    return float(EXTRAPOLATION_MULTIPLE * loo.max())


def calibrate(models: Mapping, inputs: Mapping[str, np.ndarray] | None = None) -> tuple[dict, dict]:
    """(limits, poses) for fitted `models` (region -> estimator): the limit of every region whose training
    inputs are known, and the inputs from `inputs` of the regions whose model keeps none (to be saved)."""
    limits, poses = {}, {}
    for region, model in models.items():
        own = model_training_inputs(model)
        if own is None and inputs is not None and region in inputs:
            own = poses[region] = np.array(inputs[region], dtype=float)
        limit = None if own is None else extrapolation_limit(own)
        if limit is not None:
            limits[region] = limit
    return limits, poses


def reference_poses(rt, region: str) -> np.ndarray | None:
    """The labelled poses of `region` in model-input space: the model's own, else the ones saved beside it."""
    own = model_training_inputs(rt.models_[region]) if region in rt.models_ else None
    return own if own is not None else getattr(rt, "extrapolation_poses_", {}).get(region)


def unavailable(rt) -> list[str]:
    """The fitted regions without an extrapolation calibration (their training inputs are unknown)."""
    limits = getattr(rt, "extrapolation_limit_", {})
    return [r for r in rt.regions if r in rt.models_ and r not in limits]


def unavailable_message(rt, regions: list[str]) -> str:
    kinds = sorted({type(rt.models_[r]).__name__ for r in regions})
    return (
        f"extrapolated_<region> is unavailable for {', '.join(regions)}: the {', '.join(kinds)} keeps no "
        "training inputs and the model was saved without them (refit to get the flag)"
    )


def extrapolated(rt, encoded: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """region -> (T,) bool: frames whose model input is farther than the region's limit from every labelled
    pose (False where the input is missing), for the calibrated regions."""
    out = {}
    for region, limit in getattr(rt, "extrapolation_limit_", {}).items():
        poses = reference_poses(rt, region)
        if poses is None or region not in encoded:
            continue
        d = nearest_distances(encoded[region], poses)
        out[region] = np.nan_to_num(d, nan=0.0) > limit
    return out


def pinned(weights: np.ndarray, region_shapes: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """region -> (T,) bool: more than PIN_FRACTION of the region's shapes have a raw weight beyond
    [-PIN_TOLERANCE, 1 + PIN_TOLERANCE] (NaN weights are not out)."""
    out = {}
    for region, cols in region_shapes.items():
        w = weights[:, cols]
        with np.errstate(invalid="ignore"):
            beyond = ((w < -PIN_TOLERANCE) | (w > 1 + PIN_TOLERANCE)).sum(axis=1)
        out[region] = beyond > PIN_FRACTION * len(cols)
    return out
