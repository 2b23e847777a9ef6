"""C3D takes through `ezc3d`: marker labels, (T, M, 3) positions with NaN where occluded, rate and units.

Occlusion follows the C3D convention: an occluded sample is written with residual -1 (and zero coordinates,
as Vicon writes them); on reading, any sample with a negative residual or a non-finite coordinate is NaN.
Point data are written as IEEE float32 (POINT:SCALE = -1), so values come back to float32 precision
(relative error at most 2**-24, about 6e-8 — 0.06 um at 1 m in mm units).

ezc3d takes a file's word for its own structure and can crash the process on a corrupted parameter section,
so `read_c3d` first checks the header, the parameter records and the file size itself (`_check_structure`),
and only hands a file that is well-formed in those respects to ezc3d.
"""

from __future__ import annotations

import errno
import os
import struct
from pathlib import Path

import numpy as np

from retarget_lab.errors import RetargetError, few
from retarget_lab.io.run_files import atomic_write
from retarget_lab.io.safefile import regular_file
from retarget_lab.pipeline.session import rate_problem

BLOCK = 512
PROCESSORS = {84: "<", 85: "<", 86: ">"}  # Intel, DEC (little-endian integers), MIPS (big-endian)
SCALE_SIGN_BYTE = {84: 15, 85: 13, 86: 12}  # the byte holding the sign of the header's float scale factor
PARAM_TYPES = {-1: 1, 1: 1, 2: 2, 4: 4}  # char, byte, int16, float -> bytes per element


def read_c3d(path: str | Path) -> tuple[list[str], np.ndarray, float, str]:
    """(labels, positions (T, M, 3) float64 with NaN for occluded samples, rate in Hz, units)."""
    import ezc3d

    path = Path(path)
    where = str(path)
    problem, frames = _structure(path)
    if problem:
        raise RetargetError(where, problem)
    try:
        c3d = ezc3d.c3d(str(path))
    except Exception as err:  # ezc3d raises OSError, RuntimeError, ValueError, ... for bad content
        raise RetargetError(where, f"not a readable C3D file ({_one_line(err)})") from None
    point = c3d["parameters"]["POINT"]
    problem = _frame_count_problem(c3d, frames)
    if problem:
        raise RetargetError(where, problem)
    labels = [str(s).strip() for key in _label_keys(point) for s in point[key]["value"]]
    points = np.asarray(c3d["data"]["points"], dtype=float)  # (4, M, T)
    if points.shape[1] and not labels:
        raise RetargetError(where, "no point labels (POINT:LABELS is missing or empty)")
    if len(labels) < points.shape[1]:
        raise RetargetError(where, f"{points.shape[1]} points but only {len(labels)} point labels")
    labels = labels[: points.shape[1]]
    positions = points[:3].transpose(2, 1, 0).copy()
    residuals = c3d["data"].get("meta_points", {}).get("residuals")
    if residuals is not None and np.shape(residuals) == (1, *points.shape[1:]):
        positions[(np.asarray(residuals)[0] < 0).T] = np.nan
    positions[~np.isfinite(positions).all(axis=2)] = np.nan
    rate = _first(point.get("RATE", {}).get("value"), c3d["header"]["points"]["frame_rate"])
    units = str(_first(point.get("UNITS", {}).get("value"), "mm")).strip() or "mm"
    problem = rate_problem(float(rate))
    if problem:
        raise RetargetError(where, f"POINT:RATE: {problem}")
    problem = check_markers(labels, positions)
    if problem:
        raise RetargetError(where, problem)
    return labels, positions, float(rate), units


