"""Secrets: a password in the storage URL is masked in every message and log and never written to a job's
config (.hydra/*.yaml, config.json), multirun.yaml or the study; the URL may come from $RETARGET_LAB_STORAGE.

The password-protected storage is SQLite behind a dialect that checks the password (tests/fixtures/sqlitepw.py),
so the real app runs a real sweep whose jobs can only reach the study with the full URL."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
from helpers import ROOT, run_cli
from optuna.trial import TrialState

from retarget_lab.errors import RetargetError
from retarget_lab.sweep.trial import mask_url, scrub, unmask_url

FIXTURES = ROOT / "tests" / "fixtures"
PASSWORD = "hunter2"
# The real app's entry point, in a process that knows the sqlitepw dialect.
MAIN = "import sys, sqlitepw; from retarget_lab.cli.app import main; main()"
GRID = [
    "hydra/sweeper=retarget_optuna",
    "hydra.sweeper.sampler.type=grid",
    "model.kernel=choice(linear,cubic)",
    "model.shape_search=false",
    "hydra.sweeper.study_name=secret",
]


def app(cwd: Path, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    full_env = {**os.environ, "PYTHONPATH": str(FIXTURES), **(env or {})}
    command = [sys.executable, "-c", MAIN, "-m", f"hydra.sweep.dir={cwd / 'sweep'}", *GRID, *args]
    return subprocess.run(command, cwd=cwd, env=full_env, capture_output=True, text=True, timeout=300)


def files_holding(root: Path, secret: str) -> list[str]:
    return [str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() and secret.encode() in p.read_bytes()]


def test_mask_scrub_unmask(monkeypatch: pytest.MonkeyPatch) -> None:
    url = "postgresql://ann:s3:cret@db:5432/rl?sslmode=require"
    assert mask_url(url) == "postgresql://ann:***@db:5432/rl?sslmode=require"
    assert mask_url("sqlite:////a/b.db") == "sqlite:////a/b.db" and mask_url("/a/b.journal") == "/a/b.journal"
    assert scrub(f"cannot open {url}: FATAL for ann:s3:cret@db", url) == (
        "cannot open postgresql://ann:***@db:5432/rl?sslmode=require: FATAL for ann:***@db"
    )
    monkeypatch.setenv("RETARGET_LAB_STORAGE", url)
    assert unmask_url(mask_url(url)) == url
    monkeypatch.setenv("RETARGET_LAB_STORAGE", "postgresql://ann:other@elsewhere/rl")
    with pytest.raises(RetargetError, match=r"^trial.storage: postgresql://ann:\*\*\*@db.* set RETARGET_LAB_STORAGE"):
        unmask_url(mask_url(url))


@pytest.mark.slow
@pytest.mark.parametrize("given", ["command line", "environment", "sweep file"])
def test_a_password_is_never_written(tmp_path: Path, given: str) -> None:
    url = f"sqlitepw://ann:{PASSWORD}@/{tmp_path}/study.db"
    if given == "command line":
        result = app(tmp_path, f"hydra.sweeper.storage={url}")
    elif given == "environment":
        result = app(tmp_path, env={"RETARGET_LAB_STORAGE": url})
    else:
        sweep_file = tmp_path / "conf" / "secret" / "db.yaml"
        sweep_file.parent.mkdir(parents=True)
        sweep_file.write_text(f"# @package _global_\nhydra:\n  sweeper:\n    storage: {url}\n")
        result = app(tmp_path, f"hydra.searchpath=[file://{tmp_path / 'conf'}]", "+secret=db")
        sweep_file.unlink()  # the user's file holds the password; nothing the sweep wrote may
    assert result.returncode == 0, result.stderr[-3000:]
    assert PASSWORD not in result.stdout + result.stderr
    assert f"study 'secret' in sqlitepw://ann:***@/{tmp_path}/study.db: 0/2" in result.stderr
    # The jobs reached the study (their values and metrics are there) with the masked URL in their configs.
    sys.path.insert(0, str(FIXTURES))
    try:
        import sqlitepw  # noqa: F401 - the dialect, for this process
    finally:
        sys.path.remove(str(FIXTURES))
    study = optuna.load_study(study_name="secret", storage=url)
    assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 2
    assert all("mse/val/overall" in t.user_attrs for t in study.trials)
    job = Path(study.trials[0].user_attrs["job_dir"])
    assert "ann:***@" in (job / "config.json").read_text()
    assert "ann:***@" in (job / ".hydra" / "overrides.yaml").read_text()
    assert files_holding(tmp_path, PASSWORD) == []  # multirun.yaml, .hydra/*.yaml, config.json, logs, the study


@pytest.mark.slow
def test_a_password_is_masked_in_errors(tmp_path: Path) -> None:
    url = f"postgresql://ann:{PASSWORD}@127.0.0.1:9/none"
    result = run_cli(
        "retarget-lab",
        "-m",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
        *GRID,
        f"hydra.sweeper.storage='{url}'",
        cwd=tmp_path,
    )
    assert result.returncode == 2 and PASSWORD not in result.stdout + result.stderr
    assert result.stderr.startswith("error: hydra.sweeper.storage: cannot open postgresql://ann:***@127.0.0.1:9/none")
    report = run_cli("retarget-lab-report", "--storage", url, "--out", str(tmp_path / "r"), cwd=tmp_path)
    assert report.returncode == 2 and PASSWORD not in report.stdout + report.stderr
    assert report.stderr.startswith("error: postgresql://ann:***@127.0.0.1:9/none: cannot open the storage")
