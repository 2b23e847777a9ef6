"""A journal storage whose last record is torn (a crash or a full disk mid-append): the project's open_storage
backs the file up, cuts the torn tail with a one-line warning naming the bytes dropped, and the study opens with
every whole record's trials intact; appending and re-reading then work. Damage in the middle is refused.

Real journal files written by Optuna's JournalFileBackend, torn by hand in many ways."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
from optuna.storages import JournalStorage
from optuna.storages.journal import JournalFileBackend
from optuna.trial import TrialState

from retarget_lab.errors import RetargetError
from retarget_lab.sweep.journal import repair_torn_tail
from retarget_lab.sweep.trial import open_storage

optuna.logging.set_verbosity(optuna.logging.WARNING)
BIN = Path(sys.executable).parent


def journal_with_trials(path: Path, n: int = 4) -> list[tuple]:
    """A study 's' of n finished trials (params, intermediate values, a user attr); what they are."""
    study = optuna.create_study(study_name="s", storage=JournalStorage(JournalFileBackend(str(path))))

    def objective(trial: optuna.Trial) -> float:
        x = trial.suggest_float("x", 0, 1)
        for step in range(3):
            trial.report(x * step, step)
        trial.set_user_attr("note", "ok")
        return x

    study.optimize(objective, n_trials=n)
    return summary(path)


def summary(path: Path) -> list[tuple]:
    study = optuna.load_study(study_name="s", storage=JournalStorage(JournalFileBackend(str(path))))
    return [(t.number, t.state, t.params, t.value, t.intermediate_values, t.user_attrs) for t in study.trials]


def last_line_start(data: bytes) -> int:
    return data.rstrip(b"\n").rfind(b"\n") + 1


def tears(data: bytes) -> dict[str, tuple[bytes, int]]:
    """name -> (the torn file's bytes, how many bytes the repair must drop)."""
    start = last_line_start(data)
    record = len(data) - start  # the last whole record, newline included
    out = {f"cut {k} bytes into the last record": (data[: start + k], k) for k in (1, 7, record // 2, record - 2)}
    out["the last record without its newline"] = (data[:-1], record - 1)
    half_char = '{"op_code":5,"trial_id":0,"user_attr":{"n":"日本'.encode()[:-1]  # half of a 3-byte character
    out["half a multi-byte character"] = (data + half_char, len(half_char))
    out["half a multi-byte character, then a newline"] = (data + half_char + b"\n", len(half_char) + 1)
    out["a trailing garbage line"] = (data + b"garbage\n", 8)
    out["NUL bytes after a crash"] = (data + b"\0" * 4096, 4096)
    out["an unclosed object line"] = (data + b'{"op_code": 1,\n', 15)
    return out


@pytest.fixture(scope="module")
def whole(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, list[tuple]]:
    path = tmp_path_factory.mktemp("journal") / "whole.journal"
    trials = journal_with_trials(path)
    return path.read_bytes(), trials


@pytest.mark.parametrize("tear", list(tears(b"{}\n{}\n")))
def test_a_torn_tail_is_cut_backed_up_and_the_study_resumes(
    tmp_path: Path, whole: tuple[bytes, list[tuple]], tear: str, capsys: pytest.CaptureFixture
) -> None:
    data, trials = whole
    torn, dropped = tears(data)[tear]
    path = tmp_path / "optuna.journal"
    path.write_bytes(torn)
    storage = open_storage(str(path))
    warning = capsys.readouterr().err.strip().splitlines()
    assert len(warning) == 1 and warning[0].startswith(f"warning: {path}: its last record was torn")
    assert f"dropped {dropped} bytes" in warning[0]
    backups = list(tmp_path.glob("optuna.journal.torn-*"))
    assert len(backups) == 1 and backups[0].read_bytes() == torn and backups[0].name in warning[0]
    assert path.read_bytes() == torn[: len(torn) - dropped]
    kept = trials if dropped <= len(torn) - len(data) else trials[:-1]  # a cut last record may end one trial
    study = optuna.load_study(study_name="s", storage=storage)
    assert [(t.number, t.params, t.value) for t in study.trials if t.state == TrialState.COMPLETE] == [
        (n, p, v) for n, state, p, v, *_ in kept if state == TrialState.COMPLETE
    ]
    if kept == trials:
        assert summary(path) == trials  # every stored record intact
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=2)  # the resume appends ...
    again = summary(path)  # ... and a fresh reader replays it all (before: JSONDecodeError)
    assert len(again) == len(trials) + 2 and again[: len(kept) - 1] == kept[: len(kept) - 1]
    assert repair_torn_tail(path) is None  # whole now: nothing to do


def test_an_append_in_flight_is_not_a_tear(tmp_path: Path, whole: tuple[bytes, list[tuple]]) -> None:
    """A writer holding Optuna's journal lock, half-way through its append: the repair waits for the lock and
    then finds the record whole; nothing is cut, no backup."""
    import threading

    from optuna.storages.journal import JournalFileSymlinkLock

    path = tmp_path / "optuna.journal"
    record = whole[0][last_line_start(whole[0]) :]
    path.write_bytes(whole[0])
    lock = JournalFileSymlinkLock(str(path))
    lock.acquire()
    with open(path, "ab") as f:
        f.write(record[:5])
        f.flush()
        outcome: list = []
        repair = threading.Thread(target=lambda: outcome.append(repair_torn_tail(path)))
        repair.start()
        repair.join(0.5)
        assert repair.is_alive()  # waiting for the writer's lock
        f.write(record[5:])
    lock.release()
    repair.join(30)
    assert outcome == [None] and path.read_bytes() == whole[0] + record and not list(tmp_path.glob("*.torn-*"))


def test_a_whole_journal_is_left_alone(tmp_path: Path, whole: tuple[bytes, list[tuple]]) -> None:
    path = tmp_path / "optuna.journal"
    path.write_bytes(whole[0])
    assert repair_torn_tail(path) is None and path.read_bytes() == whole[0]
    assert not list(tmp_path.glob("*.torn-*"))


@pytest.mark.parametrize("where", [0, 2, -2])
@pytest.mark.parametrize("damage", ["cut short", "garbage"])
def test_damage_in_the_middle_is_refused_and_nothing_changes(
    tmp_path: Path, whole: tuple[bytes, list[tuple]], where: int, damage: str
) -> None:
    lines = whole[0].splitlines(keepends=True)
    lines[where] = lines[where][: len(lines[where]) // 2] + b"\n" if damage == "cut short" else b"#garbage\n"
    path = tmp_path / "optuna.journal"
    path.write_bytes(b"".join(lines))
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    with pytest.raises(RetargetError, match=r"is not a whole JSON record, and records follow it: not a torn tail"):
        open_storage(str(path))
    assert hashlib.sha256(path.read_bytes()).hexdigest() == digest and not list(tmp_path.glob("*.torn-*"))


@pytest.mark.slow
def test_a_sweep_resumes_from_a_torn_journal(tmp_path: Path) -> None:
    """The real sweeper: 2 points of a grid of 3 into a journal, its last record torn mid-line, then the same sweep
    for all 3: one warning line, no traceback, the grid complete, each point once."""
    journal = tmp_path / "store" / "optuna.journal"
    args = [
        str(BIN / "retarget-lab"),
        "-m",
        "hydra/sweeper=retarget_optuna",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
        "model=ann",
        "region=eyes",
        "model.epochs=10",
        "model.learning_rate=choice(0.01,0.02,0.05)",
        "hydra.sweeper.sampler.type=grid",
        f"hydra.sweeper.storage={journal}",
    ]
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    first = subprocess.run([*args, "hydra.sweeper.n_trials=2"], env=env, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr[-3000:]
    data = journal.read_bytes()
    journal.write_bytes(data[: last_line_start(data) + 5])  # torn 5 bytes into the last record
    result = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr[-3000:]
    warnings = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "its last record was torn" in warnings[0] and "dropped 5 bytes" in warnings[0]
    study = optuna.load_study(study_name="app", storage=JournalStorage(JournalFileBackend(str(journal))))
    done = [t for t in study.trials if t.state == TrialState.COMPLETE and "discarded" not in t.user_attrs]
    assert sorted(t.params["model.learning_rate"] for t in done) == [0.01, 0.02, 0.05]
    assert not [t for t in study.trials if t.state == TrialState.RUNNING]
