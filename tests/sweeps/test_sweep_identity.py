"""Sweep identity: a re-run with another configuration never reuses the stored study silently (exit 2 naming
the keys), the same configuration resumes, and `hydra.sweeper.resume=force` adds to it. (A killed sweep resumes:
tests/reliability/test_reliability_sweeps.py.)

The real `retarget-lab -m` on a 2-point grid of RBFNs without a shape search (well under a second a trial).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import optuna
import pytest
from helpers import ROOT

from retarget_lab.sweep.identity import differences, fingerprint, identity

BIN = Path(sys.executable).parent
GRID = [
    "hydra/sweeper=retarget_optuna",
    "hydra.sweeper.sampler.type=grid",
    "hydra.sweeper.study_name=id",
    "model.kernel=choice(linear,cubic)",
    "model.shape_search=false",
]

optuna.logging.set_verbosity(optuna.logging.WARNING)


def sweep(sweep_dir: Path, *args: str, wait: bool = True):
    command = [str(BIN / "retarget-lab"), "-m", f"hydra.sweep.dir={sweep_dir}", *GRID, *args]
    if not wait:
        return subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)


def study(sweep_dir: Path) -> optuna.Study:
    return optuna.load_study(study_name="id", storage=f"sqlite:///{sweep_dir / 'optuna.db'}")


def test_identity_drops_swept_hydra_and_per_job_keys() -> None:
    config = {
        "data": {"seed": 0, "noise_mm": 0.2},
        "model": {"kernel": "linear", "smooth": 0.0},
        "trial": {"storage": "sqlite:///x", "study": "s", "id": 3, "batch": None, "workers": 2, "report_every": 10},
        "hydra": {"sweep": {"dir": "multirun/x"}},
    }
    ident = identity(config, ["model.kernel"], "trial")
    assert ident == {"data.seed": 0, "data.noise_mm": 0.2, "model.smooth": 0.0, "trial.report_every": 10}
    moved = identity(
        {**config, "hydra": {"sweep": {"dir": "elsewhere"}}, "trial": {**config["trial"], "id": 9}},
        ["model.kernel"],
        "trial",
    )
    assert fingerprint(moved) == fingerprint(ident)
    changed = identity({**config, "data": {"seed": 1, "noise_mm": 0.2}}, ["model.kernel"], "trial")
    assert fingerprint(changed) != fingerprint(ident)
    assert differences(ident, changed) == ["data.seed 0 -> 1"]
    assert differences(ident, {**ident, "extra": [1]}) == ["extra (absent) -> [1]"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 2-trial sweep (seed 0); tests that must not change it copy nothing: a refusal writes nothing."""
    sweep_dir = tmp_path_factory.mktemp("identity") / "sweep"
    result = sweep(sweep_dir)
    assert result.returncode == 0, result.stderr[-3000:]
    return sweep_dir


@pytest.mark.slow
@pytest.mark.parametrize(
    ("override", "key", "change"),
    [
        ("data.seed=1", "data.seed", "data.seed 0 -> 1"),
        ("model.smooth=0.5", "model.smooth", "model.smooth 0.0 -> 0.5"),
        ("preprocess.whiten=false", "preprocess.whiten", "preprocess.whiten true -> false"),
    ],
)
def test_another_configuration_is_refused(finished: Path, override: str, key: str, change: str) -> None:
    before = (finished / "optuna.db").read_bytes()
    result = sweep(finished, override)
    assert result.returncode == 2, result.stderr[-3000:]
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"error: {key}: differs from the configuration of study 'id' in sqlite:///")
    assert f"({change})" in lines[0]
    assert "hydra.sweeper.resume=force" in lines[0] and "hydra.sweep.dir" in lines[0]
    assert (finished / "optuna.db").read_bytes() == before  # nothing stored, nothing launched
    assert len(study(finished).trials) == 2


@pytest.mark.slow
def test_the_same_configuration_resumes(finished: Path) -> None:
    result = sweep(finished, "hydra.sweeper.n_trials=2")  # hydra.* settings are not part of the identity
    assert result.returncode == 0, result.stderr[-3000:]
    assert "2/2 trials done or running, 0 to go" in result.stderr
    assert len(study(finished).trials) == 2


@pytest.mark.slow
def test_force_adds_to_the_study_and_stores_the_new_configuration(tmp_path: Path) -> None:
    sweep_dir = tmp_path / "sweep"
    assert sweep(sweep_dir, "hydra.sweeper.n_trials=1").returncode == 0
    old = study(sweep_dir).user_attrs["fingerprint"]
    result = sweep(sweep_dir, "data.seed=1", "hydra.sweeper.resume=force")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "hydra.sweeper.resume=force: adding to study 'id' run with data.seed 0 -> 1" in result.stderr
    stored = study(sweep_dir)
    assert len(stored.trials) == 2 and stored.user_attrs["fingerprint"] != old
    assert stored.user_attrs["config"]["data.seed"] == 1
    assert sweep(sweep_dir, "data.seed=1").returncode == 0  # the stored configuration is now seed 1's
