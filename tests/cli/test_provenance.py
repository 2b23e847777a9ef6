"""Provenance: every run's metrics.json and every sweep's study say which code, environment and data produced
them; `retarget-lab --version` and `--help` are retarget_lab's own."""

import json
import platform
import subprocess
from importlib import metadata

import numpy as np
import optuna
import pytest
from helpers import BIN, ROOT, run_cli

import retarget_lab
from retarget_lab.data.embedded import make_session
from retarget_lab.experiments.provenance import PACKAGES, data_fingerprint, git_state, session_fingerprint


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True, check=True).stdout.strip()


def _check_code_and_environment(record: dict) -> None:
    assert record["retarget_lab"] == retarget_lab.__version__ == metadata.version("retarget-lab")
    assert record["python"] == platform.python_version()
    assert record["packages"] == {name: metadata.version(name) for name in PACKAGES}
    if (ROOT / ".git").exists():  # a checkout (CI's fresh clone too): the commit it is at, and whether it is dirty
        assert record["git"] == {
            "commit": _git("rev-parse", "HEAD"),
            "dirty": bool(_git("status", "--porcelain", "--untracked-files=no")),
        }


@pytest.mark.slow
def test_run_records_code_environment_and_data(tmp_path):
    done = run_cli("retarget-lab", "hydra.run.dir=run", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    record = json.loads((tmp_path / "run" / "metrics.json").read_text())["provenance"]
    _check_code_and_environment(record)
    # the child process hashed the same arrays this one builds from the same config
    assert record["data"] == {"session": "synthetic-0", "sha256": session_fingerprint(make_session(seed=0))}


def test_session_fingerprint_sees_one_changed_number():
    session = make_session(seed=0)
    before = session_fingerprint(session)
    assert session_fingerprint(session) == before and len(before) == 64
    other = make_session(seed=0)
    take = next(iter(other.takes))
    other.takes[take][5, 3, 1] = np.nextafter(other.takes[take][5, 3, 1], np.inf)
    assert session_fingerprint(other) != before
    relabelled = make_session(seed=0)
    relabelled.labels.iloc[0, -1] = 0.5 if relabelled.labels.iloc[0, -1] != 0.5 else 0.25
    assert session_fingerprint(relabelled) != before


def test_data_fingerprint_hashes_the_files_a_config_names(tmp_path):
    folder = tmp_path / "session"
    (folder / "takes").mkdir(parents=True)
    (folder / "takes" / "a.c3d").write_bytes(b"one")
    config = {"_target_": "retarget_lab.io.load_session", "path": str(folder)}
    first = data_fingerprint(config)
    assert data_fingerprint(config) == first
    (folder / "takes" / "a.c3d").write_bytes(b"two")
    assert data_fingerprint(config) != first
    packed = {"_target_": "retarget_lab.data.rig_session.load_rig_session", "rig": "ict", "curves": "alex_rom_3"}
    assert data_fingerprint(packed) != data_fingerprint(packed | {"seed": 1})


def test_git_state_of_the_checkout():
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    state = git_state()
    assert state is not None and len(state["commit"]) == 40 and isinstance(state["dirty"], bool)


@pytest.mark.slow
def test_study_records_provenance_at_creation_and_at_each_sweep(tmp_path):
    args = ["-m", "+sweeps=rbf_kernels", "hydra.sweep.dir=sweep"]
    done = run_cli("retarget-lab", *args, "hydra.sweeper.n_trials=1", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    storage = f"sqlite:///{tmp_path / 'sweep' / 'optuna.db'}"
    attrs = optuna.load_study(study_name="rbf_kernels", storage=storage).user_attrs
    created = attrs["provenance"]
    _check_code_and_environment(created)
    assert created["data"]["config"]["_target_"] == "retarget_lab.data.embedded.make_session"
    assert created["data"]["sha256"] == data_fingerprint(created["data"]["config"])
    assert attrs["provenance_last"] == created
    done = run_cli("retarget-lab", *args, "hydra.sweeper.n_trials=2", cwd=tmp_path)  # resume: one more trial
    assert done.returncode == 0, done.stderr[-3000:]
    attrs = optuna.load_study(study_name="rbf_kernels", storage=storage).user_attrs
    assert attrs["provenance"] == created and attrs["provenance_last"]["time"] >= created["time"]


def test_version_and_help(tmp_path):
    done = run_cli("retarget-lab", "--version", cwd=tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == f"retarget-lab {retarget_lab.__version__}"
    (tmp_path / "mine" / "sweeps").mkdir(parents=True)
    (tmp_path / "mine" / "sweeps" / "my_grid.yaml").write_text("# @package _global_\n# My own grid.\nseed: 1\n")
    done = run_cli("retarget-lab", "--help", "--config-dir", "mine", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    text = done.stdout
    assert text.startswith(f"retarget-lab {retarget_lab.__version__}:") and "powered by Hydra" not in text
    assert "  data: embedded*, rig, session" in text and "  model: ann, blendfit, gp, krr, rbfi, rbfn*" in text
    for path in sorted((ROOT / "sweeps").rglob("*.yaml")):
        first = next(
            line[1:].strip()
            for line in path.read_text().splitlines()
            if line.startswith("#") and "@package" not in line
        )
        name = path.relative_to(ROOT / "sweeps").with_suffix("").as_posix()
        rows = [line.split(maxsplit=1) for line in text.splitlines()]
        assert [name, first] in rows, name
    assert "my_grid" in text and "My own grid." in text
    for command in ("report", "retarget", "preview", "export-session", "compare", "suggest-poses"):
        command = f"retarget-lab-{command}"
        assert f"  {command}" in text, command


def test_help_into_a_closed_pipe_is_quiet():
    """`retarget-lab --help | head -1`: the reader leaves early; the command stops without a traceback."""
    done = subprocess.run(
        f"'{BIN / 'retarget-lab'}' --help | head -1", shell=True, capture_output=True, text=True, timeout=120
    )
    assert done.stdout.startswith("retarget-lab ") and done.stderr == "", done.stderr
