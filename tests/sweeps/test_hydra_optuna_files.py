"""hydra-optuna-sweeper's files run unchanged (issue 26, items 1 and 7): lightning-hydra-template's
`configs/hparams_search/*.yaml` shape (`override /hydra/sweeper: optuna`, the plugin's `_target_`, `storage: null`,
`study_name: null`, a `_target_` sampler, the four params grammars), from a user's own config dir, through the
installed console script; its end as the plugin ends (Best parameters / Best value, optimization_results.yaml), and
a final line, printed once, naming the sweep dir and the report command; custom_search_space; the time left."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import optuna
import pytest
import yaml
from helpers import BIN, ROOT
from optuna.storages.journal import JournalFileBackend, JournalStorage
from optuna.trial import TrialState, create_trial

from hydra_plugins.retarget_lab_sweeper._results import report_command, result_lines, results
from retarget_lab.sweep.console import STEP_SHARE, Console, stats

APP = ROOT / "tests" / "sweeper_app" / "app.py"

# lightning-hydra-template's configs/hparams_search/mnist_optuna.yaml, comments and all, but its params.
LHT = """\
# @package _global_

# example hyperparameter optimization of some experiment with Optuna:
# python train.py -m hparams_search=mnist_optuna experiment=example

defaults:
  - override /hydra/sweeper: optuna

# choose metric which will be optimized by Optuna
# make sure this is the correct name of some metric logged in lightning module!
optimized_metric: "val/acc_best"

# here we define Optuna hyperparameter search
# it optimizes for value returned from function with @hydra.main decorator
# docs: https://hydra.cc/docs/next/plugins/optuna_sweeper
hydra:
  mode: "MULTIRUN" # set hydra to multirun by default if this config is attached

  sweeper:
    _target_: hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper

    # storage URL to persist optimization results
    # for example, you can use SQLite if you set 'sqlite:///example.db'
    storage: null

    # name of the study to persist optimization results
    study_name: null

    # number of parallel workers
    n_jobs: 1

    # 'minimize' or 'maximize' the objective
    direction: minimize

    # total number of runs that will be executed
    n_trials: {n_trials}

    # choose Optuna hyperparameter sampler
    # you can choose bayesian sampler (tpe), random search (without optimization), grid sampler, and others
    # docs: https://optuna.readthedocs.io/en/stable/reference/samplers.html
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 1234
      n_startup_trials: 10 # number of random sampling runs before optimization starts

    # define hyperparameter search space
    params:
{params}
"""
RBFN_PARAMS = {
    "preprocess.pca_variance": "interval(0.8, 0.95)",
    "model.kernel": "choice(multiquadric, gaussian, cubic)",
    "model.epsilon": "tag(log, interval(0.1, 10.0))",
    "preprocess.refine_iterations": "range(0, 3)",
}
TOY_PARAMS = {"x": "tag(log, interval(0.5, 4.0))", "opt": "choice(adam, sgd)", "epochs": "range(2, 5)"}


def sweep_file(directory: Path, params: dict[str, str], n_trials: int, name: str = "mine_optuna") -> None:
    text = "\n".join(f"      {key}: {value}" for key, value in params.items())
    (directory / "hparams_search").mkdir(parents=True, exist_ok=True)
    (directory / "hparams_search" / f"{name}.yaml").write_text(LHT.format(n_trials=n_trials, params=text))


def ok(result: subprocess.CompletedProcess) -> list[str]:
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Traceback" not in result.stdout + result.stderr
    return result.stderr.splitlines()


def journal_study(sweep: Path, name: str) -> optuna.Study:
    return optuna.load_study(study_name=name, storage=JournalStorage(JournalFileBackend(str(sweep / "optuna.journal"))))


def check_end(lines: list[str], sweep: Path, study: optuna.Study, n: int) -> None:
    """The plugin's lines and file, and one final line with the sweep dir and the report command."""
    best = min((t for t in study.trials if t.state == TrialState.COMPLETE), key=lambda t: t.value)
    assert lines[-3] == f"Best parameters: {best.params}" and lines[-2] == f"Best value: {best.value}"
    assert yaml.safe_load((sweep / "optimization_results.yaml").read_text()) == {
        "name": "optuna",
        "best_params": best.params,
        "best_value": best.value,
    }
    assert sum(line.startswith(f"trials {n}/{n} done") for line in lines) == 1  # once
    assert lines[-1].startswith(f"trials {n}/{n} done, 0 running, 0 failed, 0 pruned | best ")
    assert lines[-1].endswith(f" | sweep dir {sweep} (optimization_results.yaml) | next: retarget-lab-report {sweep}")


