"""Population sweeps (hydra.sweeper.population=true): a batch of trials trained as one population in one job,
through the real `retarget-lab -m` with SQLite; each trial told its own outcome, with its own curve and files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import optuna
import pandas as pd
import pytest
from helpers import run_cli
from omegaconf import OmegaConf
from optuna.trial import TrialState

from retarget_lab.cli.app import load_data
from retarget_lab.data.poses import select_poses
from retarget_lab.experiments.provenance import session_fingerprint
from retarget_lab.experiments.run import run_experiment
from retarget_lab.reports.tables import storage_url
from retarget_lab.sweep.trial import open_storage

pytestmark = pytest.mark.slow
optuna.logging.set_verbosity(optuna.logging.WARNING)

SMALL = ("model.epochs=30", "trial.report_every=10", "hydra.sweeper.population=true")
GRID = ("region=upper,lower", "preprocess.pca_variance=0.8,0.9", "model.hidden=[5],[10,5]")


def sweep(out: Path, *overrides: str) -> optuna.Study:
    """sweeps/ann_search with its own (region, topology) grid (`network`) replaced by the overrides' sweeps of
    region and model.hidden."""
    own_grid = "~hydra.sweeper.params.network"
    result = run_cli("retarget-lab", "-m", "+sweeps=ann_search", f"hydra.sweep.dir={out}", own_grid, *overrides)
    assert result.returncode == 0, result.stderr[-3000:]
    return load(out)


def load(out: Path) -> optuna.Study:
    """The sweep's study, from its storage (sweeps/ann_search.yaml: a journal file in the sweep dir)."""
    return optuna.load_study(study_name="ann_search", storage=open_storage(storage_url(out)))


def assert_close(ours, theirs, path: str = "metrics") -> None:
    """Equal structure, numbers equal to 1e-9 (relative)."""
    if isinstance(theirs, dict):
        assert set(ours) == set(theirs), path
        for key in theirs:
            assert_close(ours[key], theirs[key], f"{path}.{key}")
    elif isinstance(theirs, (list, tuple)):
        assert len(ours) == len(theirs), path
        for i, (a, b) in enumerate(zip(ours, theirs)):
            assert_close(a, b, f"{path}[{i}]")
    elif isinstance(theirs, float):
        assert math.isclose(ours, theirs, rel_tol=1e-9, abs_tol=1e-12), f"{path}: {ours} != {theirs}"
    else:
        assert ours == theirs, path


