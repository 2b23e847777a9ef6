"""The ecosystem's spellings: a lightning-hydra-template sweep file (sampler `_target_`, `storage: null`,
`study_name: null`, `hydra.mode: MULTIRUN`), storages as Optuna spells them, and optuna-dashboard reading a
finished sweep's storage over HTTP."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import optuna
import pytest
import yaml
from helpers import ROOT
from optuna.storages.journal import JournalFileBackend, JournalStorage
from optuna.trial import TrialState

APP = ROOT / "tests" / "sweeper_app" / "app.py"
BIN = Path(sys.executable).parent

# As lightning-hydra-template's configs/hparams_search/mnist_optuna.yaml writes it (our params).
LIGHTNING = """\
# @package _global_
hydra:
  mode: "MULTIRUN"
  sweeper:
    storage: null
    study_name: null
    n_jobs: 1
    direction: minimize
    n_trials: 4
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 1234
      n_startup_trials: 10
    params:
      x: interval(0.0, 4.0)
      opt: choice(adam, sgd)
"""

optuna.logging.set_verbosity(optuna.logging.WARNING)


def toy(cwd: Path, *args: str, multirun: bool = True) -> subprocess.CompletedProcess:
    command = [sys.executable, str(APP), *(["-m"] if multirun else []), f"hydra.sweep.dir={cwd / 'sweep'}", *args]
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=300)


def ok(result: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    return result


def job_params(sweep_dir: Path) -> list[list[str]]:
    """Each job's swept overrides, from its .hydra/overrides.yaml, in trial order."""
    jobs = sorted((p for p in sweep_dir.iterdir() if p.is_dir()), key=lambda p: int(p.name))
    overrides = [yaml.safe_load((job / ".hydra" / "overrides.yaml").read_text()) for job in jobs]
    return [[o for o in job if o.startswith(("x=", "opt="))] for job in overrides]


@pytest.mark.slow
def test_a_lightning_template_sweep_file_runs_without_dash_m(tmp_path: Path) -> None:
    (tmp_path / "hparams_search").mkdir()
    (tmp_path / "hparams_search" / "toy_optuna.yaml").write_text(LIGHTNING)
    args = [f"hydra.searchpath=[file://{tmp_path}]", "+hparams_search=toy_optuna"]
    runs = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        result = ok(toy(tmp_path / name, *args, multirun=False))  # no -m: hydra.mode: MULTIRUN sweeps anyway
        sweep = tmp_path / name / "sweep"
        assert f"study 'app' in {sweep / 'optuna.journal'}:" in result.stderr  # study_name null: the job name;
        # storage null: a journal in the sweep dir (hydra-optuna-sweeper's memory would leave nothing to report)
        assert result.stderr.splitlines()[-1].startswith("trials 4/4 done, 0 running, 0 failed, 0 pruned | best ")
        runs.append(job_params(tmp_path / name / "sweep"))
    assert len(runs[0]) == 4 and runs[0] == runs[1]  # TPESampler(seed=1234): the same draws


@pytest.mark.slow
def test_sampler_target_grid_and_bruteforce_visit_every_point(tmp_path: Path) -> None:
    for name in ("GridSampler", "BruteForceSampler"):
        (tmp_path / name).mkdir()
        target = f"+hydra.sweeper.sampler._target_=optuna.samplers.{name}"
        ok(toy(tmp_path / name, "x=range(0, 3)", "opt=adam,sgd", target, "hydra.sweeper.n_trials=50"))
        study = optuna.load_study(study_name="app", storage=f"sqlite:///{tmp_path / name / 'sweep' / 'optuna.db'}")
        points = sorted((t.params["x"], t.params["opt"]) for t in study.trials)
        assert points == [(x, o) for x in range(3) for o in ("adam", "sgd")]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["study.log", "study.journal"])
def test_a_plain_path_ending_log_or_journal_is_a_journal_file(tmp_path: Path, name: str) -> None:
    ok(toy(tmp_path, "x=interval(0, 4)", "hydra.sweeper.n_trials=2", f"hydra.sweeper.storage={tmp_path / name}"))
    study = optuna.load_study(study_name="app", storage=JournalStorage(JournalFileBackend(str(tmp_path / name))))
    assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 2


def test_a_storage_optuna_cannot_read_is_one_line(tmp_path: Path) -> None:
    result = toy(tmp_path, "x=interval(0, 4)", f"hydra.sweeper.storage={tmp_path / 'study.txt'}")
    assert result.returncode == 2
    assert result.stderr.strip() == (
        f"error: hydra.sweeper.storage: '{tmp_path / 'study.txt'}' is neither a database URL (sqlite:///PATH, "
        "postgresql://...) nor a journal file (a path ending in .log or .journal)"
    )


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["journal", "sqlite"])
def test_optuna_dashboard_reads_a_finished_sweep(tmp_path: Path, kind: str) -> None:
    """optuna-dashboard (a dev dependency) on 127.0.0.1 against the storage as the sweep's first line names it."""
    storage = str(tmp_path / "optuna.journal") if kind == "journal" else f"sqlite:///{tmp_path / 'optuna.db'}"
    result = ok(toy(tmp_path, "x=interval(0, 4)", "hydra.sweeper.n_trials=2", f"hydra.sweeper.storage={storage}"))
    assert result.stderr.splitlines()[0].startswith(f"study 'app' in {storage}: ")
    port = free_port()
    server = subprocess.Popen(
        [str(BIN / "optuna-dashboard"), storage, "--host", "127.0.0.1", "--port", str(port), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline, studies = time.monotonic() + 60, None
        while time.monotonic() < deadline and server.poll() is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/studies", timeout=5) as response:
                    studies = json.load(response)["study_summaries"]
                break
            except OSError:  # not listening yet
                time.sleep(0.3)
        assert studies is not None, server.stderr.read().decode()[-2000:] if server.poll() is not None else "timeout"
        assert [s["study_name"] for s in studies] == ["app"]
    finally:
        os.kill(server.pid, signal.SIGTERM)
        server.wait(timeout=30)


@pytest.mark.parametrize(
    "sampler, attr, expected",
    [
        ({"_target_": "optuna.samplers.CmaEsSampler", "n_startup_trials": 10}, "_n_startup_trials", 10),
        ({"_target_": "optuna.samplers.CmaEsSampler"}, "_n_startup_trials", 1),  # CmaEs's own default
        ({"_target_": "optuna.samplers.TPESampler", "n_startup_trials": 10}, "_n_startup_trials", 10),
        ({"type": "tpe"}, "_n_startup_trials", 10),  # the type form: SamplerConf's defaults
        ({}, "_n_startup_trials", 10),
    ],
)
def test_a_target_sampler_gets_exactly_the_keys_given(sampler, attr, expected) -> None:
    """Composed as Hydra composes hydra.sweeper: a key the file gives reaches the class even when its value
    equals one of SamplerConf's defaults, and nothing of SamplerConf is merged into a `_target_` sampler."""
    from omegaconf import OmegaConf

    from hydra_plugins.retarget_lab_sweeper._study import make_sampler
    from hydra_plugins.retarget_lab_sweeper.config import RetargetOptunaSweeperConf

    conf = OmegaConf.merge(OmegaConf.structured(RetargetOptunaSweeperConf), {"sampler": sampler})
    built, _ = make_sampler(OmegaConf.to_container(conf.sampler))
    assert getattr(built, attr) == expected