def write_c3d(path: str | Path, labels: list[str], positions: np.ndarray, rate: float, units: str = "mm") -> None:
    """Write one take; NaN samples (any coordinate) become occluded points (residual -1, zero coordinates)."""
    import ezc3d

    path = Path(path)
    labels = list(labels)
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 3 or positions.shape[1:] != (len(labels), 3):
        raise RetargetError(str(path), f"positions must be (frames, {len(labels)}, 3), got {positions.shape}")
    problem = check_markers(labels, positions) or rate_problem(float(rate)) or float32_problem(positions)
    if problem:
        raise RetargetError(str(path), problem)
    occluded = ~np.isfinite(positions).all(axis=2).T  # (M, T)
    points = np.ones((4, len(labels), len(positions)))
    points[:3] = np.nan_to_num(positions.transpose(2, 1, 0), nan=0.0, posinf=0.0, neginf=0.0)
    points[:3, occluded] = 0.0
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float(rate)]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = labels
    c3d["parameters"]["POINT"]["UNITS"]["value"] = [units]
    c3d["data"]["points"] = points
    c3d["data"]["meta_points"] = {
        "residuals": np.where(occluded, -1.0, 0.0)[None],
        "camera_masks": np.zeros((7, *occluded.shape), dtype=bool),
    }

    def write(tmp: Path) -> None:
        out = Path(f"{tmp}.c3d")  # ezc3d appends .c3d to any other name
        try:
            c3d.write(str(out))
            # ezc3d reports no write error (a full disk leaves a short file): check what is on disk, as the
            # reader would, before anything is renamed into place.
            problem = _check_structure(out) if out.exists() else "nothing was written"
            if problem:
                raise OSError(errno.EIO, f"the written C3D file is incomplete ({problem})")
            os.replace(out, tmp)
        finally:
            out.unlink(missing_ok=True)

    atomic_write(path, write)


FLOAT32_TOLERANCE = 1e-6  # x the take's extent: what storing a coordinate as float32 may move it by


def float32_problem(positions: np.ndarray) -> str:
    """Why `positions` cannot be written as C3D float32 without loss ("" when they can): the rounding moves a
    coordinate by more than FLOAT32_TOLERANCE x the take's extent (its largest coordinate range). A take far from
    the origin (1e7 mm: float32 keeps 1 mm there) would silently lose its expressions (max weight error 0.69)."""
    finite = positions[np.isfinite(positions).all(axis=-1)]
    if not len(finite):
        return ""
    loss = float(np.abs(finite.astype(np.float32).astype(float) - finite).max())
    extent = float(np.ptp(finite, axis=0).max())
    if loss <= FLOAT32_TOLERANCE * extent:
        return ""
    far = float(np.abs(finite).max())
    return (
        f"coordinates up to {far:.3g} from the origin: C3D's float32 would move markers by up to {loss:.3g} "
        f"(more than {FLOAT32_TOLERANCE:g} x the take's extent {extent:.3g}); centre the take or write TRC"
    )


def check_markers(labels: list[str], positions: np.ndarray) -> str:
    """The problem with a take's labels or positions ("" when none); shared by the C3D and TRC readers."""
    if not labels:
        return "no point labels"
    empty = [i + 1 for i, s in enumerate(labels) if not s]
    if empty:
        return f"point {empty[0]} has an empty label"
    bad = [s for s in labels if not s.isascii() or not s.isprintable()]
    if bad:
        return f"non-ASCII point label {bad[0]!r}"
    seen: set[str] = set()
    dup = sorted({s for s in labels if s in seen or seen.add(s)})
    if dup:
        return f"duplicate point labels: {few(dup)}"
    if len(positions) == 0:
        return "has no frames"
    lost = [s for s, gone in zip(labels, np.isnan(positions).any(axis=2).all(axis=0)) if gone]
    if lost:
        return f"marker {lost[0]!r} is occluded in every frame" + (f" (and {len(lost) - 1} more)" if lost[1:] else "")
    return ""


def _check_structure(path: Path) -> str:
    """The problem that makes `path` unsafe to hand to ezc3d ("" when none): header, parameter records, size."""
    return _structure(path)[0]


