"""Opening input files with bounded cost: only regular files, of bounded size; YAML without aliases or
duplicate keys.

A FIFO or /dev/zero given as a labels file blocks forever or reads without end; a YAML alias bomb (a few
hundred bytes of nested `*a` references) expands to gigabytes; a duplicate key silently lets the last value
win. Every loader of the project opens its files through these functions, so each such input is one line.
"""

from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path
from typing import Any

import yaml

from retarget_lab.errors import RetargetError

MAX_TEXT_BYTES = 1 << 30  # a text input (CSV, TRC, YAML, JSON) larger than 1 GiB is not a capture file


def regular_file(path: str | Path, where: str | None = None, limit: int | None = None) -> int:
    """The size of `path`, which must be a regular file (following symlinks) of at most `limit` bytes."""
    where = where or str(path)
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise RetargetError(where, "file not found") from None
    except OSError as err:
        raise RetargetError(where, f"cannot read: {err.strerror}") from None
    if stat.S_ISDIR(info.st_mode):
        raise RetargetError(where, "is a directory, not a file")
    if not stat.S_ISREG(info.st_mode):
        raise RetargetError(where, "not a regular file (a FIFO, socket or device); refused")
    if limit is not None and info.st_size > limit:
        raise RetargetError(where, f"is {info.st_size} bytes, larger than the {limit} bytes allowed")
    return info.st_size


def is_regular(path: str | Path, limit: int = MAX_TEXT_BYTES) -> bool:
    """Whether `path` is a regular file of at most `limit` bytes: for files a reader may skip when absent or
    unusable (a sweep's job files, half-written by a job still running), where `Path.is_file` would let a huge
    one through."""
    try:
        regular_file(path, limit=limit)
    except RetargetError:
        return False
    return True


def storage_file(path: str | Path, where: str | None = None) -> None:
    """A storage file (an SQLite database, an Optuna journal) that may not exist yet: if anything is at `path`,
    it must be a regular file (Optuna and SQLite would block on a FIFO or write into a device). Its size is
    not bounded: a database grows with the sweep."""
    if os.path.lexists(path) or os.path.exists(path):
        regular_file(path, where)


def read_bytes(path: str | Path, where: str | None = None, limit: int = MAX_TEXT_BYTES) -> bytes:
    """The bytes of a regular file of at most `limit` bytes."""
    regular_file(path, where, limit)
    try:
        return Path(path).read_bytes()
    except OSError as err:
        raise RetargetError(where or str(path), f"cannot read: {err.strerror}") from None


def read_text(path: str | Path, where: str | None = None, limit: int = MAX_TEXT_BYTES, encoding="utf-8") -> str:
    """The text of a regular file of at most `limit` bytes (UnicodeDecodeError is left to the caller)."""
    regular_file(path, where, limit)
    try:
        return Path(path).read_text(encoding=encoding)
    except FileNotFoundError:
        raise RetargetError(where or str(path), "file not found") from None
    except UnicodeDecodeError:
        raise
    except OSError as err:
        raise RetargetError(where or str(path), f"cannot read: {err.strerror}") from None


class StrictLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses aliases and anchors (an alias bomb expands exponentially) and duplicate
    mapping keys (where the last value would silently win)."""

    def compose_node(self, parent, index):
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
            raise yaml.constructor.ConstructorError(
                None, None, "anchors and aliases (&name, *name) are not allowed", event.start_mark
            )
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):
        seen: set = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:  # an unhashable key: construct_mapping says so
                break
            if duplicate:
                raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def load_yaml(text: str, where: str) -> Any:
    """Parse YAML with StrictLoader; a problem is one line naming `where` and the line."""
    try:
        return yaml.load(text, Loader=StrictLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.constructor.ConstructorError as err:
        mark = err.problem_mark
        raise RetargetError(where, f"{err.problem} (line {mark.line + 1})" if mark else str(err.problem)) from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        raise RetargetError(where, "not valid YAML" + (f" (line {mark.line + 1})" if mark else "")) from None
    except RecursionError:
        raise RetargetError(where, "not valid YAML (nested too deeply)") from None


def file_sha256(path: Path) -> bytes:
    """The SHA-256 of a regular file, read in blocks (a data file can be gigabytes; read_bytes would hold it)."""
    regular_file(path)  # a caller's is_file() follows links; this also refuses what changed under us
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").digest()
