"""Which training poses to label, and how many (docs/beyond_paper.md, data efficiency).

`select_poses(session, n, selection, seed)` keeps n of the session's training labels:
- "random": n of them drawn without replacement (numpy's generator seeded with `seed`);
- "farthest": greedy farthest-pose-first in marker space, chosen without looking at any label: the frames are
  stabilised on the rigid markers (retarget_lab.pipeline.stabilise), each flattened to its 3M coordinates in mm, and
  each next pose is the one farthest from every pose chosen so far. Seed 0 starts from the pose nearest the
  mean of all candidate poses; seed k > 0 from a pose drawn with seed k, so seeds give several greedy sets.

Candidates are the training frames with every marker visible (the others are never fitted on). n >= the
number of candidates keeps them all. The choice is recorded in `session.meta["pose_selection"]` and a run's
metrics.json (key "poses").
"""

from __future__ import annotations

import dataclasses

import numpy as np

from retarget_lab.data.rig_session import farthest_points
from retarget_lab.errors import RetargetError
from retarget_lab.pipeline.session import CaptureSession
from retarget_lab.pipeline.stabilise import Stabiliser

SELECTIONS = ("random", "farthest")


def pose_features(session: CaptureSession, frames: np.ndarray) -> np.ndarray:
    """(n, 3M) stabilised marker coordinates of complete frames: the space poses are compared in."""
    rigid = session.layout.marker_index(list(session.rigid_markers))
    aligned = Stabiliser(rigid_index=list(rigid)).fit(frames).transform(frames)
    return aligned.reshape(len(frames), -1)


def farthest_first(features: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """Indices of k rows by greedy farthest-point selection from a seed-dependent start (see the module)."""
    if seed == 0:
        start = int(np.argmin(np.linalg.norm(features - features.mean(axis=0), axis=1)))
    else:
        start = int(np.random.default_rng(seed).integers(len(features)))
    return farthest_points(features, k, start)


def select_poses(
    session: CaptureSession, n: int | None = None, selection: str = "random", seed: int = 0
) -> CaptureSession:
    """The session with only n of its training labels kept (all when n is None); see the module docstring."""
    if selection not in SELECTIONS:
        raise RetargetError("poses.selection", f"unknown selection {selection!r} (choose from {', '.join(SELECTIONS)})")
    if n is None:
        return session
    if n < 2:
        raise RetargetError("poses.n", f"must be an integer >= 2, got {n}")
    labels = session.labels
    train = np.flatnonzero(labels["split"].to_numpy() == "train")
    frames, _, complete = session.complete_labelled("train")
    candidates = train[complete]
    if n >= len(candidates):
        keep = candidates
    elif selection == "random":
        keep = np.sort(np.random.default_rng(seed).choice(candidates, size=n, replace=False))
    else:
        keep = candidates[farthest_first(pose_features(session, frames[complete]), n, seed)]
    dropped = np.setdiff1d(train, keep)
    chosen = labels.iloc[keep]
    record = {
        "n": int(len(keep)),
        "requested": int(n),
        "of": int(len(candidates)),
        "selection": selection,
        "seed": int(seed),
        "frames": [f"{t}:{f}" for t, f in zip(chosen["take"], chosen["frame"])],  # in the order chosen
    }
    return dataclasses.replace(
        session,
        labels=labels.drop(index=labels.index[dropped]).reset_index(drop=True),
        meta={**session.meta, "pose_selection": record},
    )