@pytest.mark.slow
def test_a_lightning_template_file_in_the_users_config_dir_runs_the_real_app(tmp_path: Path) -> None:
    """`--config-dir`: the user's dir beside the app's configs; `retarget-lab` as installed; then the report."""
    sweep_file(tmp_path / "configs", RBFN_PARAMS, n_trials=3)
    sweep = tmp_path / "sweep"
    command = [str(BIN / "retarget-lab"), "--config-dir", "configs", "+hparams_search=mine_optuna"]
    overrides = [f"hydra.sweep.dir={sweep}", "model.shape_search=false"]
    lines = ok(subprocess.run([*command, *overrides], cwd=tmp_path, capture_output=True, text=True, timeout=300))
    assert lines[0] == f"study 'app' in {sweep / 'optuna.journal'}: 0/3 trials done or running, 3 to go"
    study = journal_study(sweep, "app")
    assert study.directions == [optuna.study.StudyDirection.MINIMIZE]
    assert {tuple(sorted(t.params)) for t in study.trials} == {tuple(sorted(RBFN_PARAMS))}
    check_end(lines, sweep, study, 3)
    report = subprocess.run([str(BIN / "retarget-lab-report"), str(sweep)], capture_output=True, text=True, timeout=300)
    assert report.returncode == 0, report.stderr[-3000:]
    assert (sweep / "report" / "summary.md").is_file()


@pytest.mark.slow
def test_searchpath_resume_and_custom_search_space(tmp_path: Path) -> None:
    """`hydra.searchpath`: the same file shape on the toy app; a re-run tops the journal study up (resume);
    custom_search_space (hydra-optuna-sweeper's example: a function that suggests one more param)."""
    sweep_file(tmp_path / "mine", TOY_PARAMS, n_trials=3)
    (tmp_path / "my_space.py").write_text(
        "def configure(cfg, trial):\n    trial.suggest_float('sleep', 0.0, 0.001 * trial.params['epochs'])\n"
    )
    sweep = tmp_path / "sweep"
    base = [sys.executable, str(APP), f"hydra.searchpath=[file://{tmp_path / 'mine'}]", "+hparams_search=mine_optuna"]
    base += [f"hydra.sweep.dir={sweep}", "hydra.sweeper.custom_search_space=my_space.configure"]
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    first = ok(subprocess.run(base, cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env))
    check_end(first, sweep, journal_study(sweep, "app"), 3)
    rerun = [*base, "hydra.sweeper.n_trials=5"]
    again = ok(subprocess.run(rerun, cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env))
    assert again[0] == f"study 'app' in {sweep / 'optuna.journal'}: 3/5 trials done or running, 2 to go"
    study = journal_study(sweep, "app")
    check_end(again, sweep, study, 5)
    for trial in study.trials:
        assert 0.0 <= trial.params["sleep"] <= 0.001 * trial.params["epochs"]
        overrides = yaml.safe_load((Path(trial.user_attrs["job_dir"]) / ".hydra" / "overrides.yaml").read_text())
        assert f"sleep={trial.params['sleep']!r}" in overrides and f"epochs={trial.params['epochs']}" in overrides


