"""The labels CSV: one row per hand-labelled frame — `take`, `frame`, `split`, one column per blendshape.

Blendshape columns are matched by name, in any order. Frames count from 0 within their take. Weights a
little outside [0, 1] (within `TOLERANCE`, as hand-set or solver weights often are) are clamped; anything
further out is an error, as is a missing, text or NaN weight.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import pandas as pd

from retarget_lab.errors import RetargetError, few
from retarget_lab.io.csvfile import CsvShape, decimal, read_csv_rows, shown, whole_number
from retarget_lab.io.run_files import write_csv
from retarget_lab.pipeline.reserved import check_names
from retarget_lab.pipeline.session import SPLITS

KEYS = ["take", "frame", "split"]
TOLERANCE = 0.05


def read_labels(path: str | Path, takes: dict[str, int], shape_names: list[str]) -> pd.DataFrame:
    """The labels of `path` checked against `takes` (take -> number of frames) and the blendshapes `shape_names`.

    Returns take, frame (int), split, then one float column per shape in `shape_names` order.
    """
    path = Path(path)
    where = str(path)
    check_names(where, shape_names)  # data.reserved: `take`, `frame`, `split` and the weights CSV's own columns
    what = f"a labels file (take, frame, split and the session's {len(shape_names)} blendshapes, a row per frame)"
    rows_at_most = sum(takes.values())  # each frame of each take labelled at most once
    header_bytes = 2 * sum(len(s.encode()) + 3 for s in shape_names) + 4096
    shape = CsvShape(rows=rows_at_most, columns=len(KEYS) + len(shape_names), what=what, header_bytes=header_bytes)
    header, rows = read_csv_rows(path, shape)
    # Linear in the number of columns (sets and a Counter), and each error names a few columns, not all.
    counts = Counter(header)
    dup = sorted(h for h, n in counts.items() if n > 1)
    if dup:
        raise RetargetError(where, f"duplicate columns: {few(dup)}")
    missing = [k for k in KEYS if k not in counts]
    if missing:
        raise RetargetError(where, f"missing columns: {', '.join(missing)} (needs take, frame, split, then shapes)")
    known = set(KEYS) | set(shape_names)
    unknown = [h for h in header if h not in known]
    if unknown:
        raise RetargetError(where, f"unknown blendshapes: {few(unknown)}")
    missing = [s for s in shape_names if s not in counts]
    if missing:
        raise RetargetError(
            where,
            f"missing blendshape columns: {', '.join(missing[:8])}"
            + (f" (and {len(missing) - 8} more)" if len(missing) > 8 else ""),
        )
    col = {h: i for i, h in enumerate(header)}
    records, seen = [], {}
    for line, row in enumerate(rows, start=2):
        if not any(c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise RetargetError(where, f"line {line}: {len(row)} cells, the header has {len(header)}")
        take, frame, split = (row[col[k]].strip() for k in KEYS)
        if take not in takes:
            raise RetargetError(where, f"line {line}: unknown take {take!r}")
        text, frame = frame, whole_number(frame.removeprefix("-"))  # int() would read 8_4, +5, other digits
        frame = -frame if frame is not None and text.startswith("-") else frame  # -1: "out of range" below
        if frame is None:
            raise RetargetError(where, f"line {line}, column 'frame': {shown(text)} is not a frame number")
        if not 0 <= frame < takes[take]:
            raise RetargetError(
                where,
                f"line {line}: frame {frame} out of range for take {take!r} ({takes[take]} frames, counted from 0)",
            )
        if (take, frame) in seen:
            raise RetargetError(
                where, f"line {line}: frame {frame} of take {take!r} is already labelled on line {seen[take, frame]}"
            )
        seen[take, frame] = line
        if split not in SPLITS:
            raise RetargetError(where, f"line {line}: unknown split {split!r} (use train, val or test)")
        records.append([take, frame, split, *(_weight(row[col[s]], where, line, s) for s in shape_names)])
    if not records:
        raise RetargetError(where, "no labelled frames")
    labels = pd.DataFrame(records, columns=[*KEYS, *shape_names])
    labels["frame"] = labels["frame"].astype(int)
    labels[list(shape_names)] = labels[list(shape_names)].astype(float)
    return labels


def write_labels(path: str | Path, labels: pd.DataFrame, shape_names: list[str] | None = None) -> None:
    """take, frame, split, then `shape_names` (default: every other column), written atomically."""
    shapes = list(shape_names) if shape_names is not None else [c for c in labels.columns if c not in KEYS]
    write_csv(Path(path), labels[[*KEYS, *shapes]])


def _weight(text: str, where: str, line: int, shape: str) -> float:
    if not text.strip():
        raise RetargetError(where, f"line {line}, column {shape!r}: missing weight")
    value = decimal(text)  # float() would read 1_0 as 10
    if value is None:
        raise RetargetError(where, f"line {line}, column {shape!r}: {shown(text.strip())} is not a number")
    if not math.isfinite(value):
        raise RetargetError(where, f"line {line}, column {shape!r}: {text.strip()!r} is not a finite weight")
    if not -TOLERANCE <= value <= 1 + TOLERANCE:
        raise RetargetError(where, f"line {line}, column {shape!r}: weight {value:g} is outside [0, 1]")
    return min(max(value, 0.0), 1.0)
