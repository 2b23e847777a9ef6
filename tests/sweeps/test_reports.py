"""The report on a half-finished study: RUNNING, FAIL, PRUNED and discarded trials, job dirs present or gone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import optuna
import pytest
from helpers import run_cli
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from optuna.distributions import CategoricalDistribution
from optuna.trial import TrialState, create_trial
from PIL import Image

from retarget_lab.cli.app import CONF_DIR, trial_attrs
from retarget_lab.experiments.run import run_experiment
from retarget_lab.io.run_files import save_result, write_json
from retarget_lab.reports import load_sweep

EPOCHS = 15
HIDDEN = CategoricalDistribution(("[5]", "[10,10]"))


def job_config(*overrides: str) -> dict:
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name="config", overrides=list(overrides))
    return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]


@pytest.fixture(scope="module")
def half_finished(tmp_path_factory: pytest.TempPathFactory, embedded_session) -> Path:
    """A sweep dir as a killed `retarget-lab -m` leaves it: one trial done with a real job dir, one still
    RUNNING (only Hydra's .hydra/config.yaml and reported values), one FAIL whose job dir is gone, one
    PRUNED without a job dir, one discarded (an interrupted place the sweeper gave back)."""
    sweep = tmp_path_factory.mktemp("half")
    url = f"sqlite:///{sweep / 'optuna.db'}"
    study = optuna.create_study(study_name="half", storage=url)
    overrides = ["model=ann", "model.hidden=[5]", f"model.epochs={EPOCHS}", "region=upper"]
    config = job_config(*overrides)
    result = run_experiment(embedded_session, model=config["model"], preprocess=config["preprocess"], region="upper")
    done = sweep / "0"
    save_result(result, done)
    write_json(done / "config.json", config)
    val = result.curves[result.curves["split"] == "val"]
    study.add_trial(
        create_trial(
            state=TrialState.COMPLETE,
            value=result.objective,
            params={"model.hidden": "[5]"},
            distributions={"model.hidden": HIDDEN},
            user_attrs={**trial_attrs(result.metrics), "job_dir": str(done)},
            intermediate_values={int(e): float(m) for e, m in zip(val["epoch"], val["mse"])},
        )
    )
    running = sweep / "1"
    (running / ".hydra").mkdir(parents=True)
    OmegaConf.save(
        OmegaConf.create(job_config("model=ann", "model.hidden=[10,10]", "region=upper")),
        running / ".hydra" / "config.yaml",
    )
    study.add_trial(
        create_trial(
            state=TrialState.RUNNING,
            params={"model.hidden": "[10,10]"},
            distributions={"model.hidden": HIDDEN},
            user_attrs={"job_dir": str(running), "sweeper": "elsewhere:1"},
            intermediate_values={10: 0.05, 20: 0.04},
        )
    )
    study.add_trial(
        create_trial(
            state=TrialState.FAIL,
            params={"model.hidden": "[10,10]"},
            distributions={"model.hidden": HIDDEN},
            user_attrs={"job_dir": str(sweep / "2"), "fail_reason": "RetargetError: diverged"},
            intermediate_values={10: 0.2},
        )
    )
    study.add_trial(
        create_trial(
            state=TrialState.PRUNED,
            params={"model.hidden": "[5]"},
            distributions={"model.hidden": HIDDEN},
            intermediate_values={10: 0.3, 20: 0.3},
        )  # fmt: skip
    )
    study.add_trial(
        create_trial(
            state=TrialState.FAIL,
            params={"model.hidden": "[5]"},
            distributions={"model.hidden": HIDDEN},
            user_attrs={"discarded": "interrupted", "fail_reason": "interrupted"},
        )  # fmt: skip
    )
    return sweep


def test_tables_of_a_half_finished_study(half_finished: Path) -> None:
    tables = load_sweep(half_finished)
    trials = tables.trials.set_index("number")
    assert list(trials.index) == [0, 1, 2, 3]  # the discarded place is left out
    assert list(trials["state"]) == ["COMPLETE", "RUNNING", "FAIL", "PRUNED"]
    assert trials.loc[2, "fail_reason"] == "RetargetError: diverged"
    assert trials.loc[0, "mse/test/upper"] > 0 and np.isnan(trials.loc[1, "value"])
    assert trials.loc[1, "config/model.hidden"] == "[10,10]"  # from Hydra's .hydra/config.yaml
    assert trials.loc[3, "model.hidden"] == "[5]" and trials.loc[3, "config/model.hidden"] == "[5]"  # params
    curves = tables.curves
    job = curves[curves["trial"] == 0]
    assert len(job) == 3 * EPOCHS and set(job["source"]) == {"job"} and set(job["region"]) == {"upper"}
    reported = curves[curves["trial"] == 1]
    assert list(reported["epoch"]) == [10, 20] and set(reported["region"]) == {"upper"}
    assert set(reported["source"]) == {"optuna"} and set(reported["split"]) == {"val"}
    assert len(curves[curves["trial"] == 2]) == 1 and len(curves[curves["trial"] == 3]) == 2
    assert tables.params == ["model.hidden"] and "mse/test/upper" in tables.metrics


@pytest.mark.slow
def test_report_cli_on_a_half_finished_study(half_finished: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    db = (half_finished / "optuna.db").read_bytes()
    result = run_cli(
        "python",
        "-m",
        "retarget_lab.cli.report",
        "--storage",
        f"sqlite:///{half_finished / 'optuna.db'}",
        "--study",
        "half",
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert (half_finished / "optuna.db").read_bytes() == db  # reading changes nothing
    summary = (out / "summary.md").read_text()
    assert "4 trials: 1 complete, 1 pruned, 1 fail, 1 running." in summary
    assert "RetargetError: diverged" in summary and "(figures/curves_best.png)" in summary
    with Image.open(out / "figures" / "curves_best.png") as image:
        assert image.format == "PNG" and np.asarray(image.convert("L")).std() > 5
    for name in ("trials", "curves", "shape_search"):
        assert (out / f"{name}.parquet").is_file() and (out / f"{name}.csv").is_file() == (name != "curves")


@pytest.mark.slow
@pytest.mark.parametrize(
    "args, message",
    [
        (["{tmp}/missing"], "error: {tmp}/missing: no such sweep directory"),
        (["{tmp}"], "error: {tmp}: no optuna.db here"),
        (["{half}", "--study", "nope"], "error: --study: none of nope in sqlite:///"),
        (["--storage", "sqlite:///{tmp}/none.db"], "error: sqlite:///{tmp}/none.db: no such SQLite file"),
        ([], "error: retarget-lab-report: give a SWEEP_DIR or --storage URL"),
    ],
)
def test_bad_input_is_one_line_exit_2(half_finished: Path, tmp_path: Path, args: list[str], message: str) -> None:
    fill = {"tmp": str(tmp_path), "half": str(half_finished)}
    result = run_cli("python", "-m", "retarget_lab.cli.report", *(a.format(**fill) for a in args))
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith(message.format(**fill)), result.stderr