@pytest.fixture(scope="module")
def grid_sweep(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("population") / "sweep"
    sweep(out, *SMALL, *GRID, "hydra.sweeper.n_trials=6", "hydra.sweeper.n_jobs=8")
    return out


def test_every_trial_is_told_with_its_own_curve_attrs_and_folder(grid_sweep: Path) -> None:
    study = load(grid_sweep)
    trials = study.get_trials()
    assert len(trials) == 6 and all(t.state == TrialState.COMPLETE for t in trials)
    batches = {Path(t.user_attrs["job_dir"]).parent for t in trials}
    assert batches == {grid_sweep / "batch_0"}  # one job trained the whole batch
    points = set()
    for t in trials:
        job = Path(t.user_attrs["job_dir"])
        assert job.name == f"trial_{t.number}"
        for name in ("metrics.json", "curves.parquet", "predictions.csv", "config.json", "model"):
            assert (job / name).exists(), name
        metrics = json.loads((job / "metrics.json").read_text())
        assert t.value == metrics["objective"]
        assert t.user_attrs[f"mse/val/{t.params['region']}"] == metrics["mse"]["val"][t.params["region"]]
        assert sorted(t.intermediate_values) == [10, 20, 30]  # report_every=10 of 30 epochs
        curves = pd.read_parquet(job / "curves.parquet")
        val = curves[curves["split"] == "val"].set_index("epoch")["mse"]
        assert len(val) == 30
        assert all(t.intermediate_values[e] == pytest.approx(val[e], rel=1e-12) for e in (10, 20, 30))
        config = json.loads((job / "config.json").read_text())
        assert config["trial"]["id"] == t._trial_id and config["trial"]["batch"] is None
        assert config["region"] == t.params["region"]
        assert config["model"]["hidden"] == json.loads(t.params["model.hidden"])
        points.add((t.params["region"], t.params["preprocess.pca_variance"], t.params["model.hidden"]))
    assert len(points) == 6  # distinct grid points, one curve each
    assert len({tuple(t.intermediate_values.values()) for t in trials}) == 6


def assert_equals_single_run(job: Path) -> dict:
    """The trial's metrics.json equals run_experiment of its config.json on the same poses (app.py's
    select_poses), the every-frame metrics included; returns ours."""
    config = json.loads((job / "config.json").read_text())
    session = select_poses(load_data(OmegaConf.create(config["data"])), **config["poses"])
    single = run_experiment(
        session,
        model=config["model"],
        preprocess=config["preprocess"],
        objective=config["objective"],
        region=config["region"],
    )
    ours = json.loads((job / "metrics.json").read_text())
    theirs = json.loads(json.dumps(single.metrics, default=lambda v: v.tolist() if hasattr(v, "tolist") else v))
    ours.pop("fit_seconds"), theirs.pop("fit_seconds")
    assert ours.pop("provenance")["data"]["sha256"] == session_fingerprint(session)  # saved runs only
    assert_close(ours, theirs)
    return ours


def test_metrics_equal_a_single_run_of_the_same_config(grid_sweep: Path) -> None:
    study = load(grid_sweep)
    for t in study.get_trials()[:2]:
        ours = assert_equals_single_run(Path(t.user_attrs["job_dir"]))
        assert ours["every_frame"]["n_frames"] > 0 and "poses" not in ours  # the embedded clips; every pose


def test_pose_subsets_in_one_population_equal_single_runs(tmp_path: Path) -> None:
    """poses.* swept in a population job (sweeps/data_efficiency's question): each trial fits on its own
    poses, with preprocessing fitted on them (not shared with another subset's), and its metrics, every-frame
    MSE and smoothness included, equal a single run on the same poses."""
    study = sweep(
        tmp_path / "sweep", "model.epochs=20", "trial.report_every=10", "hydra.sweeper.population=true",
        "region=upper", "model.hidden=[5]", "preprocess.pca_variance=0.9", "poses.n=8,16",
        "poses.selection=random,farthest", "hydra.sweeper.n_trials=4", "hydra.sweeper.n_jobs=4",
    )  # fmt: skip
    trials = study.get_trials()
    assert len(trials) == 4 and all(t.state == TrialState.COMPLETE for t in trials)
    assert len({Path(t.user_attrs["job_dir"]).parent for t in trials}) == 1  # one population job
    seen = set()
    for t in trials:
        ours = assert_equals_single_run(Path(t.user_attrs["job_dir"]))
        assert ours["poses"]["n"] == t.params["poses.n"] and ours["poses"]["selection"] == t.params["poses.selection"]
        seen.add(ours["every_frame"]["mse"]["overall"])
    assert len(seen) == 4


def test_resume_tops_up_in_a_new_batch(grid_sweep: Path) -> None:
    study = sweep(grid_sweep, *SMALL, *GRID, "hydra.sweeper.n_trials=8", "hydra.sweeper.n_jobs=8")
    trials = study.get_trials()
    assert len(trials) == 8 and all(t.state == TrialState.COMPLETE for t in trials)
    assert {Path(t.user_attrs["job_dir"]).parent.name for t in trials[6:]} == {"batch_6"}
    assert len({tuple(t.params.values()) for t in trials}) == 8


def test_invalid_trial_fails_alone(tmp_path: Path) -> None:
    study = sweep(
        tmp_path / "sweep", "model.epochs=10", "hydra.sweeper.population=true", "region=upper,nose",
        "model.hidden=[5],[10]", "preprocess.pca_variance=0.8", "hydra.sweeper.n_trials=4", "hydra.sweeper.n_jobs=4",
        "hydra.sweeper.max_failure_rate=1",
    )  # fmt: skip
    trials = study.get_trials()
    assert len(trials) == 4
    for t in trials:
        if t.params["region"] == "nose":
            assert t.state == TrialState.FAIL
            assert t.user_attrs["fail_reason"].startswith("RetargetError: region: unknown region 'nose'")
        else:
            assert t.state == TrialState.COMPLETE and (Path(t.user_attrs["job_dir"]) / "metrics.json").is_file()


def test_median_pruner_stops_networks_of_bad_trials(tmp_path: Path) -> None:
    """Two good trials complete first; a second run trains two hopeless ones (learning rate 1e-7) as one
    population: the median pruner stops their networks early, and they are PRUNED with short curves."""
    out = tmp_path / "sweep"
    common = (
        "hydra.sweeper.population=true", "region=upper", "preprocess.pca_variance=0.8",
        "model.hidden=[5],[10],[15],[20]",
        "model.epochs=200", "trial.report_every=20", "hydra.sweeper.pruner.type=median",
        "hydra.sweeper.pruner.n_startup_trials=2", "hydra.sweeper.n_jobs=4",
    )  # fmt: skip
    sweep(out, *common, "hydra.sweeper.n_trials=2")
    # another learning rate in the same study: refused unless forced (the sweep identity)
    study = sweep(out, *common, "hydra.sweeper.n_trials=4", "model.learning_rate=1e-7", "hydra.sweeper.resume=force")
    trials = sorted(study.get_trials(), key=lambda t: t.number)
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 2 + [TrialState.PRUNED] * 2
    for t in trials[2:]:
        assert max(t.intermediate_values) < 200
        metrics = json.loads((Path(t.user_attrs["job_dir"]) / "metrics.json").read_text())
        assert metrics["ann"]["upper"]["epochs_trained"] == max(t.intermediate_values) < 200


@pytest.mark.parametrize("workers", ["0", "two"])
def test_bad_trial_workers_fails_the_batch_with_one_line(tmp_path: Path, workers: str) -> None:
    result = run_cli(
        "retarget-lab", "-m", "+sweeps=ann_search", f"hydra.sweep.dir={tmp_path / 'sweep'}", *SMALL,
        "hydra.sweeper.n_trials=2", "hydra.sweeper.n_jobs=2", f"trial.workers={workers}",
    )  # fmt: skip
    assert result.returncode == 2
    error = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(error) == 1 and "Traceback" not in result.stderr
    assert (
        f"trial.workers: must be an integer in [1, 1024], got {workers if workers == '0' else repr(workers)}"
        in error[0]
    )


def test_a_journal_storage_sweep_and_its_report(tmp_path: Path) -> None:
    """sweeps/ann_search.yaml's storage, a journal file in the sweep dir: the population job's batched writes
    land in it as they do in SQLite, and `retarget-lab-report SWEEP_DIR` finds it."""
    out = tmp_path / "sweep"
    result = run_cli(
        "retarget-lab", "-m", "+sweeps=ann_search", f"hydra.sweep.dir={out}", *SMALL, "hydra.sweeper.n_trials=3"
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert (out / "optuna.journal").is_file() and not (out / "optuna.db").exists()
    journal = optuna.storages.journal
    storage = journal.JournalStorage(journal.JournalFileBackend(str(out / "optuna.journal")))
    trials = optuna.load_study(study_name="ann_search", storage=storage).get_trials()
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 3
    for t in trials:
        assert sorted(t.intermediate_values) == [10, 20, 30]  # report_every=10 over epochs 1..30
        assert "mse/val/overall" in t.user_attrs and (Path(t.user_attrs["job_dir"]) / "curves.parquet").is_file()
    report = run_cli("retarget-lab-report", str(out), "--out", str(tmp_path / "report"))
    assert report.returncode == 0, report.stderr[-3000:]
    trials_table = pd.read_csv(tmp_path / "report" / "trials.csv")
    assert len(trials_table) == 3 and set(trials_table["state"]) == {"COMPLETE"}
