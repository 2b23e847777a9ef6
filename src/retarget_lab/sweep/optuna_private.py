"""Every use of Optuna's private API, in one module (the rest of the project uses its public API only).

Why: Optuna's setters spend one transaction (RDB) or one locked, fsynced append (journal) per row; a
population job writes thousands of rows per reported epoch, so `retarget_lab.sweep.trial.write_trials` writes them
in one go through the structures below. Optuna is not pinned (`optuna>=4.0`), so each writer first checks that
those structures are still the ones it was written against, and raises `Unsupported` otherwise: the caller
then writes row by row through the public setters. A changed schema therefore costs speed, never a wrong row.

- `storage_of(study)`: the storage a `Study` holds (`Study._storage`).
- `rdb_backend(storage)`: the `RDBStorage` behind Optuna's `_CachedStorage` wrapper, or None.
- `write_rdb`: the rows of `trial_intermediate_values` and `trial_user_attributes` in one transaction, through
  `optuna.storages._rdb.models`; checked: the tables' column sets and the value encoder.
- `write_journal`: the log records in one append, through `JournalStorage`'s worker id, lock, backend and
  replay; checked: at first use, the records are compared with those Optuna's own setters append for the same
  rows (into a journal in memory).
- `create_journal_trials`: many trials from templates in one append (the sweeper's ask of a whole batch: one
  lock and one fsync instead of one per trial); checked the same way against `create_new_trial`, and after the
  append every created trial is compared with its template.

Tested per storage kind against the public setters, row by row (tests/sweeps/test_trial_writes.py).
"""

from __future__ import annotations

import functools
import json
from collections.abc import Sequence
from datetime import timezone
from typing import Any

import optuna
from optuna.distributions import CategoricalDistribution, FloatDistribution
from optuna.storages import BaseStorage, JournalStorage, RDBStorage
from optuna.storages.journal import BaseJournalBackend
from optuna.study import StudyDirection
from optuna.trial import FrozenTrial, TrialState

Values = Sequence[tuple[int, int, float]]  # (trial id, step, intermediate value)
Attrs = Sequence[tuple[int, str, Any]]  # (trial id, key, JSON-serialisable value)

# What the batched writers were written against (Optuna 4.0 - 5.1).
RDB_COLUMNS = {
    "trial_intermediate_values": {
        "trial_intermediate_value_id", "trial_id", "step", "intermediate_value", "intermediate_value_type",
    },
    "trial_user_attributes": {"trial_user_attribute_id", "trial_id", "key", "value_json"},
}  # fmt: skip


class Unsupported(RuntimeError):
    """This Optuna's private structures differ from those the batched writers know: use the public setters."""


def storage_of(study: optuna.Study) -> BaseStorage:
    """The storage object `study` reads and writes (the one `optuna.load_study` was given, or its cache)."""
    return study._storage


def rdb_backend(storage: BaseStorage) -> RDBStorage | None:
    """The RDBStorage under `storage` (Optuna wraps one in a _CachedStorage), or None for other storages."""
    backend = getattr(storage, "_backend", storage)
    return backend if isinstance(backend, RDBStorage) else None


# ---------------------------------------------------------------------------------------------- RDB
@functools.cache
def _rdb_models() -> tuple[Any, Any, Any]:
    try:
        from optuna.storages._rdb.models import TrialIntermediateValueModel, TrialModel, TrialUserAttributeModel
    except ImportError as err:
        raise Unsupported(f"optuna.storages._rdb.models: {err}") from None
    for model in (TrialIntermediateValueModel, TrialUserAttributeModel):
        columns = set(model.__table__.columns.keys())
        if columns != RDB_COLUMNS[model.__tablename__]:
            raise Unsupported(f"table {model.__tablename__} has columns {sorted(columns)}")
    if not hasattr(TrialIntermediateValueModel, "intermediate_value_to_stored_repr"):
        raise Unsupported("TrialIntermediateValueModel.intermediate_value_to_stored_repr is gone")
    return TrialIntermediateValueModel, TrialModel, TrialUserAttributeModel


