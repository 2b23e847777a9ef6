"""Capture-session folders (docs/session_format.md): takes as C3D or TRC files, a labels CSV, a layout YAML.

    my_session/
      session.yaml   name, rate, units, takes (order); markers and shapes (name -> region), in order
      takes/*.c3d    one take per file (or .trc); the take's name is the file's stem
      labels.csv     take, frame, split, then one column per blendshape
      truth/*.csv    optional: the true weights of every frame of a take (retarget_lab.io.truth)

`load_session` checks everything against everything else and raises a one-line RetargetError naming the
file; `save_session` writes a session in this format (each file atomically, session.yaml last, so a folder
without session.yaml is an interrupted save).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import yaml

from retarget_lab.errors import RetargetError
from retarget_lab.io.c3d import float32_problem, write_c3d
from retarget_lab.io.labels import read_labels, write_labels
from retarget_lab.io.run_files import atomic_write, staged
from retarget_lab.io.safefile import load_yaml, read_text
from retarget_lab.io.takes import is_take, read_take
from retarget_lab.io.trc import write_trc
from retarget_lab.io.truth import TRUTH, read_truth, write_truth
from retarget_lab.pipeline.reserved import check_names
from retarget_lab.pipeline.session import RIGID, CaptureSession, rate_problem

LAYOUT = "session.yaml"
TAKES = "takes"
LABELS = "labels.csv"
KEYS = ("name", "rate", "units", "takes", "markers", "shapes", "meta")
UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
TAKE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def load_session(path: str | Path) -> CaptureSession:
    """The session in folder `path`, validated; takes' markers re-ordered by label to session.yaml's order."""
    if str(path) in ("???", ""):
        raise RetargetError("data.path", "set the session folder, e.g. data.path=my_session")
    root = Path(path)
    if not root.is_dir():
        raise RetargetError(str(root), "session folder not found")
    layout_path = root / LAYOUT
    layout = _read_layout(layout_path)
    markers, shapes = layout["markers"], layout["shapes"]
    where = str(layout_path)

    files = sorted(p for p in (root / TAKES).glob("*") if is_take(p))
    if not files:
        raise RetargetError(str(root / TAKES), "no takes (*.c3d or *.trc files)")
    stems = [p.stem for p in files]
    twice = sorted({s for s in stems if stems.count(s) > 1})
    if twice:
        raise RetargetError(str(root / TAKES), f"take {twice[0]!r} has more than one file")
    order = [str(t) for t in layout.get("takes") or []]
    absent = [t for t in order if t not in stems]
    if absent:
        raise RetargetError(where, f"take {absent[0]!r} has no file in {TAKES}/" + _more(absent))
    files.sort(key=lambda p: (order.index(p.stem) if p.stem in order else len(order), p.stem))
    raw = {p.stem: (p, *read_take(p)) for p in files}

    seen = {label for _, labels, *_ in raw.values() for label in labels}
    unknown = [m for m in markers if m not in seen]
    if unknown:
        raise RetargetError(where, f"marker {unknown[0]!r} is in no take" + _more(unknown))
    rate = layout.get("rate", next(iter(raw.values()))[3])
    units = layout.get("units", "mm")
    takes = {}
    for name, (file, labels, positions, take_rate, take_units) in raw.items():
        lost = [m for m in markers if m not in labels]
        if lost:
            raise RetargetError(str(file), f"missing marker {lost[0]!r} named in {LAYOUT}" + _more(lost))
        if not np.isclose(take_rate, rate, rtol=1e-5):
            raise RetargetError(str(file), f"rate {take_rate:g} Hz differs from the session rate {rate:g} Hz")
        lookup = {s: i for i, s in enumerate(labels)}
        takes[name] = positions[:, [lookup[m] for m in markers]] * _scale(take_units, units, file)

    labels = read_labels(root / LABELS, {k: len(v) for k, v in takes.items()}, list(shapes))
    truth, splits = read_truth(root, {k: len(v) for k, v in takes.items()}, list(shapes))
    extra = ({"truth": truth} if truth else {}) | ({"splits": splits} if splits else {})
    session = CaptureSession(
        marker_names=list(markers),
        rigid_markers=[m for m, r in markers.items() if r == RIGID],
        marker_regions=dict(markers),
        shape_names=list(shapes),
        shape_regions=dict(shapes),
        takes=takes,
        labels=labels,
        rate=float(rate),
        units=units,
        name=layout["name"].strip() if "name" in layout else root.name,
        meta={**(layout.get("meta") or {}), "source": str(root), **extra},
    )
    try:
        return session.validate()
    except RetargetError as err:  # name the file a user has to edit, not the in-memory session
        raise RetargetError(where if "labels" not in err.where else str(root / LABELS), err.problem) from None


def save_session(session: CaptureSession, path: str | Path, overwrite: bool = False) -> Path:
    """Write `session` as a session folder at `path` (C3D takes; TRC for a take float32 would not hold, see
    `io.c3d.float32_problem`); refuses a non-empty folder unless `overwrite`."""
    root = Path(path)
    if root.exists() and not root.is_dir():
        raise RetargetError(str(root), "exists and is not a folder")
    if root.is_dir() and any(root.iterdir()) and not overwrite:
        raise RetargetError(str(root), "folder is not empty (pass overwrite=True / --overwrite to replace it)")
    session.validate()
    bad = [t for t in session.takes if not TAKE_NAME.match(t)]
    if bad:
        raise RetargetError(f"session {session.name!r}", f"take name {bad[0]!r} cannot be a file name")
    rigid = set(session.rigid_markers)
    if {m for m, r in session.marker_regions.items() if r == RIGID} != rigid:
        raise RetargetError(f"session {session.name!r}", f"the rigid markers must be exactly those of region {RIGID!r}")
    # Everything is written into a staging folder beside `root` first; only when every file is complete are the
    # session's entries swapped in (renames), so a failure (a full disk) leaves `root` exactly as it was.
    with staged(root, last=LAYOUT) as stage:  # session.yaml last: it marks the folder complete
        _write_session_files(session, stage.path)
        stage.replace(TAKES, LABELS, TRUTH, LAYOUT)  # an old folder's truth/ goes even if this session has none
    return root


def _write_session_files(session: CaptureSession, root: Path) -> None:
    for name, positions in session.takes.items():
        # C3D stores float32; a take far from the origin would lose precision there, so it is written as TRC
        # (float64 text, exact) instead: the folder reads back the same numbers either way.
        if float32_problem(np.asarray(positions, dtype=float)):
            write_trc(root / TAKES / f"{name}.trc", session.marker_names, positions, session.rate, session.units)
        else:
            write_c3d(root / TAKES / f"{name}.c3d", session.marker_names, positions, session.rate, session.units)
    write_labels(root / LABELS, session.labels, session.shape_names)
    write_truth(session, root)
    layout = {
        "name": session.name,
        "rate": float(session.rate),
        "units": session.units,
        "takes": list(session.takes),
        "markers": {m: session.marker_regions[m] for m in session.marker_names},
        "shapes": {s: session.shape_regions[s] for s in session.shape_names},
    }
    meta = _plain_meta(session.meta)
    if meta:
        layout["meta"] = meta
    text = yaml.safe_dump(layout, sort_keys=False, default_flow_style=False, width=110)
    atomic_write(root / LAYOUT, lambda tmp: tmp.write_text(HEADER + text, encoding="utf-8"))


MAX_LAYOUT_BYTES = 16 << 20  # session.yaml names markers and shapes: kilobytes
HEADER = "# Capture-session layout (docs/session_format.md). Region 'rigid': stabilisation markers.\n"


def _read_layout(path: Path) -> dict:
    where = str(path)
    try:
        text = read_text(path, where, limit=MAX_LAYOUT_BYTES)
    except UnicodeDecodeError as err:
        raise RetargetError(where, f"cannot read ({type(err).__name__})") from None
    layout = load_yaml(text, where)  # no aliases (an alias bomb), no duplicate keys (the last would win)
    if not isinstance(layout, dict):
        raise RetargetError(where, "must be a mapping with markers and shapes")
    unknown = [k for k in layout if k not in KEYS]
    if unknown:
        raise RetargetError(where, f"unknown key {unknown[0]!r} (expected {', '.join(KEYS)})")
    for key in ("markers", "shapes"):
        value = layout.get(key)
        if not isinstance(value, dict) or not value:
            raise RetargetError(where, f"{key!r} must be a non-empty mapping of name -> region")
        blank = [str(n) for n, r in value.items() if not isinstance(r, str) or not r.strip()]
        if blank:
            raise RetargetError(where, f"{key[:-1]} {blank[0]!r} has no region")
        layout[key] = {str(n): r.strip() for n, r in value.items()}
    check_names(where, layout["shapes"], dict.fromkeys(layout["shapes"].values()))  # data.reserved
    rigid = [m for m, r in layout["markers"].items() if r == RIGID]
    if len(rigid) < 3:
        raise RetargetError(where, f"needs at least 3 markers in region {RIGID!r} for stabilisation, has {len(rigid)}")
    marker_regions = set(layout["markers"].values()) - {RIGID}
    shape_regions = set(layout["shapes"].values())
    for region in sorted(marker_regions ^ shape_regions):
        has, lacks = ("markers", "blendshapes") if region in marker_regions else ("blendshapes", "markers")
        raise RetargetError(where, f"region {region!r} has {has} but no {lacks}")
    if not isinstance(layout.get("takes") or [], list):
        raise RetargetError(where, "'takes' must be a list of take names (the order of the takes)")
    if "rate" in layout and rate_problem(layout["rate"]):
        raise RetargetError(where, rate_problem(layout["rate"]))
    if "name" in layout and not (isinstance(layout["name"], str) and layout["name"].strip()):
        # `name: null` used to name the session "None"; a number is YAML's reading of an unquoted 2024
        problem = "name must be a non-empty text (quote it if it looks like a number)"
        raise RetargetError(where, f"{problem}, got {layout['name']!r}")
    if "units" in layout and not (isinstance(layout["units"], str) and layout["units"].strip()):
        raise RetargetError(where, f"units must be a name such as mm, got {layout['units']!r}")
    return layout


def _scale(take_units: str, units: str, file: Path) -> float:
    if take_units == units:
        return 1.0
    if take_units not in UNITS_MM or units not in UNITS_MM:
        raise RetargetError(str(file), f"units {take_units!r} differ from the session's {units!r}")
    return UNITS_MM[take_units] / UNITS_MM[units]


def _plain_meta(meta: dict) -> dict:
    """The small, YAML-friendly part of `meta` (numbers, strings, short lists); arrays are left out."""
    out = {}
    for key, value in meta.items():
        if key in ("truth", "splits"):  # per-frame data: written as truth/*.csv
            continue
        if isinstance(value, np.ndarray) or (
            isinstance(value, dict) and any(isinstance(v, np.ndarray) for v in value.values())
        ):
            continue
        try:
            out[str(key)] = json.loads(json.dumps(value, default=_plain))
        except TypeError:
            continue
    return out


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(type(value).__name__)


def _more(items: list[str]) -> str:
    return f" (and {len(items) - 1} more)" if len(items) > 1 else ""
