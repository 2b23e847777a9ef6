"""A journal storage's torn last record: detected, the file backed up, the torn tail cut, before Optuna reads it.

Optuna's `JournalFileBackend` appends one JSON object per line (`append_logs`: one write of whole lines, under
its lock, then fsync). A crash or a full disk mid-append leaves the last line cut short (no newline, maybe half
a UTF-8 character) or, after a crash on some filesystems, a line of garbage. Optuna skips an unterminated last
line while reading, but the next append glues its first record onto it, and every later read fails with a
JSONDecodeError: the study is unreachable until the file is fixed by hand.

`repair_torn_tail` holds Optuna's own lock (so a live appender is never mistaken for a torn one), checks every
line, and when only the LAST line is bad copies the file to `<journal>.torn-<UTC time>` and truncates the bad
line away. A bad line with good records after it is no torn append: refused, the file left as it is.

`journal_lock` is the lock every process of a sweep takes on the journal (Optuna's appends, the repair):
`hydra.sweeper.journal_lock`, which the sweeper hands its jobs as $RETARGET_LAB_JOURNAL_LOCK. Both of Optuna's
locks create the same `<journal>.lock` (a symlink, or a file opened with O_EXCL), so a process that took the
other kind still waits for it; the choice is what the shared filesystem makes atomic (docs/cluster.md).
"""

from __future__ import annotations

import json
import os
import shutil
from datetime import datetime, timezone
from pathlib import Path

from optuna.storages.journal import JournalFileOpenLock, JournalFileSymlinkLock

from retarget_lab.errors import RetargetError

LOCKS = {"symlink": JournalFileSymlinkLock, "open": JournalFileOpenLock}  # options.JOURNAL_LOCKS
LOCK_ENV = "RETARGET_LAB_JOURNAL_LOCK"


def journal_lock(path: str | Path) -> JournalFileSymlinkLock | JournalFileOpenLock:
    """The lock of journal `path` that $RETARGET_LAB_JOURNAL_LOCK names (symlink, Optuna's default, when unset)."""
    kind = os.environ.get(LOCK_ENV) or "symlink"
    if kind not in LOCKS:
        raise RetargetError(LOCK_ENV, f"unknown journal lock {kind!r} (choose from {', '.join(LOCKS)})")
    return LOCKS[kind](str(path))


def repair_torn_tail(path: str | Path) -> str | None:
    """Cut a torn last record off journal file `path`; the warning to show (one line), or None if it was whole.
    RetargetError for a bad record in the middle (not cut), or a backup that cannot be written (nothing cut)."""
    path = Path(path)
    if not os.path.lexists(path):
        return None
    from retarget_lab.io.safefile import storage_file  # here: retarget_lab.io's imports cost 0.3 s

    storage_file(path)  # a FIFO or a device: refused before it is read
    if path.stat().st_size == 0:
        return None
    try:  # a whole journal (nearly always) needs no lock: a read-only copy opens, concurrent jobs do not queue
        keep, size = _good_length(path)
        if keep == size:
            return None
    except RetargetError:  # perhaps an append in flight: decided under the lock
        pass
    lock = journal_lock(path)
    lock.acquire()
    try:
        keep, size = _good_length(path)
        if keep == size:
            return None
        backup = path.with_name(f"{path.name}.torn-{datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%S.%fZ')}")
        try:
            shutil.copy2(path, backup)
        except OSError as err:
            raise RetargetError(
                str(path), f"its last record is torn but no backup can be written ({err.strerror}); nothing cut"
            ) from None
        with open(path, "r+b") as f:
            f.truncate(keep)
            f.flush()
            os.fsync(f.fileno())
    finally:
        lock.release()
    return (
        f"{path}: its last record was torn (a crash or a full disk mid-append): dropped {size - keep} bytes, "
        f"the file as it was kept as {backup.name}"
    )


def _good_length(path: Path) -> tuple[int, int]:
    """(bytes up to the end of the last good record, file size); RetargetError if a bad record is followed by
    good ones."""
    from retarget_lab.io.safefile import storage_file

    offset, bad_at, bad_line = 0, None, 0
    storage_file(path)
    size = path.stat().st_size  # what is there now: a record appended meanwhile is not read half
    with open(path, "rb") as f:
        for number, line in enumerate(f, start=1):
            if offset >= size:
                break
            line = line[: size - offset]
            if bad_at is not None:  # a record after the bad one: the damage is not a torn tail
                raise RetargetError(
                    str(path),
                    f"record {bad_line} (byte {bad_at}) is not a whole JSON record, and records follow it: "
                    "not a torn tail, left as it is (restore a backup, or cut it by hand)",
                )
            if not _whole(line):
                bad_at, bad_line = offset, number
            offset += len(line)
    return (offset if bad_at is None else bad_at), size


def _whole(line: bytes) -> bool:
    """Whether `line` is one complete journal record: newline-terminated, UTF-8, a JSON object."""
    if not line.endswith(b"\n"):
        return False
    try:
        return isinstance(json.loads(line), dict)
    except ValueError:  # JSONDecodeError and UnicodeDecodeError
        return False
