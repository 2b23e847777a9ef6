"""Every option typed and bounded, the sweeper's own included (issue 25, item 6), through real `retarget-lab -m`
subprocesses: a wrong `hydra.sweeper.*` value, an unknown key, an interpolation that does not resolve is one
stderr line naming the option, exit status 2, before any trial runs and before the storage or the sweep dir
is touched. The plain-run cases are in the corpus (tests/bad_inputs/cases.yaml, "config values").
"""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import ROOT, run_cli

SWEEP = ["-m", "hydra/sweeper=retarget_optuna", "model.shape_search=false", "hydra.sweeper.n_trials=2"]
SEED = "must be an integer seed in [0, 4294967295]"
UNSET = "${oc.env:RETARGET_LAB_TEST_UNSET}"
UNSET_PROBLEM = (
    f"{UNSET}: environment variable RETARGET_LAB_TEST_UNSET is not set "
    "(or give a default: ${oc.env:RETARGET_LAB_TEST_UNSET,...})"
)

CASES = {
    "n_trials as text": (
        ["hydra.sweeper.n_trials=abc"],
        "hydra.sweeper.n_trials: must be an integer in [1, 10000000], got 'abc'",
    ),
    "n_trials negative": (
        ["hydra.sweeper.n_trials=-1"],
        "hydra.sweeper.n_trials: must be an integer in [1, 10000000], got -1",
    ),
    "n_trials float spelling": (
        ["hydra.sweeper.n_trials=1e3"],
        "hydra.sweeper.n_trials: must be an integer in [1, 10000000], got 1000.0 (write 1000)",
    ),
    "n_jobs fraction": (
        ["hydra.sweeper.n_jobs=1.5"],
        "hydra.sweeper.n_jobs: must be an integer in [1, 10000], got 1.5",
    ),
    "n_jobs zero": (["hydra.sweeper.n_jobs=0"], "hydra.sweeper.n_jobs: must be an integer in [1, 10000], got 0"),
    "n_jobs absurd": (
        ["hydra.sweeper.n_jobs=10000000"],
        "hydra.sweeper.n_jobs: must be an integer in [1, 10000], got 10000000",
    ),
    "population_size boolean": (
        ["hydra.sweeper.population_size=true"],
        "hydra.sweeper.population_size: must be an integer in [1, 10000], got True",
    ),
    "population as text": (
        ["hydra.sweeper.population=maybe"],
        "hydra.sweeper.population: must be true or false, got 'maybe'",
    ),
    "max_failure_rate above one": (
        ["hydra.sweeper.max_failure_rate=2"],
        "hydra.sweeper.max_failure_rate: must be a number in [0, 1], got 2",
    ),
    "progress_every nan": (
        ["hydra.sweeper.progress_every=nan"],
        "hydra.sweeper.progress_every: must be a number > 0, got nan",
    ),
    "direction": (
        ["hydra.sweeper.direction=up"],
        "hydra.sweeper.direction: unknown direction 'up' (choose from minimize, maximize)",
    ),
    "storage a number": (["hydra.sweeper.storage=5"], "hydra.sweeper.storage: must be a non-empty string, got 5"),
    "sampler seed negative": (["hydra.sweeper.sampler.seed=-1"], f"hydra.sweeper.sampler.seed: {SEED}, got -1"),
    "sampler seed beyond numpy": (
        ["hydra.sweeper.sampler.seed=4294967296"],
        f"hydra.sweeper.sampler.seed: {SEED}, got 4294967296",
    ),
    "target sampler seed": (
        ["+hydra.sweeper.sampler._target_=optuna.samplers.TPESampler", "+hydra.sweeper.sampler.seed=1e30"],
        f"hydra.sweeper.sampler.seed: {SEED}, got 1e+30",
    ),
    "unknown sampler class": (
        ["+hydra.sweeper.sampler._target_=optuna.samplers.NoSuchSampler"],
        "hydra.sweeper.sampler._target_: cannot import 'optuna.samplers.NoSuchSampler'",
    ),
    "pruner knob as text": (
        ["hydra.sweeper.pruner.n_startup_trials=abc"],
        "hydra.sweeper.pruner.n_startup_trials: must be an integer in [0, 10000000], got 'abc'",
    ),
    "pruner type": (["hydra.sweeper.pruner.type=sometimes"], "hydra.sweeper.pruner.type: unknown pruner 'sometimes'"),
    "report_every zero": (["trial.report_every=0"], "trial.report_every: must be an integer >= 1, got 0"),
    "workers fraction": (["trial.workers=0.5"], "trial.workers: must be an integer in [1, 1024], got 0.5"),
    "unknown sweeper key": (
        ["hydra.sweeper.n_trails=3"],
        "hydra.sweeper.n_trails: unknown option; did you mean hydra.sweeper.n_trials?",
    ),
    "unknown sweeper key added": (
        ["+hydra.sweeper.n_trails=3"],
        "hydra.sweeper.n_trails: unknown option; did you mean hydra.sweeper.n_trials?",
    ),
    "sweep dir unset variable": ([f"hydra.sweep.dir={UNSET}"], f"hydra.sweep.dir: {UNSET_PROBLEM}"),
    "storage unset variable": ([f"hydra.sweeper.storage={UNSET}"], f"hydra.sweeper.storage: {UNSET_PROBLEM}"),
    "job key unset variable": ([f"model.kernel={UNSET}"], f"model.kernel: {UNSET_PROBLEM}"),
    # the app's own checks, on one composed job config before any trial (the task function's check_job)
    "unknown model key": (["+model.kernal=linear"], "model.kernal: unknown option; did you mean model.kernel?"),
    "unknown data key": (["+data.sed=3"], "data.sed: unknown option; did you mean data.seed?"),
    "unknown top-level key": (["+sed=3"], "sed: unknown option; did you mean seed?"),
    "seed beyond numpy": (["seed=99999999999999999999"], f"seed: {SEED}, got 99999999999999999999"),
    "job key to no key": (["model.smooth=${nope}"], "model.smooth: ${nope}: no key 'nope' in the config"),
    # the journal's lock and the callbacks (docs/cluster.md, docs/tracking.md)
    "journal lock unknown": (
        ["hydra.sweeper.journal_lock=flock"],
        "hydra.sweeper.journal_lock: unknown journal lock 'flock' (choose from symlink, open)",
    ),
    "callbacks not a list": (
        ["hydra.sweeper.callbacks=mlflow"],
        "hydra.sweeper.callbacks: must be a list of {_target_: dotted.name, key: value}, got 'mlflow'",
    ),
    "callback without a target": (
        ["hydra.sweeper.callbacks=[{tracking_uri:x}]"],
        "hydra.sweeper.callbacks[0]: must be a mapping with a _target_ (a dotted name), got {'tracking_uri': 'x'}",
    ),
    "callback not importable": (
        ["hydra.sweeper.callbacks=[{_target_:retarget_lab.sweep.callbacks.MlflowLogger}]"],
        "hydra.sweeper.callbacks[0]._target_: cannot import 'retarget_lab.sweep.callbacks.MlflowLogger' (module",
    ),
    "callback refuses a key": (
        ["hydra.sweeper.callbacks=[{_target_:retarget_lab.sweep.callbacks.MLflowLogger,tracking:x}]"],
        "hydra.sweeper.callbacks[0]: retarget_lab.sweep.callbacks.MLflowLogger: TypeError: ",
    ),
}


