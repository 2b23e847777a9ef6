"""Every file format: C3D / TRC takes, labels, session folders, OBJ meshes, Live Link Face CSVs, models, runs."""

from __future__ import annotations

from retarget_lab.io.c3d import read_c3d, write_c3d
from retarget_lab.io.folder import load_session, save_session
from retarget_lab.io.labels import read_labels, write_labels
from retarget_lab.io.takes import read_take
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
