"""retarget-lab-report's one-line contract on a real Optuna sweep directory: a job's curves.csv missing
columns (before: a KeyError traceback) and an --out that cannot be written (before: a traceback after loading)."""

from __future__ import annotations

import optuna
import pytest
from helpers import run_cli


def _sweep(tmp_path):
    sweep = tmp_path / "sweep"
    job = sweep / "0"
    job.mkdir(parents=True)
    study = optuna.create_study(study_name="s", storage=f"sqlite:///{sweep / 'optuna.db'}")
    trial = study.ask()
    trial.set_user_attr("job_dir", str(job))
    study.tell(trial, 0.5)
    return sweep, job


@pytest.mark.slow
def test_a_curves_csv_missing_columns_is_one_line(tmp_path) -> None:
    sweep, job = _sweep(tmp_path)
    (job / "curves.csv").write_text("epoch,region\n1,upper\n")
    proc = run_cli("retarget-lab-report", str(sweep), "--out", str(tmp_path / "report"))
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert proc.stderr.splitlines() == [f"error: {job / 'curves.csv'}: missing columns: split, mse (has epoch, region)"]


@pytest.mark.slow
def test_an_unwritable_out_is_one_line_before_any_work(tmp_path) -> None:
    sweep, _ = _sweep(tmp_path)
    (tmp_path / "plain").write_text("x")
    proc = run_cli("retarget-lab-report", str(sweep), "--out", str(tmp_path / "plain" / "report"))
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        f"error: --out: cannot write to {tmp_path / 'plain' / 'report'}: {tmp_path / 'plain'} is not a folder"
    ]