def write_rdb(backend: RDBStorage, values: Values, attrs: Attrs) -> None:
    """The rows Optuna's setters would write, in one transaction: check every trial is still running, delete
    the rows being replaced, insert all rows (one statement per table and set of keys)."""
    from sqlalchemy import delete, insert, select

    value_model, trial_model, attr_model = _rdb_models()
    tables = [
        (value_model, "step", {(t, s): v for t, s, v in values}),
        (attr_model, "key", {(t, k): v for t, k, v in attrs}),
    ]
    ids = sorted({t for _, _, rows in tables for t, _ in rows})
    if not ids:
        return
    session = backend.scoped_session()
    try:
        query = select(trial_model.trial_id, trial_model.state).where(trial_model.trial_id.in_(ids))
        states = dict(session.execute(query).all())
        for trial_id in ids:
            backend.check_trial_is_updatable(trial_id, states[trial_id])  # KeyError: no such trial
        for model, key, rows in tables:
            if not rows:
                continue
            column = getattr(model, key)
            keys_of: dict[int, set] = {}
            for t, k in rows:
                keys_of.setdefault(t, set()).add(k)
            by_keys: dict[frozenset, list[int]] = {}  # trials that replace the same keys: one DELETE
            for t, keys in keys_of.items():
                by_keys.setdefault(frozenset(keys), []).append(t)
            for keys, trials in by_keys.items():
                session.execute(delete(model).where(model.trial_id.in_(trials), column.in_(sorted(keys))))
            if model is value_model:
                records = []
                for (t, step), value in rows.items():
                    stored, kind = model.intermediate_value_to_stored_repr(value)
                    records.append(
                        {"trial_id": t, "step": step, "intermediate_value": stored, "intermediate_value_type": kind}
                    )
            else:
                records = [{"trial_id": t, "key": k, "value_json": json.dumps(v)} for (t, k), v in rows.items()]
            session.execute(insert(model), records)
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


# ---------------------------------------------------------------------------------------------- journal
def write_journal(storage: JournalStorage, values: Values, attrs: Attrs) -> None:
    """The log records Optuna's setters would append to a journal, in one append (one lock, one fsync),
    after checking that every trial is still running."""
    from optuna.exceptions import UpdateFinishedTrialError

    _check_journal()
    for trial_id in sorted({row[0] for row in (*values, *attrs)}):
        trial = storage.get_trial(trial_id)  # KeyError: no such trial
        if trial.state.is_finished():
            raise UpdateFinishedTrialError(f"trial #{trial.number} is finished")
    if not (values or attrs):
        return
    logs = _journal_records(storage, values, attrs)
    with storage._thread_lock:
        storage._backend.append_logs(logs)
        storage._sync_with_backend()


def _journal_records(storage: JournalStorage, values: Values, attrs: Attrs) -> list[dict[str, Any]]:
    try:
        from optuna.storages.journal._storage import JournalOperation

        worker = storage._replay_result.worker_id
    except (ImportError, AttributeError) as err:
        raise Unsupported(f"JournalStorage internals: {err}") from None
    logs = [
        {"op_code": JournalOperation.SET_TRIAL_INTERMEDIATE_VALUE, "worker_id": worker, "trial_id": t, "step": s,
         "intermediate_value": v}
        for t, s, v in values
    ]  # fmt: skip
    logs += [
        {"op_code": JournalOperation.SET_TRIAL_USER_ATTR, "worker_id": worker, "trial_id": t, "user_attr": {k: v}}
        for t, k, v in attrs
    ]
    return logs


def create_journal_trials(storage: JournalStorage, study_id: int, templates: Sequence[FrozenTrial]) -> list[int]:
    """The ids of new trials made from `templates` (as `storage.create_new_trial(study_id, template)` makes each),
    all in one append. The append is one write under the journal's file lock, so the trials are consecutive in
    the log and the replay numbers them consecutively, ending at the last trial this process created."""
    _check_create()
    if not templates:
        return []
    logs = [_create_record(storage, study_id, t) for t in templates]
    with storage._thread_lock:
        storage._backend.append_logs(logs)
        storage._sync_with_backend()
        last = storage._replay_result._last_created_trial_id_by_this_process
    ids = list(range(last - len(templates) + 1, last + 1))
    for trial_id, template in zip(ids, templates):
        made = storage.get_trial(trial_id)
        if (made.params, made.user_attrs, made.state) != (template.params, template.user_attrs, template.state):
            raise RuntimeError(f"journal: trial {trial_id} is not the one created from its template")  # never seen
    return ids


