"""Optional per-frame truth of a session folder (docs/session_format.md): `truth/<take>.csv`, the true weights
of every frame of a take (from a synthetic performance or a trusted solve), for the every-frame evaluation
(retarget_lab.evaluation.every_frame).

    frame,split,jawOpen,browInnerUp,...     frame: 0..T-1, every frame once, in order
    0,val,0.0,0.12,...                      split: optional, the frame's block (train|val|test); frames of
                                            block "train" are left out of the every-frame metrics

Columns are matched by name; every blendshape of session.yaml is needed. Weights must be finite numbers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from retarget_lab.data.session import SPLITS, CaptureSession
from retarget_lab.errors import RetargetError, few
from retarget_lab.io.run_files import atomic_write

TRUTH = "truth"


def read_truth(root: Path, takes: dict[str, int], shape_names: list[str]) -> tuple[dict, dict]:
    """(take -> (T, B) weights, take -> (T,) split names) of the folder's truth/ files ({} and {} without)."""
    folder = Path(root) / TRUTH
    if not folder.is_dir():
        return {}, {}
    truth, splits = {}, {}
    files = {p.stem: p for p in folder.glob("*.csv")}
    unknown = sorted(set(files) - set(takes))
    if unknown:
        raise RetargetError(str(files[unknown[0]]), f"take {unknown[0]!r} is not in the session")
    for path in (files[t] for t in takes if t in files):  # in the session's take order
        where = str(path)
        try:
            table = pd.read_csv(path)
        except (OSError, ValueError) as err:
            raise RetargetError(where, f"cannot read: {' '.join(str(err).split())[:160]}") from None
        missing = [s for s in ["frame", *shape_names] if s not in table.columns]
        if missing:
            raise RetargetError(where, f"missing columns: {few(missing)}")
        unknown = [c for c in table.columns if c not in {"frame", "split", *shape_names}]
        if unknown:
            raise RetargetError(where, f"unknown columns: {few(unknown)}")
        n = takes[path.stem]
        if len(table) != n or not np.array_equal(table["frame"].to_numpy(), np.arange(n)):
            raise RetargetError(where, f"must have one row per frame, frames 0..{n - 1} in order ({len(table)} rows)")
        try:
            weights = table[shape_names].to_numpy(dtype=float)
        except ValueError:
            raise RetargetError(where, "non-numeric weights") from None
        if not np.isfinite(weights).all():
            raise RetargetError(
                where, f"empty or non-finite weight on line {np.argwhere(~np.isfinite(weights))[0, 0] + 2}"
            )
        truth[path.stem] = weights
        if "split" in table.columns:
            split = table["split"].astype(str).to_numpy()
            bad = sorted(set(split) - set(SPLITS))
            if bad:
                raise RetargetError(where, f"unknown split {bad[0]!r} (use train, val or test)")
            splits[path.stem] = split
    return truth, splits


def write_truth(session: CaptureSession, root: Path) -> None:
    """truth/<take>.csv for every take of `session.meta["truth"]` (with a split column where meta["splits"]
    gives one); nothing without truth."""
    splits = session.meta.get("splits") or {}
    for take, weights in (session.meta.get("truth") or {}).items():
        table = pd.DataFrame(np.asarray(weights, dtype=float), columns=session.shape_names)
        if take in splits:
            table.insert(0, "split", list(splits[take]))
        table.insert(0, "frame", np.arange(len(table)))
        atomic_write(root / TRUTH / f"{take}.csv", lambda tmp, t=table: t.to_csv(tmp, index=False, float_format="%.9g"))
