"""hydra.sweeper.callbacks built from `_target_` entries (retarget_lab.sweep.callbacks), a failing callback that
does not stop the sweep, and the journal lock chosen by $RETARGET_LAB_JOURNAL_LOCK (hydra.sweeper.journal_lock):
real Optuna journal files and locks, in process (the sweeps through `retarget-lab -m` are in
tests/integration/test_mlflow.py and test_cluster_hpc.py)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import optuna
import pytest
from optuna.storages.journal import JournalFileOpenLock, JournalFileSymlinkLock

from retarget_lab.errors import RetargetError
from retarget_lab.sweep import trial as trial_module
from retarget_lab.sweep.callbacks import Callbacks, make_callbacks
from retarget_lab.sweep.journal import LOCK_ENV, journal_lock, repair_torn_tail

optuna.logging.set_verbosity(optuna.logging.WARNING)
SEEN: list[tuple[str, int, str]] = []


def record(study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
    SEEN.append((study.study_name, trial.number, trial.state.name))


class Recorder:
    def __init__(self, label: str = "r", sweep_dir: str | None = None) -> None:
        self.label, self.sweep_dir = label, sweep_dir

    def __call__(self, study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        SEEN.append((self.label, trial.number, str(self.sweep_dir)))


class Broken:
    def __call__(self, study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        raise ConnectionError("tracking server at 127.0.0.1:1 refused")


HERE = __name__


@pytest.mark.parametrize(
    ("specs", "where", "problem"),
    [
        ("mlflow", "hydra.sweeper.callbacks", "must be a list"),
        ({"_target_": f"{HERE}.Recorder"}, "hydra.sweeper.callbacks", "must be a list"),
        ([{"label": "x"}], "hydra.sweeper.callbacks[0]", "must be a mapping with a _target_"),
        ([{"_target_": f"{HERE}.Recorder"}, 3], "hydra.sweeper.callbacks[1]", "must be a mapping with a _target_"),
        ([{"_target_": "no_such_module.Thing"}], "hydra.sweeper.callbacks[0]._target_", "cannot import"),
        ([{"_target_": f"{HERE}.Nothing"}], "hydra.sweeper.callbacks[0]._target_", "cannot import"),
        ([{"_target_": f"{HERE}.HERE"}], "hydra.sweeper.callbacks[0]._target_", "is not a class or function"),
        ([{"_target_": f"{HERE}.record", "x": 1}], "hydra.sweeper.callbacks[0]", "is a function: it takes no keys"),
        ([{"_target_": f"{HERE}.Recorder", "colour": 1}], "hydra.sweeper.callbacks[0]", "TypeError"),
    ],
)
def test_a_bad_callback_entry_names_it(specs, where: str, problem: str) -> None:
    with pytest.raises(RetargetError) as err:
        make_callbacks(specs, "/sweep")
    assert err.value.where == where and problem in err.value.problem


def test_callbacks_are_called_with_each_told_trial_and_a_failing_one_warns_once(tmp_path: Path) -> None:
    specs = [
        {"_target_": f"{HERE}.record"},
        {"_target_": f"{HERE}.Recorder", "label": "a"},
        {"_target_": f"{HERE}.Broken"},
    ]
    callbacks = Callbacks(make_callbacks(specs, tmp_path))
    study = optuna.create_study(study_name="cb")
    said: list[str] = []
    SEEN.clear()
    for value in (1.0, 2.0):
        trial = study.ask()
        study.tell(trial, value)
        callbacks.told(study, study._storage, trial._trial_id, said.append)
    assert SEEN == [("cb", 0, "COMPLETE"), ("a", 0, str(tmp_path)), ("cb", 1, "COMPLETE"), ("a", 1, str(tmp_path))]
    assert len(said) == 1 and said[0].startswith("warning: hydra.sweeper.callbacks[2]: failed on trial #0 (")
    assert "ConnectionError: tracking server at 127.0.0.1:1 refused" in said[0]
    assert [t.state.name for t in study.get_trials()] == ["COMPLETE", "COMPLETE"]  # the trials stay told


def test_the_journal_lock_is_the_one_the_key_names(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "s.journal"
    monkeypatch.delenv(LOCK_ENV, raising=False)
    assert isinstance(journal_lock(path), JournalFileSymlinkLock)  # Optuna's default
    for kind, cls in (("symlink", JournalFileSymlinkLock), ("open", JournalFileOpenLock)):
        monkeypatch.setenv(LOCK_ENV, kind)
        assert type(journal_lock(path)) is cls
    for bad in ("flock", "OPEN", "nfs"):
        monkeypatch.setenv(LOCK_ENV, bad)
        with pytest.raises(RetargetError) as err:
            journal_lock(path)
        assert err.value.where == LOCK_ENV and "choose from symlink, open" in err.value.problem


def test_a_study_on_the_open_lock_is_written_and_read_back(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(LOCK_ENV, "open")
    url = str(tmp_path / "open.journal")
    trial_module._open_storage.cache_clear()
    storage = trial_module.open_storage(url)
    assert isinstance(storage._backend._lock, JournalFileOpenLock)
    study = optuna.create_study(study_name="o", storage=storage)
    study.optimize(lambda t: t.suggest_float("x", 0, 1), n_trials=3)
    trial_module._open_storage.cache_clear()
    assert len(optuna.load_study(study_name="o", storage=trial_module.open_storage(url)).trials) == 3
    assert not Path(f"{url}.lock").exists()  # released
    trial_module._open_storage.cache_clear()


def test_the_two_locks_exclude_each_other(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Both create `<journal>.lock`: a process on the other kind waits (a sweep whose jobs got another lock is
    still serialised), and so does the torn-tail repair, which takes the key's lock."""
    path = str(tmp_path / "x.journal")
    Path(path).write_text("")
    for held, other in ((JournalFileSymlinkLock, JournalFileOpenLock), (JournalFileOpenLock, JournalFileSymlinkLock)):
        first = held(path)
        assert first.acquire()
        got = threading.Event()

        def take(cls=other, got=got) -> None:
            lock = cls(path)
            lock.acquire()
            got.set()
            lock.release()

        waiter = threading.Thread(target=take, daemon=True)
        waiter.start()
        time.sleep(0.6)
        assert not got.is_set()  # waits while the other kind holds it
        first.release()
        assert got.wait(10)
        waiter.join(10)
    Path(path).write_bytes(b'{"op_code": 0}\n{"op_co')  # the repair under the open lock
    monkeypatch.setenv(LOCK_ENV, "open")
    assert "torn" in repair_torn_tail(path) and Path(path).read_bytes() == b'{"op_code": 0}\n'


