"""Which frames of a capture to label next, for `retarget-lab-suggest-poses` (docs/beyond_paper.md).

The method. A fitted model knows the face only through its labelled poses; where a frame's model inputs (the
stabilised, standardised, PCA-reduced and scaled markers of a region, exactly what the model sees) are far from
every labelled pose's, the model extrapolates, and a label there adds the most that the model does not already
have. So each frame of the takes gets, per region, the distance from its inputs to the nearest labelled pose's,
in units of that region's median nearest-neighbour distance between labelled poses, and its score is the
largest over the regions (the region that needs it most is named). Frames are then chosen greedily, farthest
first: the best-scoring frame is suggested, counted as labelled (its inputs join every region's set), the
scores are updated, and frames within --min-gap seconds of a suggestion are skipped, so ten suggestions are ten
different expressions, not ten neighbouring frames of one. This is `poses.selection=farthest` continued from the
poses already labelled, in the model's input space. For a model with a predictive std (model=gp) the largest
std of the frame's weights is listed beside the score.

Only frames with every marker visible are candidates (a labelled frame needs all of them). The model must keep
its training inputs: the RBFN, krr, gp and rbfi do; the ANN does not (fit a krr on the same poses to rank).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from retarget_lab.errors import RetargetError
from retarget_lab.pipeline.extrapolation import loo_nearest, model_training_inputs, nearest_distances
from retarget_lab.pipeline.retargeter import Retargeter


def training_inputs(rt: Retargeter) -> dict[str, np.ndarray]:
    """Each region's labelled poses in model-input space, as its fitted model keeps them."""
    out = {}
    for region, model in rt.models_.items():
        inputs = model_training_inputs(model)
        if inputs is None:
            raise RetargetError(
                "MODEL_DIR",
                f"a {type(model).__name__} keeps no training inputs to rank against (use rbfn, krr, gp or rbfi)",
            )
        out[region] = inputs
    return out


def _unit(points: np.ndarray) -> float:
    """The median distance from each labelled pose to its nearest other one (1 when there is one pose)."""
    nearest = loo_nearest(points)  # the leave-one-out distances the extrapolation flag is calibrated on
    if not len(nearest):
        return 1.0
    return float(np.median(nearest)) if np.median(nearest) > 0 else 1.0


def suggest_poses(rt: Retargeter, takes: dict[str, np.ndarray], rate: float, n: int = 10, min_gap_s: float = 0.5):
    """The n frames to label next from `takes` (name -> (T, M, 3) frames in the model's marker order), as a table
    ranked best first: rank, take, frame, time, score, region (and std for a model with one)."""
    labelled = training_inputs(rt)
    regions = list(labelled)
    names, frames, inputs = [], [], {r: [] for r in regions}
    for take, positions in takes.items():
        encoded = rt.encode(positions)
        ok = np.isfinite(positions).all(axis=(1, 2)) & np.all([np.isfinite(encoded[r]).all(axis=1) for r in regions], 0)
        idx = np.flatnonzero(ok)
        names += [take] * len(idx)
        frames.append(idx)
        for r in regions:
            inputs[r].append(encoded[r][idx])
    if not names:
        raise RetargetError("TAKE", "no frame with every marker visible to suggest")
    frame_ids = np.concatenate(frames)
    take_ids = np.array(names, dtype=object)
    X = {r: np.concatenate(inputs[r]) for r in regions}
    units = {r: _unit(labelled[r]) for r in regions}
    # distance of every candidate to its nearest labelled pose, per region (in that region's unit)
    dist = np.column_stack([nearest_distances(X[r], labelled[r]) / units[r] for r in regions])
    std = None
    if rt.has_std:
        std = np.concatenate([np.nanmax(rt.predict_std(p[f]), axis=1) for p, f in zip(takes.values(), frames)])
    gap = max(0, int(round(min_gap_s * rate)))
    free = np.ones(len(frame_ids), dtype=bool)
    rows = []
    for rank in range(1, n + 1):
        score = np.where(free, dist.max(axis=1), -np.inf)
        best = int(np.argmax(score))
        if not np.isfinite(score[best]):
            break
        region = regions[int(np.argmax(dist[best]))]
        row = {
            "rank": rank,
            "take": take_ids[best],
            "frame": int(frame_ids[best]),
            "time": frame_ids[best] / rate,
            "score": float(score[best]),
            "region": region,
        }
        rows.append(row | ({} if std is None else {"std": float(std[best])}))
        free &= ~((take_ids == take_ids[best]) & (np.abs(frame_ids - frame_ids[best]) <= gap))
        for j, r in enumerate(regions):  # the suggestion now counts as labelled
            dist[:, j] = np.minimum(dist[:, j], np.linalg.norm(X[r] - X[r][best], axis=1) / units[r])
    return pd.DataFrame(rows)
