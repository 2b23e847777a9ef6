"""What produced a result: the code (retarget_lab's version, its git commit and whether the checkout had
uncommitted changes), the interpreter and libraries, and a fingerprint of the data.

`provenance(session)` goes into every run's metrics.json (retarget_lab.cli.app.save_run); `record_study_provenance`
into a sweep's Optuna study user attrs (the sweeper, when it opens the study). A fingerprint is a sha256:
- of a session (`session_fingerprint`): its names, rate, units, every take's marker array and its labels, so two
  runs whose fingerprints agree saw the same numbers, whatever produced them;
- of a data config (`data_fingerprint`, the sweeper's view before any job has loaded data): the resolved `data.*`
  keys and the bytes of every file they name (a session folder, an OBJ rig folder, a CSV; the packed rig and take
  by their asset files).
"""

from __future__ import annotations

import functools
import hashlib
import json
import platform
import subprocess
import weakref
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

import retarget_lab
from retarget_lab.io.safefile import file_sha256
from retarget_lab.pipeline.session import CaptureSession

PACKAGES = ("numpy", "scipy", "pandas", "torch", "scikit-learn", "optuna", "hydra-core")
PACKAGE_DIR = Path(retarget_lab.__file__).resolve().parent
_SESSION_HASHES: dict[int, tuple[weakref.ref, str]] = {}  # id(session) -> (the session, its fingerprint)


def provenance(session: CaptureSession | None = None, data: dict | None = None) -> dict[str, Any]:
    """The code, environment and data behind a result, as plain JSON values."""
    record: dict[str, Any] = {"retarget_lab": retarget_lab.__version__, "git": git_state()}
    record["python"] = platform.python_version()
    record["packages"] = package_versions()
    if session is not None:
        record["data"] = {"session": session.name, "sha256": session_fingerprint(session)}
    elif data is not None:
        record["data"] = {"config": data, "sha256": data_fingerprint(data)}
    return record


@functools.cache
def package_versions() -> dict[str, str | None]:
    versions: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


@functools.cache
def git_state() -> dict[str, Any] | None:
    """{"commit", "dirty"} of the checkout retarget_lab runs from (an editable install), None for an installed
    package or where git is missing. Read once per process: a sweep's jobs all report the state it started with."""
    root = PACKAGE_DIR.parents[1]  # src/retarget_lab -> the checkout
    if not (root / ".git").exists() or not (root / "pyproject.toml").is_file():
        return None

    def git(*args: str) -> str:
        done = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)
        if done.returncode != 0:
            raise OSError(done.stderr.strip())
        return done.stdout

    try:
        commit = git("rev-parse", "HEAD").strip()
        dirty = bool(git("status", "--porcelain", "--untracked-files=no").strip())
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": dirty}


def session_fingerprint(session: CaptureSession) -> str:
    """sha256 of what the pipeline reads from a session (cached per session object: a take is tens of MB)."""
    hit = _SESSION_HASHES.get(id(session))
    if hit is not None and hit[0]() is session:
        return hit[1]
    h = hashlib.sha256()
    head = [
        session.marker_names,
        session.rigid_markers,
        session.marker_regions,
        session.shape_names,
        session.shape_regions,
        session.rate,
        session.units,
    ]
    h.update(json.dumps(head, sort_keys=True, default=list).encode())
    for name in sorted(session.takes):
        take = np.ascontiguousarray(session.takes[name], dtype=np.float64)
        h.update(f"{name}{take.shape}".encode())
        h.update(take.tobytes())
    h.update(session.labels.to_csv(index=False).encode())
    digest = h.hexdigest()
    _SESSION_HASHES[id(session)] = (weakref.ref(session), digest)
    return digest


def data_fingerprint(data: dict) -> str:
    """sha256 of a resolved data config and of the bytes of every file or folder its values name."""
    from retarget_lab.data.rig_asset import PACKED_RIGS, PACKED_TAKES, RIG_FILE, TAKE_FILE, asset_path

    h = hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode())
    for value in _strings(data):
        if not value.strip():
            continue  # "" is not a file (Path("") would be the working directory)
        if value in PACKED_RIGS or value in PACKED_TAKES:
            files = [asset_path(RIG_FILE if value in PACKED_RIGS else TAKE_FILE)]
        else:
            path = Path(value).expanduser()
            files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
        for f in files:
            if f.is_file():
                h.update(f"{value}:{f.name}".encode())
                h.update(file_sha256(f))
    return h.hexdigest()


def _strings(value: Any) -> list[str]:
    if isinstance(value, str):
        return [value]
    if isinstance(value, dict):
        return [s for v in value.values() for s in _strings(v)]
    if isinstance(value, (list, tuple)):
        return [s for v in value for s in _strings(v)]
    return []


def record_study_provenance(study, data: dict | None = None) -> None:
    """User attrs of an Optuna study: `provenance` as it was when the study was created (kept on resumes) and
    `provenance_last` of the latest sweep that worked on it, each with the time (UTC)."""
    record = provenance(data=data) | {"time": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    if "provenance" not in study.user_attrs:
        study.set_user_attr("provenance", record)
    study.set_user_attr("provenance_last", record)