def test_a_sweeper_job_ties_its_slurm_jobs_and_a_bad_id_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    launcher = pytest.importorskip("hydra_plugins.retarget_lab_sweeper.slurm_launcher")
    if launcher.SlurmLauncher is None:
        pytest.skip("hydra-submitit-launcher is not installed (the [cluster] extra)")
    monkeypatch.delenv(launcher.SWEEP_JOB_ENV, raising=False)
    assert launcher._tied({"setup": ["a"]}) == {"setup": ["a"]}  # on a login node: as configured
    for parent in ("17", "123456"):
        monkeypatch.setenv(launcher.SWEEP_JOB_ENV, parent)
        tied = launcher._tied({"setup": ["source venv/bin/activate"], "name": "app"})
        assert tied["name"] == f"rl-sweep-{parent}" and tied["comment"] == f"retarget-lab sweep {parent}"
        assert tied["setup"][1:] == ["source venv/bin/activate"]  # the watchdog first: a user line may block
        assert f"scontrol show job -o {parent} " in tied["setup"][0] and tied["setup"][0].endswith("&")
    for bad in ("17; rm -rf ~", "abc", "-1"):
        monkeypatch.setenv(launcher.SWEEP_JOB_ENV, bad)
        with pytest.raises(RetargetError) as err:
            launcher._tied({})
        assert err.value.where == launcher.SWEEP_JOB_ENV


def test_the_sweep_job_script_outside_sbatch_is_one_line(tmp_path: Path) -> None:
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if not k.startswith("SLURM_")}
    script = Path(__file__).resolve().parents[2] / "scripts" / "sweep_job.sh"
    done = subprocess.run(["bash", str(script), "-m"], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert done.returncode == 2 and done.stderr.splitlines() == [
        "error: scripts/sweep_job.sh: run it with sbatch (it is the sweeper's SLURM job)"
    ]
