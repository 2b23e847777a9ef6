"""A take file by its suffix: the one map from suffix to reader (session folders, retargeting, previews)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from retarget_lab.errors import RetargetError
from retarget_lab.io.c3d import read_c3d
from retarget_lab.io.trc import read_trc

Take = tuple[list[str], np.ndarray, float, str]  # labels, positions (T, M, 3) with NaN gaps, rate (Hz), units

TAKE_READERS: dict[str, Callable[[Path], Take]] = {".c3d": read_c3d, ".trc": read_trc}


def is_take(path: Path) -> bool:
    return path.suffix.lower() in TAKE_READERS and not path.is_dir()


def read_take(path: str | Path) -> Take:
    """A C3D or TRC take by its suffix (any case): (labels, positions, rate, units)."""
    path = Path(path)
    reader = TAKE_READERS.get(path.suffix.lower())
    if reader is None:
        raise RetargetError(str(path), f"unknown take format (use {' or '.join(TAKE_READERS)})")
    if not path.exists():  # a FIFO or a device exists: its reader refuses it with its own line (io/safefile.py)
        raise RetargetError(str(path), "file not found")
    return reader(path)
