"""Every file format: C3D / TRC takes, labels, session folders, OBJ meshes, Live Link Face CSVs, models, runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from retarget_lab.errors import RetargetError
from retarget_lab.io.c3d import read_c3d, write_c3d
from retarget_lab.io.folder import load_session, save_session
from retarget_lab.io.labels import read_labels, write_labels
from retarget_lab.io.trc import read_trc, write_trc

__all__ = [
    "load_session",
    "read_c3d",
    "read_labels",
    "read_take",
    "read_trc",
    "save_session",
    "write_c3d",
    "write_labels",
    "write_trc",
]


def read_take(path: str | Path) -> tuple[list[str], np.ndarray, float, str]:
    """A C3D or TRC take by its suffix: (labels, positions (T, M, 3) with NaN gaps, rate, units)."""
    path = Path(path)
    readers = {".c3d": read_c3d, ".trc": read_trc}
    if path.suffix.lower() not in readers:
        raise RetargetError(str(path), "unknown take format (use .c3d or .trc)")
    return readers[path.suffix.lower()](path)
