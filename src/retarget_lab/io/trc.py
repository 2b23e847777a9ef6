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

from retarget_lab.checks import memory_budget
from retarget_lab.errors import RetargetError
from retarget_lab.io.c3d import check_markers
from retarget_lab.io.csvfile import decimal, shown, whole_number
from retarget_lab.io.run_files import atomic_write
from retarget_lab.io.safefile import read_text
from retarget_lab.pipeline.session import rate_problem

GAP_FACTOR = 10  # a TRC's frame span is at most 10 x its rows: at most 9 in 10 frames occluded (skipped)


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
    text = header.get("DataRate", header.get("CameraRate", ""))
    rate = decimal(text)
    if rate is None:
        raise RetargetError(where, "line 3: DataRate is missing or not a number")
    problem = rate_problem(rate)
    if problem:
        raise RetargetError(where, f"line 3: DataRate {text.strip()}: {problem}")
    units = header.get("Units", "mm").strip() or "mm"
    labels = [s.strip() for s in lines[3].split("\t")[2:] if s.strip()]
    rows, frames = _data_rows(lines, labels, where)
    positions = _place(rows.reshape(len(rows), len(labels), 3), frames, where)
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


def _data_rows(lines: list[str], labels: list[str], where: str) -> tuple[np.ndarray, list[int]]:
    """The data lines' coordinates (rows, 3 M), NaN for an empty cell, and their Frame# numbers; the array is
    sized from the line count, within the memory budget, before any cell is parsed."""
    width = 2 + 3 * len(labels)
    data = [(number, line) for number, line in enumerate(lines[5:], start=6) if line.strip()]
    if len(data) * (width - 2) * 8 > memory_budget():
        raise RetargetError(where, f"{len(data)} rows of {len(labels)} markers are too many to hold")
    rows, frames = np.empty((len(data), width - 2)), []
    for i, (number, line) in enumerate(data):
        cells = line.split("\t")
        if len(cells) != width:
            raise RetargetError(
                where,
                f"line {number}: {len(cells)} cells, expected {width} "
                f"(Frame#, Time and 3 per marker for {len(labels)} markers)",
            )
        frames.append(_frame_number(cells[0], frames[-1] if frames else None, where, number))
        for j, cell in enumerate(cells[2:]):
            value = decimal(cell) if cell.strip() else math.nan  # float() would read 1_0 as 10
            if value is None:
                raise RetargetError(where, f"line {number}: {shown(cell.strip())} is not a number")
            rows[i, j] = value
    return rows, frames


def _frame_number(text: str, previous: int | None, where: str, line: int) -> int:
    """Frame# of a data line: an integer above the previous line's (frames missing between them are occluded).
    ASCII digits only: int() would also read `8_4` (84), `+5`, ` 5` and other scripts' digits."""
    frame = whole_number(text)
    if frame is None:
        raise RetargetError(where, f"line {line}: Frame# {shown(text)} is not a whole number")
    if previous is not None and frame <= previous:
        raise RetargetError(where, f"line {line}: Frame# {frame} does not follow {previous} (must increase)")
    return frame


def _place(rows: np.ndarray, frames: list[int], where: str) -> np.ndarray:
    """The rows at their frame numbers, counted from the file's first frame: a frame number the file skips
    is an occluded frame (all NaN), never a shift of every later frame. The span may be at most `GAP_FACTOR`
    times the rows the file holds (at least one frame in GAP_FACTOR present): a file of 10 rows that numbers
    its last frame 3 000 000 describes no take, and would cost what 3 million rows cost."""
    if not frames or frames[-1] - frames[0] + 1 == len(frames):
        return rows
    n = frames[-1] - frames[0] + 1
    if n > GAP_FACTOR * len(frames):
        raise RetargetError(
            where,
            f"frame numbers {frames[0]}..{frames[-1]} span {n} frames but the file holds {len(frames)} rows; "
            f"at most {GAP_FACTOR} x the rows (frames the file skips are occluded ones)",
        )
    if n * rows.shape[1] * 3 * 8 > memory_budget():
        raise RetargetError(where, f"frame numbers {frames[0]}..{frames[-1]} span {n} frames, too many to hold")
    out = np.full((n, *rows.shape[1:]), np.nan)
    out[np.asarray(frames) - frames[0]] = rows
    return out
