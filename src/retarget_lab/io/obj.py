"""Wavefront OBJ meshes: vertex positions and polygons (what a blendshape rig is made of).

Only `v` and `f` lines are read (`vt`, `vn`, groups and materials are ignored); `f` entries may carry texture and
normal indices (`1/2/3`) and negative, relative indices. Errors are one line naming the file and the line.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from retarget_lab.errors import RetargetError
from retarget_lab.io.safefile import read_text


def read_obj(path: Path, faces: bool = False) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """Vertices (V, 3) of an OBJ file and, if `faces`, its polygons (0-based); other lines are ignored."""
    path = Path(path)
    try:
        lines = read_text(path).splitlines()  # a regular file of at most 1 GiB (io/safefile.py)
    except (OSError, UnicodeDecodeError) as err:
        raise RetargetError(str(path), f"cannot read: {err}") from None
    v = [line[2:] for line in lines if line.startswith("v ")]
    if not v:
        raise RetargetError(str(path), "no vertices ('v x y z' lines): not an OBJ mesh")
    try:
        flat = np.array(" ".join(v).split(), dtype=float)
        # 'v x y z w' or vertex colours: keep x y z, line by line
        vertices = flat.reshape(-1, 3) if flat.size == 3 * len(v) else np.array([s.split()[:3] for s in v], float)
        ok = vertices.shape == (len(v), 3) and bool(np.isfinite(vertices).all())
    except ValueError:
        ok = False
    if not ok:
        bad = ((i, s) for i, s in enumerate(lines, 1) if s.startswith("v ") and not _numeric(s))
        no, line = next(bad, (0, ""))
        raise RetargetError(str(path), f"line {no}: vertex is not 3 numbers: {line.strip()[:60]!r}")
    polygons = []
    if faces:
        n = len(vertices)
        try:
            for line in lines:
                if line.startswith("f "):
                    idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
                    polygons.append(tuple(i - 1 if i > 0 else n + i for i in idx))
        except ValueError:
            raise RetargetError(str(path), f"face line is not vertex indices: {line.strip()[:60]!r}") from None
        bad = [p for p in polygons if len(p) < 3 or min(p) < 0 or max(p) >= n]
        if bad:
            raise RetargetError(str(path), f"face {bad[0]} refers to vertices outside [1, {n}]")
    return vertices, polygons


def _numeric(line: str) -> bool:
    parts = line.split()[1:4]
    try:
        return len(parts) == 3 and bool(np.isfinite([float(p) for p in parts]).all())
    except ValueError:
        return False