def line_of(result) -> list[str]:
    return [line for line in result.stderr.splitlines() if line.strip()]


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_a_bad_sweep_option_is_one_line_before_anything_is_written(tmp_path: Path, case: str) -> None:
    args, message = CASES[case]
    sweep_dir = tmp_path / "sweep"
    result = run_cli("retarget-lab", *SWEEP, f"hydra.sweep.dir={sweep_dir}", *args, cwd=tmp_path)
    assert result.returncode == 2, result.stderr[-3000:]
    lines = line_of(result)
    assert len(lines) == 1 and lines[0].startswith(f"error: {message}"), result.stderr[-3000:]
    assert "Traceback" not in result.stdout + result.stderr
    assert not sweep_dir.exists()  # no storage, no multirun.yaml, no job folder
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nor anything in the working directory


@pytest.mark.slow
def test_a_sweep_file_with_an_unset_variable_names_the_option(tmp_path: Path) -> None:
    conf = tmp_path / "conf" / "mine"
    conf.mkdir(parents=True)
    (conf / "bad.yaml").write_text(
        f"# @package _global_\ndefaults:\n  - override /hydra/sweeper: retarget_optuna\n"
        f"hydra:\n  sweep:\n    dir: {UNSET}/x\n"
    )
    result = run_cli("retarget-lab", "-m", f"hydra.searchpath=[file://{tmp_path / 'conf'}]", "+mine=bad", cwd=tmp_path)
    assert result.returncode == 2 and line_of(result) == [f"error: hydra.sweep.dir: {UNSET_PROBLEM}"], result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["conf"]


@pytest.mark.slow
def test_the_shipped_sweep_files_still_compose(tmp_path: Path) -> None:
    """Their helper keys (ann_search's `network`, ann_trainers' `pairing`) are read by interpolations, hence
    known: the first job of each runs its checks (a cheap network; n_trials=1)."""
    for name in ("ann_search", "ann_trainers"):
        result = run_cli(
            "retarget-lab",
            f"+sweeps={name}",
            f"hydra.sweep.dir={tmp_path / name}",
            "hydra.sweeper.n_trials=1",
            "hydra.sweeper.n_jobs=1",
            "model.epochs=2",
            "hydra.sweeper.storage=null",
            cwd=ROOT,
        )
        assert result.returncode == 0, result.stderr[-3000:]
        assert "1/1 done" in result.stderr.splitlines()[-1] or "trials 1/1 done" in result.stderr, result.stderr[-2000:]
        assert "failed" not in result.stderr.splitlines()[-1] or " 0 failed" in result.stderr.splitlines()[-1]