def _create_record(storage: JournalStorage, study_id: int, template: FrozenTrial) -> dict[str, Any]:
    """The CREATE_TRIAL record `JournalStorage.create_new_trial(study_id, template)` appends (Optuna 4.0 - 5.1)."""
    try:
        from optuna.distributions import distribution_to_json
        from optuna.storages.journal._storage import JournalOperation

        worker = storage._replay_result.worker_id
    except (ImportError, AttributeError) as err:
        raise Unsupported(f"JournalStorage internals: {err}") from None
    start = template.datetime_start
    record: dict[str, Any] = {
        "op_code": JournalOperation.CREATE_TRIAL,
        "worker_id": worker,
        "study_id": study_id,
        "datetime_start": start.astimezone(timezone.utc).isoformat(timespec="microseconds") if start else None,
        "state": template.state,
    }
    if template.values is not None and len(template.values) > 1:
        record["value"], record["values"] = None, template.values
    else:
        record["value"], record["values"] = template.value, None
    if template.datetime_complete:
        done = template.datetime_complete.astimezone(timezone.utc)
        record["datetime_complete"] = done.isoformat(timespec="microseconds")
    dists = template.distributions
    record["distributions"] = {k: distribution_to_json(d) for k, d in dists.items()}
    record["params"] = {k: dists[k].to_internal_repr(v) for k, v in template.params.items()}
    record["user_attrs"] = template.user_attrs
    record["system_attrs"] = template.system_attrs
    record["intermediate_values"] = template.intermediate_values
    return record


class _Capture(BaseJournalBackend):
    """A journal in memory (Optuna's public backend interface): what the setters append."""

    def __init__(self) -> None:
        self.logs: list[dict[str, Any]] = []

    def read_logs(self, log_number_from: int) -> list[dict[str, Any]]:
        return self.logs[log_number_from:]

    def append_logs(self, logs: list[dict[str, Any]]) -> None:
        self.logs.extend(logs)


@functools.cache
def _check_journal() -> None:
    """Once per process: the records `_journal_records` makes equal those Optuna's setters append."""
    backend = _Capture()
    storage = JournalStorage(backend)
    study_id = storage.create_new_study([StudyDirection.MINIMIZE], "probe")
    trial_id = storage.create_new_trial(study_id)
    start = len(backend.logs)
    storage.set_trial_intermediate_value(trial_id, 3, 0.5)
    storage.set_trial_user_attr(trial_id, "k", [1, "a"])
    public = backend.logs[start:]
    ours = _journal_records(storage, [(trial_id, 3, 0.5)], [(trial_id, "k", [1, "a"])])
    if json.dumps(ours, sort_keys=True) != json.dumps(public, sort_keys=True):
        raise Unsupported(f"journal records differ from Optuna's: {public} != {ours}")


@functools.cache
def _check_create() -> None:
    """Once per process: the CREATE_TRIAL record `_create_record` makes equals the one Optuna appends."""
    backend = _Capture()
    storage = JournalStorage(backend)
    study_id = storage.create_new_study([StudyDirection.MINIMIZE], "probe")
    template = optuna.trial.create_trial(
        state=TrialState.RUNNING,
        params={"x": 0.25, "c": "b"},
        distributions={"x": FloatDistribution(0, 1), "c": CategoricalDistribution(["a", "b"])},
        user_attrs={"owner": "probe"},
    )
    start = len(backend.logs)
    storage.create_new_trial(study_id, template_trial=template)
    public, ours = backend.logs[start:], [_create_record(storage, study_id, template)]
    if json.dumps(ours, sort_keys=True, default=str) != json.dumps(public, sort_keys=True, default=str):
        raise Unsupported(f"journal CREATE_TRIAL records differ from Optuna's: {public} != {ours}")
