"""Which trials of a study count toward n_trials, and the rules that keep the count exact.

- A trial *counts* once it ended: COMPLETE, PRUNED or FAIL (a failure was evaluated, and re-running it would
  fail again), unless it carries the user attr `discarded` (then it is a FAIL that never ran to its end).
- A trial *holds a place* when it counts or is RUNNING: the sweep asks only for the places still free.
- A RUNNING trial whose sweeper process is gone (same host, dead pid; recorded in the user attr `sweeper`) is
  stale: the next run marks it FAIL + discarded, so its place, and for a grid its point, is free again.
- Concurrent sweeps can both take the last places (or one grid point) between their count and their ask.
  So after asking, each re-reads the study and walks the place-holders in trial-number order: a trial beyond
  the n_trials-th place, or with a grid point an earlier trial holds, is surplus, and its owner discards it
  before launching anything. Every process sees the earlier trials, so they agree on who keeps a place.
- A trial that failed on the machine, not on its config (a full disk, a quota, an I/O error, a read-only or
  size-limited file system: `environment_fault`), did not run out: it is marked FAIL + discarded like an
  interrupted one, and runs again once the machine is fixed.
"""

from __future__ import annotations

import errno
import os
import socket
from collections.abc import Callable, Hashable, Iterable
from datetime import datetime, timedelta

import optuna
from optuna.storages import BaseStorage
from optuna.trial import FrozenTrial, TrialState

DISCARDED = "discarded"  # user attr: why a FAIL trial does not count
FAIL_REASON = "fail_reason"  # user attr: why a trial failed
OWNER = "sweeper"  # user attr: host:pid of the sweeper process that runs the trial
ENDED = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)
OWNERLESS_GRACE = timedelta(minutes=1)  # a trial is created before its owner is written


# OSError numbers that say the machine failed the write (not the trial's own config): re-run them on resume.
ENVIRONMENT_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EROFS, errno.EFBIG)
FAULT_ATTR = "io_fault"  # a population job's outcome key: the errno name of a trial's environment fault


def environment_fault(err: BaseException | None) -> str | None:
    """The errno name ('ENOSPC', ...) when `err`, or an error it was raised from or while handling, is an
    OSError of ENVIRONMENT_ERRNOS; else None. An error that crossed a process boundary (pickled: a SLURM job's)
    has lost that chain, so its message is also matched: OSError's "[Errno N]", or atomic_write's "cannot
    write: <strerror>" (not a bare strerror, which a reader's own "File too large" could be)."""
    seen: set[int] = set()
    top = err
    while err is not None and id(err) not in seen:
        if isinstance(err, OSError) and err.errno in ENVIRONMENT_ERRNOS:
            return errno.errorcode[err.errno]
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    text = str(top) if top is not None else ""
    for code in ENVIRONMENT_ERRNOS:
        if f"[Errno {code}]" in text or any(f"{w}: {os.strerror(code)}" in text for w in ("write", "write here")):
            return errno.errorcode[code]
    return None


def me() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def counts(trial: FrozenTrial) -> bool:
    return trial.state in ENDED and DISCARDED not in trial.user_attrs


def holds_place(trial: FrozenTrial) -> bool:
    return counts(trial) or trial.state == TrialState.RUNNING


def is_stale(trial: FrozenTrial) -> bool:
    """A RUNNING trial whose sweeper process died (known only for processes on this host)."""
    if trial.state != TrialState.RUNNING:
        return False
    owner = trial.user_attrs.get(OWNER)
    if owner is None:
        return trial.datetime_start is not None and datetime.now() - trial.datetime_start > OWNERLESS_GRACE
    host, _, pid = owner.rpartition(":")
    return host == socket.gethostname() and not _alive(int(pid))


def discard(study: optuna.Study, storage: BaseStorage, trial_id: int, number: int, reason: str) -> None:
    """End a RUNNING trial as a FAIL that does not count; a no-op when another process ended it first."""
    try:
        storage.set_trial_user_attr(trial_id, DISCARDED, reason)
        storage.set_trial_user_attr(trial_id, FAIL_REASON, reason)
        study.tell(number, state=TrialState.FAIL)
    except (RuntimeError, ValueError):  # already finished: a concurrent run got there first
        pass


def surplus(trials: Iterable[FrozenTrial], n_trials: int, point: Callable[[FrozenTrial], Hashable] | None) -> set[int]:
    """Numbers of the place-holding trials beyond the n_trials-th, or repeating an earlier trial's `point`."""
    kept, seen, out = 0, set(), set()
    for trial in sorted((t for t in trials if holds_place(t)), key=lambda t: t.number):
        key = point(trial) if point else None
        if kept >= n_trials or (point and key in seen):
            out.add(trial.number)
        else:
            kept += 1
            seen.add(key)
    return out


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True
