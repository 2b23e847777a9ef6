"""Batched Optuna writes (`retarget_lab.sweep.trial.write_trials`, deferred reporters): the same stored trials as
Optuna's own setters, in one transaction, and the same errors."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest
from helpers import ATTRS, VALUES, assert_same_trials, stored_trials, trial_rows
from optuna.storages.journal import JournalFileBackend, JournalStorage
from sqlalchemy import event

from retarget_lab.sweep.trial import flush, open_reporter, open_storage, write_trials

optuna.logging.set_verbosity(optuna.logging.WARNING)


def _study(url: str, name: str) -> tuple[optuna.Study, list[int]]:
    study = optuna.create_study(study_name=name, storage=open_storage(url))
    ids = [study.ask()._trial_id for _ in range(3)]
    return study, ids


@pytest.mark.parametrize("backend", ["sqlite", "journal"])
def test_batched_writes_store_what_optunas_setters_store(tmp_path: Path, backend: str) -> None:
    url = f"sqlite:///{tmp_path / 'db.sqlite'}" if backend == "sqlite" else f"journal:{tmp_path / 'journal.log'}"
    batched, ids_b = _study(url, "batched")
    single, ids_s = _study(url, "single")
    # Rows already there are replaced, as the setters replace them.
    batched._storage.set_trial_intermediate_value(ids_b[0], 10, 9.0)
    single._storage.set_trial_intermediate_value(ids_s[0], 10, 9.0)
    batched._storage.set_trial_user_attr(ids_b[1], "regions", "old")
    single._storage.set_trial_user_attr(ids_s[1], "regions", "old")

    write_trials(batched._storage, *trial_rows(ids_b))
    values, attrs = trial_rows(ids_s)
    for row in values:
        single._storage.set_trial_intermediate_value(*row)
    for row in attrs:
        single._storage.set_trial_user_attr(*row)
    assert_same_trials(stored_trials(batched), stored_trials(single))
    assert stored_trials(batched)[0][0][10] == 0.125 and stored_trials(batched)[0][1]["mse/val/overall"] == 0.02


def test_batched_writes_are_one_transaction(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    study, ids = _study(url, "s")
    commits = []

    def count(conn) -> None:
        commits.append(1)

    engine = open_storage(url).engine
    event.listen(engine, "commit", count)
    try:
        write_trials(study._storage, *trial_rows(ids))
    finally:
        event.remove(engine, "commit", count)
    assert len(commits) == 1  # Optuna's setters: one per row (45 here)
    assert all(len(v) == 4 and len(u) == 3 for v, u in stored_trials(study))


def test_batched_journal_writes_are_one_append(tmp_path: Path) -> None:
    storage = open_storage(f"journal:{tmp_path / 'journal.log'}")
    study, ids = _study(f"journal:{tmp_path / 'journal.log'}", "s")
    appends = []
    append = storage._backend.append_logs
    storage._backend.append_logs = lambda logs: (appends.append(len(logs)), append(logs))
    try:
        write_trials(storage, *trial_rows(ids))
    finally:
        storage._backend.append_logs = append
    assert appends == [3 * (len(VALUES) + len(ATTRS))]  # Optuna's setters: one append (lock, fsync) per row
    reread = JournalStorage(JournalFileBackend(str(tmp_path / "journal.log")))  # what another process sees
    trials = optuna.load_study(study_name="s", storage=reread).get_trials()
    assert all(len(t.intermediate_values) == 4 and len(t.user_attrs) == 3 for t in trials)


@pytest.mark.parametrize("backend", ["sqlite", "journal"])
def test_a_finished_trial_fails_alone(tmp_path: Path, backend: str) -> None:
    """One finished trial in the batch: its rows raise as Optuna's setter raises; the others are written."""
    url = f"sqlite:///{tmp_path / 'db.sqlite'}" if backend == "sqlite" else f"journal:{tmp_path / 'journal.log'}"
    study, ids = _study(url, "s")
    study.tell(study.trials[1].number, 1.0)
    with pytest.raises(optuna.exceptions.UpdateFinishedTrialError):
        write_trials(study._storage, *trial_rows(ids))
    stored = stored_trials(study)
    assert len(stored[0][0]) == 4 and len(stored[2][1]) == 3
    assert stored[1] == ({}, {})