def test_a_custom_search_space_that_cannot_be_imported_is_one_line(tmp_path: Path) -> None:
    command = [sys.executable, str(APP), "-m", f"hydra.sweep.dir={tmp_path / 's'}", "x=interval(0, 4)"]
    command += ["hydra.sweeper.custom_search_space=no_such_module.configure"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    problem = "error: hydra.sweeper.custom_search_space: cannot import 'no_such_module.configure': "
    assert result.stderr.startswith(problem) and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert not (tmp_path / "s").exists()  # refused before the storage


def test_results_are_the_plugins_format_and_the_report_command_finds_the_study(tmp_path: Path) -> None:
    study = optuna.create_study()
    assert results(study) is None and result_lines(None) == ["Best parameters: none (no trial completed)"]
    for x, value in [(1.0, 0.5), (2.0, 0.25), (3.0, 0.75)]:
        study.add_trial(
            create_trial(
                params={"x": x}, distributions={"x": optuna.distributions.FloatDistribution(0, 4)}, value=value
            )
        )
    assert results(study) == {"name": "optuna", "best_params": {"x": 2.0}, "best_value": 0.25}
    two = optuna.create_study(directions=["minimize", "minimize"])
    dist = {"x": optuna.distributions.FloatDistribution(0, 4)}
    for x, values in [(1.0, [1, 3]), (2.0, [2, 2]), (3.0, [3, 3])]:  # the third is dominated
        two.add_trial(create_trial(params={"x": x}, distributions=dist, values=values))
    assert results(two) == {
        "name": "optuna",
        "solutions": [{"params": {"x": 1.0}, "values": [1.0, 3.0]}, {"params": {"x": 2.0}, "values": [2.0, 2.0]}],
    }
    d = tmp_path / "my sweep"
    d.mkdir()
    assert report_command(str(d), f"sqlite:///{d / 'optuna.db'}", "-", "s") == f"retarget-lab-report '{d}'"
    assert report_command(str(d), str(d / "optuna.journal"), "-", "s") == f"retarget-lab-report '{d}'"
    elsewhere = f"sqlite:///{tmp_path / 'other.db'}"
    assert report_command(str(d), elsewhere, elsewhere, "s") == (
        f"retarget-lab-report --storage {elsewhere} --study s --out '{d / 'report'}'"
    )
    url, shown = "postgresql://u:secret@db/rl", "postgresql://u:***@db/rl"
    assert "secret" not in report_command(str(d), url, shown, "s")


def running(steps: int, total: int = 100) -> optuna.trial.FrozenTrial:
    trial = create_trial(state=TrialState.RUNNING, intermediate_values={steps: 0.1} if steps else {})
    trial.user_attrs["steps_total"] = total
    return trial


def test_the_time_left_counts_down_between_progress_and_not_to_zero_before_the_end() -> None:
    """Between two moves of the progress the time left falls with the clock (it used to rise); a population whose
    networks have all reported their last epoch still has their evaluation and writing left (it sat at 0)."""
    done = [create_trial(state=TrialState.COMPLETE, value=1.0)]
    console = Console(lambda: [], total=4, mode="quiet")
    console._start = 0.0
    s = stats(done + [running(0)] * 3)
    assert console._eta(s, 10.0) == pytest.approx(30.0)
    assert console._eta(s, 20.0) == pytest.approx(20.0)  # counted down: 1 trial in 10 s, 3 to go
    assert console._eta(s, 39.9) > 0  # ran out without the sweep ending: re-estimated from the rate so far
    population = Console(lambda: [], total=3, mode="quiet")
    population._start = 0.0
    trained = stats([running(100)] * 3)
    assert trained.progress == pytest.approx(3 * STEP_SHARE)
    assert population._eta(trained, 60.0) == pytest.approx(60.0 * (1 - STEP_SHARE) / STEP_SHARE)
    assert population._eta(stats(done * 3), 70.0) == 0.0


@pytest.mark.slow
def test_a_two_direction_study_writes_its_pareto_set(tmp_path: Path) -> None:
    """`direction: [minimize, minimize]` (item 2, the sweeper's side): the study has both directions, the final
    line shows the Pareto front's size, optimization_results.yaml its solutions as hydra-optuna-sweeper writes
    them; a job that returns one value in such a study fails with the reason; a stored study's directions hold."""
    sweep_file(tmp_path / "mine", TOY_PARAMS, n_trials=6, name="two")
    text = (tmp_path / "mine" / "hparams_search" / "two.yaml").read_text()
    (tmp_path / "mine" / "hparams_search" / "two.yaml").write_text(
        text.replace("direction: minimize", "direction: [minimize, minimize]")
    )
    sweep = tmp_path / "sweep"
    base = [sys.executable, str(APP), f"hydra.searchpath=[file://{tmp_path / 'mine'}]", "+hparams_search=two"]
    base += [f"hydra.sweep.dir={sweep}"]
    lines = ok(subprocess.run([*base, "mode=two"], cwd=tmp_path, capture_output=True, text=True, timeout=300))
    study = journal_study(sweep, "app")
    assert [d.name for d in study.directions] == ["MINIMIZE", "MINIMIZE"]
    front = sorted(study.best_trials, key=lambda t: t.number)
    solutions = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert solutions == {"name": "optuna", "solutions": [{"params": t.params, "values": t.values} for t in front]}
    assert f"Number of Pareto solutions: {len(front)}" in lines
    assert lines[-1].startswith(f"trials 6/6 done, 0 running, 0 failed, 0 pruned | best Pareto front {len(front)} (#")
    assert f"| sweep dir {sweep} (optimization_results.yaml) | next: retarget-lab-report {sweep}" in lines[-1]
    single = [*base, "hydra.sweeper.n_trials=7", "hydra.sweeper.resume=force"]  # mode=ok: one value
    one = subprocess.run(single, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert "trial #6 failed: the job returned " in one.stderr and "not a list of 2 floats" in one.stderr
    other = subprocess.run(
        [*base, "mode=two", "hydra.sweeper.direction=[minimize,maximize]"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert other.returncode == 2 and other.stderr.startswith(
        "error: hydra.sweeper.direction: 'minimize and maximize' but study 'app' in "
    ), other.stderr


def test_pareto_front_and_direction_lists() -> None:
    from retarget_lab.experiments.options import directions
    from retarget_lab.sweep.console import pareto_front, pareto_text

    def done(number: int, values: list[float]) -> optuna.trial.FrozenTrial:
        trial = create_trial(values=values)
        trial.number = number
        return trial

    trials = [done(0, [1, 5]), done(1, [2, 2]), done(2, [3, 3]), done(3, [5, 1]), running(3)]
    assert [t.number for t in pareto_front(trials, ["minimize", "minimize"])] == [0, 1, 3]
    assert [t.number for t in pareto_front(trials, ["minimize", "maximize"])] == [0]
    assert [t.number for t in pareto_front(trials, ["maximize", "maximize"])] == [0, 2, 3]
    assert pareto_text(trials, ["minimize", "minimize"]) == "Pareto front 3 (#0, #1, #3)"
    assert pareto_text([running(3)], ["minimize", "minimize"]) == "-"
    assert directions("d", ["minimize", "maximize"]) == ["minimize", "maximize"]
    for bad, problem in [
        (["minimize", "up"], "d[1]: unknown direction 'up'"),
        ([], "d: must be minimize, maximize or a non-empty list of them"),
        ("down", "d: unknown direction 'down'"),
    ]:
        with pytest.raises(Exception) as err:
            directions("d", bad)
        assert str(err.value).startswith(problem), str(err.value)


@pytest.mark.slow
def test_the_app_optimises_an_objective_list_and_the_report_draws_the_front(tmp_path: Path) -> None:
    """`objective: [val, fit_seconds]` with two directions on the real app (the LHT file shape): each trial's
    values are its val MSE and fit seconds from metrics.json; the report tables and draws the front."""
    sweep_file(tmp_path / "configs", RBFN_PARAMS, n_trials=3)
    path = tmp_path / "configs" / "hparams_search" / "mine_optuna.yaml"
    path.write_text(path.read_text().replace("direction: minimize", "direction: [minimize, minimize]"))
    sweep = tmp_path / "sweep"
    command = [str(BIN / "retarget-lab"), "--config-dir", "configs", "+hparams_search=mine_optuna"]
    command += [f"hydra.sweep.dir={sweep}", "model.shape_search=false", "objective=[val,fit_seconds]"]
    lines = ok(subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300))
    study = journal_study(sweep, "app")
    for trial in study.trials:
        metrics = json.loads((Path(trial.user_attrs["job_dir"]) / "metrics.json").read_text())
        assert trial.values == [metrics["objective"], metrics["fit_seconds"]]
    front = sorted(t.number for t in study.best_trials)
    assert f"best Pareto front {len(front)} (" in lines[-1]
    report = subprocess.run([str(BIN / "retarget-lab-report"), str(sweep)], capture_output=True, text=True, timeout=300)
    assert report.returncode == 0, report.stderr[-3000:]
    assert (sweep / "report" / "figures" / "pareto_front.png").is_file()
    summary = (sweep / "report" / "summary.md").read_text()
    table = summary.split("## Pareto front")[1].split("\n## ")[0]
    assert "| study | trial | val MSE | fit_seconds | params |" in table
    assert sorted(int(r.split("| #")[1].split(" ")[0]) for r in table.splitlines() if "| #" in r) == front


def test_objective_lists_are_checked_and_read_from_the_metrics() -> None:
    import pandas as pd

    from retarget_lab.errors import RetargetError
    from retarget_lab.experiments.options import objective_split, objective_values, objectives
    from retarget_lab.reports.pareto import pareto_trials

    assert objectives("objective", ["val", "smoothness", "fit_seconds"]) == ["val", "smoothness", "fit_seconds"]
    assert objective_split(["test", "fit_seconds"]) == "test" and objective_split("val") == "val"
    for bad, problem in [
        (["val", "speed"], "objective[1]: unknown objective 'speed'"),
        (["smoothness"], "objective[0]: unknown split 'smoothness'"),
        ([], "objective: must be a split or a list"),
    ]:
        with pytest.raises(RetargetError) as err:
            objectives("objective", bad)
        assert str(err.value).startswith(problem), str(err.value)
    metrics = {"objective": 0.01, "fit_seconds": 2.5, "every_frame": {"smoothness": {"ratio": 3.0}}}
    assert objective_values(metrics, ["val", "smoothness", "fit_seconds"]) == [0.01, 3.0, 2.5]
    assert objective_values(metrics, "val") == 0.01
    with pytest.raises(RetargetError, match="smoothness: the run has no every_frame.smoothness.ratio"):
        objective_values({"objective": 0.01, "fit_seconds": 1.0}, ["val", "smoothness"])
    trials = pd.DataFrame(
        {
            "study": "s",
            "number": [0, 1, 2, 3],
            "state": ["COMPLETE", "COMPLETE", "COMPLETE", "FAIL"],
            "value": [1.0, 2.0, 3.0, 0.0],
            "value_1": [3.0, 1.0, 3.0, 0.0],
            "directions": "minimize,minimize",
        }
    )
    assert list(pareto_trials(trials)["number"]) == [0, 1]
    assert list(pareto_trials(trials.assign(directions="maximize,maximize"))["number"]) == [2]
    assert not len(pareto_trials(trials.drop(columns="value_1")))


def test_a_results_file_that_cannot_be_written_is_one_line_and_keeps_the_study(tmp_path: Path) -> None:
    sweep = tmp_path / "s"
    (sweep / "optimization_results.yaml").mkdir(parents=True)  # a folder in its place: the rename fails
    command = [sys.executable, str(APP), "-m", f"hydra.sweep.dir={sweep}", "x=interval(0, 4)", "epochs=1"]
    result = subprocess.run([*command, "hydra.sweeper.n_trials=2"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    last = result.stderr.strip().splitlines()[-1]
    assert last.startswith(f"error: {sweep / 'optimization_results.yaml'}: cannot write: "), result.stderr
    study = optuna.load_study(study_name="app", storage=f"sqlite:///{sweep / 'optuna.db'}")
    assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 2
