"""Live Link Face CSVs: the blendshape weight curves (and head and eye rotations) Apple's Live Link Face app records.

A CSV has a `Timecode` column (`HH:MM:SS:FF.fff`, FF.fff in frames of the app's fps), `BlendShapeCount`, one
column per ARKit blendshape in CamelCase (`EyeBlinkLeft`, see retarget_lab.pipeline.naming) and the rotations.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from retarget_lab.errors import RetargetError
from retarget_lab.io.csvfile import read_csv_rows
from retarget_lab.pipeline.naming import ARKIT_52, to_arkit

LLF_ROTATIONS = [
    "HeadYaw",
    "HeadPitch",
    "HeadRoll",
    "LeftEyeYaw",
    "LeftEyePitch",
    "LeftEyeRoll",
    "RightEyeYaw",
    "RightEyePitch",
    "RightEyeRoll",
]
_TIMECODE = re.compile(r"^(\d+):(\d\d):(\d\d):(\d+(?:\.\d*)?)$")


def read_livelinkface(path: str | Path, fps: float = 60.0) -> tuple[np.ndarray, pd.DataFrame]:
    """Times (T,) in seconds from the first row and weights (T, B) with lowerCamel ARKit names.

    Columns are matched by name (the app's column order is not ARKit's); weights are clamped to [0, 1]
    (the app writes values slightly above 1). The timecode is `HH:MM:SS:FF.fff` with FF.fff in frames of
    `fps` (60 for the app's default). Head and eye rotations: `read_livelinkface_rotations`.
    """
    times, weights, _ = _read_llf(Path(path), fps)
    return times, weights


def read_livelinkface_rotations(path: str | Path, fps: float = 60.0) -> pd.DataFrame:
    """The head and eye rotation columns (`HeadYaw`, ..., `RightEyeRoll`) that the file has, as written."""
    return _read_llf(Path(path), fps)[2]


def _read_llf(path: Path, fps: float) -> tuple[np.ndarray, pd.DataFrame, pd.DataFrame]:
    where = str(path)
    header, rows = read_csv_rows(path)
    col = {h: i for i, h in enumerate(header)}
    if len(col) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise RetargetError(where, f"duplicate columns: {', '.join(dup)}")
    shapes = [s for s in ARKIT_52 if to_arkit(s) in col]
    if "Timecode" not in col or not shapes:
        raise RetargetError(where, "not a Live Link Face CSV (needs Timecode and ARKit blendshape columns)")
    if not rows:
        raise RetargetError(where, "no frames")
    rotations = [r for r in LLF_ROTATIONS if r in col]
    times = np.empty(len(rows))
    values = np.empty((len(rows), len(shapes) + len(rotations)))
    idx = [col[to_arkit(s)] for s in shapes] + [col[r] for r in rotations]
    for i, row in enumerate(rows):
        line = i + 2
        if len(row) != len(header):
            raise RetargetError(where, f"line {line}: {len(row)} cells, the header has {len(header)}")
        times[i] = _timecode(row[col["Timecode"]], fps, where, line)
        for j, k in enumerate(idx):
            try:
                values[i, j] = float(row[k])
            except ValueError:
                raise RetargetError(where, f"line {line}, column {header[k]!r}: {row[k]!r} is not a number") from None
            if not np.isfinite(values[i, j]):
                raise RetargetError(where, f"line {line}, column {header[k]!r}: {row[k]!r} is not a finite number")
    weights = pd.DataFrame(np.clip(values[:, : len(shapes)], 0.0, 1.0), columns=shapes)
    return times - times[0], weights, pd.DataFrame(values[:, len(shapes) :], columns=rotations)


def _timecode(text: str, fps: float, where: str, line: int) -> float:
    match = _TIMECODE.match(text.strip())
    if not match:
        raise RetargetError(where, f"line {line}: timecode {text!r} is not HH:MM:SS:FF.fff")
    h, m, s, frames = int(match[1]), int(match[2]), int(match[3]), float(match[4])
    if m >= 60 or s >= 60 or frames >= fps:
        raise RetargetError(where, f"line {line}: timecode {text!r} is out of range at {fps:g} fps")
    return h * 3600 + m * 60 + s + frames / fps
