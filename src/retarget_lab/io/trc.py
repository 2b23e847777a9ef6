"""TRC takes (the OpenSim / Motion Analysis text format), read into the same tuple as `read_c3d`.

    PathFileType  4  (X/Y/Z)  take.trc
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
    120  120  2  3  mm  120  1  2
    Frame#  Time  M1  <tab>  <tab>  M2 ...
            X1  Y1  Z1  X2 ...
    (optional blank line)
    1  0.000  x  y  z  ...

Tab-separated; the header values are matched to their names on line 2; an empty cell is an occluded sample.
Frame# is honoured: frame k of the take is the line with Frame# first + k, and a frame number the file skips
(an exporter that drops fully occluded frames) is an occluded frame, so later frames keep their place.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from retarget_lab.errors import RetargetError
from retarget_lab.experiments.options import memory_budget
from retarget_lab.io.c3d import check_markers
from retarget_lab.io.run_files import atomic_write
from retarget_lab.io.safefile import read_text


def read_trc(path: str | Path) -> tuple[list[str], np.ndarray, float, str]:
    """(labels, positions (T, M, 3) float64 with NaN for occluded samples, rate in Hz, units)."""
    path = Path(path)
    where = str(path)
    try:
        lines = read_text(path, where, encoding="utf-8-sig").splitlines()
    except UnicodeDecodeError:
        raise RetargetError(where, "not a TRC file (not UTF-8 text)") from None
    except OSError as err:
        raise RetargetError(where, f"cannot read: {err.strerror}") from None
    if not lines:
        raise RetargetError(where, "empty file")
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise RetargetError(where, "not a TRC file (line 1 must start with PathFileType, then 4 header lines)")
    header = dict(zip(lines[1].split("\t"), lines[2].split("\t")))
    try:
        rate = float(header.get("DataRate", header.get("CameraRate", "")))
    except ValueError:
        raise RetargetError(where, "line 3: DataRate is missing or not a number") from None
    if not (math.isfinite(rate) and rate > 0):
        raise RetargetError(where, f"line 3: invalid DataRate {rate}")
    units = header.get("Units", "mm").strip() or "mm"
    labels = [s.strip() for s in lines[3].split("\t")[2:] if s.strip()]
    width = 2 + 3 * len(labels)
    rows, frames = [], []
    for number, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = line.split("\t")
        if len(cells) != width:
            raise RetargetError(
                where,
                f"line {number}: {len(cells)} cells, expected {width} "
                f"(Frame#, Time and 3 per marker for {len(labels)} markers)",
            )
        frames.append(_frame_number(cells[0], frames[-1] if frames else None, where, number))
        try:
            rows.append([float(c) if c.strip() else math.nan for c in cells[2:]])
        except ValueError:
            bad = next(c for c in cells[2:] if c.strip() and not _is_float(c))
            raise RetargetError(where, f"line {number}: {bad.strip()!r} is not a number") from None
    positions = _place(np.array(rows, dtype=float).reshape(len(rows), len(labels), 3), frames, where)
    positions[~np.isfinite(positions).all(axis=2)] = np.nan
    problem = check_markers(labels, positions)
    if problem:
        raise RetargetError(where, problem)
    return labels, positions, rate, units


def write_trc(path: str | Path, labels: list[str], positions: np.ndarray, rate: float, units: str = "mm") -> None:
    """Write one take as TRC (occluded samples as empty cells)."""
    path = Path(path)
    positions = np.asarray(positions, dtype=float)
    problem = check_markers(list(labels), positions)
    if problem:
        raise RetargetError(str(path), problem)
    n, m = positions.shape[:2]
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{rate:g}\t{rate:g}\t{n}\t{m}\t{units}\t{rate:g}\t1\t{n}",
        "Frame#\tTime\t" + "\t".join(f"{s}\t\t" for s in labels).rstrip("\t"),
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, m + 1)),
        "",
    ]
    for f, frame in enumerate(positions):
        cells = ["" if math.isnan(v) else repr(float(v)) for v in frame.reshape(-1)]
        lines.append("\t".join([str(f + 1), f"{f / rate:.6f}", *cells]))
    atomic_write(path, lambda tmp: tmp.write_text("\n".join(lines) + "\n", encoding="utf-8"))


def _frame_number(text: str, previous: int | None, where: str, line: int) -> int:
    """Frame# of a data line: an integer above the previous line's (frames missing between them are occluded)."""
    try:
        frame = int(text.strip())
    except ValueError:
        raise RetargetError(where, f"line {line}: Frame# {text.strip()!r} is not a whole number") from None
    if previous is not None and frame <= previous:
        raise RetargetError(where, f"line {line}: Frame# {frame} does not follow {previous} (must increase)")
    return frame


def _place(rows: np.ndarray, frames: list[int], where: str) -> np.ndarray:
    """The rows at their frame numbers, counted from the file's first frame: a frame number the file skips
    is an occluded frame (all NaN), never a shift of every later frame."""
    if not frames or frames[-1] - frames[0] + 1 == len(frames):
        return rows
    n = frames[-1] - frames[0] + 1
    if n * rows.shape[1] * 3 * 8 > memory_budget():
        raise RetargetError(where, f"frame numbers {frames[0]}..{frames[-1]} span {n} frames, too many to hold")
    out = np.full((n, *rows.shape[1:]), np.nan)
    out[np.asarray(frames) - frames[0]] = rows
    return out


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
