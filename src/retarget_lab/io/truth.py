"""Optional per-frame truth of a session folder (docs/session_format.md): `truth/<take>.csv`, the true weights
of every frame of a take (from a synthetic performance or a trusted solve), for the every-frame evaluation
(retarget_lab.evaluation.every_frame).

    frame,split,jawOpen,browInnerUp,...     frame: 0..T-1, every frame once, in order
    0,val,0.0,0.12,...                      split: optional, the frame's block (train|val|test); frames of
                                            block "train" are left out of the every-frame metrics

Columns are matched by name; every blendshape of session.yaml is needed. Weights must be finite numbers.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd

from retarget_lab.errors import RetargetError, few
from retarget_lab.io.csvfile import CsvShape, decimal, read_csv_rows, whole_number
from retarget_lab.io.run_files import atomic_write
from retarget_lab.pipeline.session import SPLITS, CaptureSession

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
        truth[path.stem], split = _read_one(path, takes[path.stem], shape_names)
        if split is not None:
            splits[path.stem] = split
    return truth, splits


def _read_one(path: Path, n: int, shape_names: list[str]) -> tuple[np.ndarray, np.ndarray | None]:
    """One truth file of a take of `n` frames: (weights (n, B), splits (n,) or None). Read through the bounded
    CSV reader: its shape is known before it is opened (n rows; frame, split and one column per blendshape)."""
    where = str(path)
    what = f"a truth file (frame, split and the session's {len(shape_names)} blendshapes, a row per frame)"
    shape = CsvShape(rows=n, columns=2 + len(shape_names), what=what, header_bytes=_header_bytes(shape_names))
    header, rows = read_csv_rows(path, shape)
    rows = [r for r in rows if any(c.strip() for c in r)]
    col = {h: i for i, h in enumerate(header)}
    dup = sorted(h for h, k in Counter(header).items() if k > 1)
    if dup:
        raise RetargetError(where, f"duplicate columns: {few(dup)}")
    missing = [s for s in ["frame", *shape_names] if s not in col]
    if missing:
        raise RetargetError(where, f"missing columns: {few(missing)}")
    unknown = [c for c in header if c not in {"frame", "split", *shape_names}]
    if unknown:
        raise RetargetError(where, f"unknown columns: {few(unknown)}")
    frames = [whole_number(r[col["frame"]].strip()) if len(r) == len(header) else None for r in rows]
    if len(rows) != n or frames != list(range(n)):
        raise RetargetError(where, f"must have one row per frame, frames 0..{n - 1} in order ({len(rows)} rows)")
    weights = np.empty((n, len(shape_names)))
    for j, name in enumerate(shape_names):
        for i, row in enumerate(rows):
            value = decimal(row[col[name]])
            if value is None or not np.isfinite(value):
                bad = "empty or non-finite" if value is not None or not row[col[name]].strip() else "non-numeric"
                raise RetargetError(where, f"{bad} weight on line {i + 2}")
            weights[i, j] = value
    if "split" not in col:
        return weights, None
    split = np.array([r[col["split"]].strip() for r in rows])
    bad = sorted(set(split) - set(SPLITS))
    if bad:
        raise RetargetError(where, f"unknown split {bad[0]!r} (use train, val or test)")
    return weights, split


def _header_bytes(names: list[str]) -> int:
    """Room for a truth header: every expected name twice over (see CsvShape.max_columns), and a margin."""
    return 2 * sum(len(s.encode()) + 3 for s in names) + 4096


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