def _structure(path: Path) -> tuple[str, int]:
    """(`_check_structure`'s problem, the header's frame count: last - first + 1; 0 with a problem)."""
    try:
        size = regular_file(path)  # a FIFO would block in open(), /dev/zero read forever
        with path.open("rb") as f:
            head = f.read(BLOCK * 256)  # the header and the largest possible parameter section
    except RetargetError as err:
        return "is a directory, not a C3D file" if err.problem.startswith("is a directory") else err.problem, 0
    except OSError as err:
        return f"cannot read: {err.strerror}", 0
    if size == 0:
        return "empty file", 0
    if size < 2 or head[1] != 0x50:
        return "not a C3D file (no C3D header signature)", 0
    if size < BLOCK:
        return f"truncated C3D file ({size} bytes, shorter than the {BLOCK}-byte header)", 0
    start = (head[0] - 1) * BLOCK
    if head[0] < 2 or start + 4 > size:
        return f"truncated or corrupt C3D file (parameter section at block {head[0]}, file has {size} bytes)", 0
    proc = head[start + 3]
    if proc not in PROCESSORS:
        return f"corrupt C3D file (unknown processor type {proc})", 0
    order = PROCESSORS[proc]
    end = start + head[start + 2] * BLOCK
    if end > size:
        return f"truncated C3D file ({size} bytes, the parameter section ends at byte {end})", 0
    problem = _check_parameters(head, start + 4, end, order)
    if problem:
        return f"corrupt C3D parameter section ({problem})", 0
    n_points, n_analog, first, last = struct.unpack_from(f"{order}4H", head, 2)
    data_start = struct.unpack_from(f"{order}H", head, 16)[0]
    n_frames = last - first + 1
    if n_frames <= 0:
        return "has no frames", 0
    word = 2 if head[SCALE_SIGN_BYTE[proc]] & 0x80 == 0 else 4  # integer or float storage
    need = (data_start - 1) * BLOCK + n_frames * (4 * n_points + n_analog) * word
    if data_start < 2 or need > size:
        return f"truncated C3D file ({size} bytes, the header promises {need})", 0
    return "", n_frames


def _frame_count_problem(c3d, declared: int) -> str:
    """The header's frame count (last - first + 1) and what ezc3d read must agree, unless the header's 16-bit
    last frame is saturated (a take of 65535 frames or more, counted by POINT:FRAMES). A POINT:FRAMES larger than
    the header's made ezc3d read the padding of the last block as extra frames, silently."""
    read = np.shape(c3d["data"]["points"])[2]
    if declared < 65535 and read != declared:  # ezc3d's own header copy is rewritten to what it read
        return f"POINT:FRAMES disagrees with the header's {declared} frames (ezc3d read {read})"
    return ""


def _check_parameters(data: bytes, pos: int, end: int, order: str) -> str:
    """Walk the parameter records: every record and its contents must lie inside the section."""
    while pos + 2 <= end:
        name_len, group = abs(struct.unpack_from("b", data, pos)[0]), struct.unpack_from("b", data, pos + 1)[0]
        if name_len == 0:
            return ""
        offset_at = pos + 2 + name_len
        if offset_at + 2 > end:
            return f"record at byte {pos} runs past the section"
        offset = struct.unpack_from(f"{order}h", data, offset_at)[0]
        record_end = offset_at + offset if offset else end
        if offset < 0 or record_end > end:
            return f"record at byte {pos} points outside the section"
        body = offset_at + 2
        if group > 0:  # a parameter: type, dimensions, data, then the description
            if body + 2 > record_end:
                return f"parameter at byte {pos} is cut short"
            kind, n_dims = struct.unpack_from("b", data, body)[0], data[body + 1]
            if kind not in PARAM_TYPES or n_dims > 7:
                return f"parameter at byte {pos} has type {kind} and {n_dims} dimensions"
            if body + 2 + n_dims > record_end:
                return f"parameter at byte {pos} is cut short"
            body += 2 + n_dims + PARAM_TYPES[kind] * int(np.prod(list(data[body + 2 : body + 2 + n_dims])))
        if body + 1 > record_end or body + 1 + data[body] > record_end:
            return f"record at byte {pos} overruns its length"
        if not offset:
            return ""
        pos = record_end
    return ""


def _label_keys(point: dict) -> list[str]:
    """LABELS, then LABELS2, LABELS3, ... (a C3D parameter holds at most 255 labels)."""
    keys = ["LABELS"]
    while f"LABELS{len(keys) + 1}" in point:
        keys.append(f"LABELS{len(keys) + 1}")
    return [k for k in keys if k in point]


def _first(values, default):
    values = list(values) if values is not None else []
    return values[0] if values else default


def _one_line(err: Exception) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    return text[:120]