def test_deferred_reporters_write_on_flush_and_prune_on_the_stored_curve(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    storage = open_storage(url)
    study = optuna.create_study(study_name="s", storage=storage)
    study.set_user_attr("pruner", {"type": "median", "n_startup_trials": 1, "n_warmup_steps": 0})
    for value in (1.0, 2.0):  # two completed trials with low curves
        done = study.ask()
        for step in range(5):
            done.report(value, step)
        study.tell(done, value)
    running = [study.ask()._trial_id for _ in range(2)]
    studies: dict = {}
    config = {"storage": url, "study": "s", "report_every": 2}
    reporters = [open_reporter({**config, "id": t}, deferred=True, studies=studies) for t in running]
    assert len(studies) == 1  # loaded once, shared
    for step in range(5):
        for k, reporter in enumerate(reporters):
            reporter.report(step, 10.0 * (k + 1))
        if step == 2:
            assert stored_trials(study)[2][0] == {}  # queued, not written
            flush(reporters)
            assert stored_trials(study)[2][0] == {0: 10.0, 2: 10.0}
            assert [r.should_prune() for r in reporters] == [True, True]  # worse than the median
    for reporter in reporters:
        reporter.set_user_attrs({"final": 1})
        reporter.close()  # queues the last step (4 is due: written already; nothing pending)
    flush(reporters)
    expected = [({0: 10.0, 2: 10.0, 4: 10.0}, {"final": 1}), ({0: 20.0, 2: 20.0, 4: 20.0}, {"final": 1})]
    assert stored_trials(study)[2:] == expected


# ---- the private structures, row by row against Optuna's public setters (retarget_lab.sweep.optuna_private)


def _sqlite_rows(path: Path, ids: list[int]) -> tuple[list, list]:
    """The raw rows of the trials' values and attrs, with each trial id replaced by its position in `ids`."""
    import sqlite3

    with sqlite3.connect(path) as db:
        values = db.execute(
            "SELECT trial_id, step, intermediate_value, intermediate_value_type FROM trial_intermediate_values"
        ).fetchall()
        attrs = db.execute("SELECT trial_id, key, value_json FROM trial_user_attributes").fetchall()
    where = {t: k for k, t in enumerate(ids)}
    return (
        sorted((where[t], *rest) for t, *rest in values if t in where),
        sorted((where[t], *rest) for t, *rest in attrs if t in where),
    )


def _journal_rows(path: Path, ids: list[int]) -> list:
    """The journal's value and attr records of the trials, trial ids replaced by their position in `ids`."""
    import json

    where, rows = {t: k for k, t in enumerate(ids)}, []
    for line in path.read_text().splitlines():
        record = json.loads(line)
        if record.get("trial_id") in where and ("step" in record or "user_attr" in record):
            record = {**record, "trial_id": where[record["trial_id"]]}
            record.pop("worker_id")  # each storage object writes as its own worker
            rows.append(json.dumps(record, sort_keys=True))
    return rows


@pytest.mark.parametrize("backend", ["sqlite", "journal"])
def test_private_writers_store_the_rows_optunas_setters_store(tmp_path: Path, backend: str) -> None:
    """Optuna as pip resolves it: the batched writers' raw rows (SQLite tables) and log records (journal file)
    equal those of the public setters for the same rows, NaN, inf and replaced rows included."""
    url = f"sqlite:///{tmp_path / 'db.sqlite'}" if backend == "sqlite" else str(tmp_path / "study.journal")
    batched, ids_b = _study(url, "batched")
    single, ids_s = _study(url, "single")
    write_trials(open_storage(url), *trial_rows(ids_b))
    values, attrs = trial_rows(ids_s)
    storage = open_storage(url)
    for row in values:
        storage.set_trial_intermediate_value(*row)
    for row in attrs:
        storage.set_trial_user_attr(*row)
    if backend == "sqlite":
        ours, theirs = _sqlite_rows(tmp_path / "db.sqlite", ids_b), _sqlite_rows(tmp_path / "db.sqlite", ids_s)
        assert len(ours[0]) == 3 * 4 and len(ours[1]) == 3 * 3  # step 10 and one attr key replaced in place
    else:
        ours, theirs = (
            _journal_rows(tmp_path / "study.journal", ids_b),
            _journal_rows(tmp_path / "study.journal", ids_s),
        )
        assert len(ours) == 3 * (len(VALUES) + len(ATTRS))  # a journal appends every row
    assert ours == theirs


def test_the_fallback_writes_the_same_and_logs_once(tmp_path: Path, monkeypatch, caplog) -> None:
    """An Optuna whose tables changed: the batched writer refuses (optuna_private.Unsupported), every row goes
    through the public setters instead, and the log says so once."""
    import retarget_lab.sweep.optuna_private as private
    import retarget_lab.sweep.trial as trial

    monkeypatch.setitem(private.RDB_COLUMNS, "trial_user_attributes", {"trial_user_attribute_id", "trial_id", "key"})
    private._rdb_models.cache_clear()
    monkeypatch.setattr(trial, "_FALLBACKS", [])
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    study, ids = _study(url, "s")
    try:
        with caplog.at_level("WARNING", logger="retarget_lab"):
            write_trials(study._storage, *trial_rows(ids))
            write_trials(study._storage, [(ids[0], 40, 1.0)], [])
    finally:
        private._rdb_models.cache_clear()
    assert [r.getMessage()[:40] for r in caplog.records] == ["batched Optuna writes failed (Unsupporte"]
    assert "trial_user_attributes has columns" in caplog.records[0].getMessage()
    stored = stored_trials(study)
    assert all(len(v) == 4 + (k == 0) and len(u) == 3 for k, (v, u) in enumerate(stored))


def test_the_journal_check_refuses_records_unlike_optunas(monkeypatch) -> None:
    import retarget_lab.sweep.optuna_private as private

    private._check_journal.cache_clear()
    monkeypatch.setattr(private, "_journal_records", lambda storage, values, attrs: [{"op_code": 99}])
    try:
        with pytest.raises(private.Unsupported, match="journal records differ from Optuna's"):
            private._check_journal()
    finally:
        private._check_journal.cache_clear()


def _templates(n: int) -> list[optuna.trial.FrozenTrial]:
    dists = {
        "x": optuna.distributions.FloatDistribution(0, 1),
        "net": optuna.distributions.CategoricalDistribution(["a", "b"]),
    }
    running = optuna.trial.TrialState.RUNNING
    return [
        optuna.trial.create_trial(
            state=running, params={"x": k / n, "net": "ab"[k % 2]}, distributions=dists, user_attrs={"owner": f"h:{k}"}
        )
        for k in range(n)
    ]


def _journal_with_a_foreign_trial(path: Path) -> tuple[JournalStorage, JournalStorage, int]:
    """A journal, a second sweeper's view of it (another worker id) that created a trial first, the study id."""
    storage = JournalStorage(JournalFileBackend(str(path)))
    study_id = storage.create_new_study([optuna.study.StudyDirection.MINIMIZE], "s")
    other = JournalStorage(JournalFileBackend(str(path)))
    other.create_new_trial(study_id)
    return storage, other, study_id


def test_batched_trial_creation_is_one_append_and_stores_what_create_new_trial_stores(tmp_path: Path) -> None:
    """The sweeper's ask of a batch of grid points (`create_trials`): on a journal file one append, the same
    trials as one `create_new_trial` each, with the right ids although another process created trials before."""
    from retarget_lab.sweep.trial import create_trials

    ours, other, study_id = _journal_with_a_foreign_trial(tmp_path / "ours.log")
    appends, append = [], ours._backend.append_logs
    ours._backend.append_logs = lambda logs: (appends.append(len(logs)), append(logs))
    ids = create_trials(ours, study_id, _templates(5))
    ours._backend.append_logs = append
    other.create_new_trial(study_id)
    theirs, other, study_id = _journal_with_a_foreign_trial(tmp_path / "theirs.log")
    expected = [theirs.create_new_trial(study_id, template_trial=t) for t in _templates(5)]
    other.create_new_trial(study_id)
    assert appends == [5] and ids == expected == [1, 2, 3, 4, 5]
    reread = [JournalStorage(JournalFileBackend(str(tmp_path / f"{n}.log"))) for n in ("ours", "theirs")]
    a, b = ([(t.number, t.state, t.params, t.distributions, t.user_attrs) for t in s.get_all_trials(0)] for s in reread)
    assert a == b and len(a) == 7 and a[1][2] == {"x": 0.0, "net": "a"}


def test_trial_creation_falls_back_to_create_new_trial(tmp_path: Path, monkeypatch) -> None:
    import retarget_lab.sweep.optuna_private as private
    from retarget_lab.sweep.trial import create_trials

    private._check_create.cache_clear()
    monkeypatch.setattr(private, "_create_record", lambda storage, study_id, template: {"op_code": 99})
    try:
        storage = JournalStorage(JournalFileBackend(str(tmp_path / "j.log")))
        study_id = storage.create_new_study([optuna.study.StudyDirection.MINIMIZE], "s")
        assert create_trials(storage, study_id, _templates(3)) == [0, 1, 2]
        assert [t.params["x"] for t in storage.get_all_trials(study_id)] == [0.0, 1 / 3, 2 / 3]
    finally:
        private._check_create.cache_clear()
