"""What a sweep prints: one progress display (a bar on a terminal, plain lines every N seconds otherwise), jobs'
tables in their log files, launcher lines without a batch's JSON, and the quiet / verbose switch."""

from __future__ import annotations

import json
import os
import pty
import select
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import ROOT
from optuna.trial import TrialState, create_trial

from hydra_plugins.retarget_lab_sweeper._params import hydra_text
from retarget_lab.sweep.console import STEP_SHARE, best_text, line, shorten_batches, stats

APP = ROOT / "tests" / "sweeper_app" / "app.py"
BIN = Path(sys.executable).parent
TOY = ["x=interval(0, 4)", "hydra.sweeper.n_trials=4", "hydra.sweeper.sampler.seed=0", "epochs=5"]
FINAL = "trials 4/4 done, 0 running, 0 failed, 0 pruned | best "


def toy(tmp_path: Path, *args: str, **kwargs) -> subprocess.CompletedProcess:
    command = [sys.executable, str(APP), "-m", f"hydra.sweep.dir={tmp_path / 'sweep'}", *TOY, *args]
    return subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300, **kwargs)


def trial(number: int, value: float | None, state: TrialState = TrialState.COMPLETE, **params):
    frozen = create_trial(state=state, value=value if state == TrialState.COMPLETE else None)
    frozen.number, frozen.params = number, params
    return frozen


def test_best_per_region_when_the_study_mixes_regions() -> None:
    trials = [
        trial(0, 0.5, region="upper"),
        trial(1, 0.2, region="eyes"),
        trial(2, 0.1, region="upper"),
        trial(3, None, TrialState.RUNNING, region="lower"),
    ]
    assert best_text(trials) == "upper 0.1 (#2), eyes 0.2 (#1)"
    assert best_text(trials, maximize=True) == "upper 0.5 (#0), eyes 0.2 (#1)"
    assert best_text([trial(0, 0.5, x=1), trial(1, 0.25, x=2)]) == "0.25 (#1)"
    assert best_text([trial(0, None, TrialState.RUNNING)]) == "-"


def test_stats_count_states_and_the_share_of_running_trials() -> None:
    running = create_trial(state=TrialState.RUNNING, intermediate_values={250: 0.1, 500: 0.05})
    running.user_attrs["steps_total"] = 2000
    failed = create_trial(state=TrialState.FAIL)
    discarded = create_trial(state=TrialState.FAIL, user_attrs={"discarded": "interrupted"})
    pruned = create_trial(state=TrialState.PRUNED)
    s = stats([trial(0, 1.0), running, failed, discarded, pruned])
    assert (s.done, s.running, s.failed, s.pruned) == (3, 1, 1, 1)
    assert s.progress == 3 + 0.25 * STEP_SHARE  # 500 of 2000 steps reported


def test_launcher_lines_show_how_many_trials_a_batch_holds() -> None:
    entries = [{"id": i, "number": i, "params": {"model.hidden": [10, 10], "name": "it's"}} for i in range(360)]
    line = f"\t#0 : region='upper' trial.storage='journal:/x' trial.batch={hydra_text(json.dumps(entries))}"
    assert shorten_batches(line) == "\t#0 : region='upper' trial.storage='journal:/x' trial.batch=<360 trials>"


@pytest.mark.slow
def test_no_terminal_gets_plain_lines_every_n_seconds(tmp_path: Path) -> None:
    result = toy(tmp_path, "sleep=0.1", "hydra.sweeper.progress_every=0.5")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "\r" not in result.stderr and "\x1b" not in result.stderr
    lines = result.stderr.splitlines()
    assert lines[0].startswith("study 'app' in sqlite:///") and lines[0].endswith("0/4 trials done or running, 4 to go")
    assert lines[-1].startswith(FINAL)
    progress = [line for line in lines[1:-1] if line.startswith("trials ")]
    assert len(progress) >= 2 and all(" running, " in line and " left" in line for line in progress)
    assert result.stdout == ""  # the jobs' INFO log and Hydra's launcher lines are not on the console
    logs = sorted((tmp_path / "sweep").glob("*/app.log"))
    assert len(logs) == 4  # each job still logs to its own file


@pytest.mark.slow
def test_a_terminal_gets_one_bar(tmp_path: Path) -> None:
    main, child = pty.openpty()
    command = [sys.executable, str(APP), "-m", f"hydra.sweep.dir={tmp_path / 'sweep'}", *TOY, "sleep=0.1"]
    process = subprocess.Popen(command, cwd=tmp_path, stdout=subprocess.PIPE, stderr=child)
    os.close(child)
    out = b""
    while True:
        ready, _, _ = select.select([main], [], [], 60)
        if not ready:
            break
        try:
            chunk = os.read(main, 4096)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        out += chunk
    os.close(main)
    assert process.wait(timeout=60) == 0
    text = out.decode()
    assert "\r" in text  # redrawn in place
    assert text.count(FINAL) == 1  # the final line once: the bar is cleared, not left above it
    assert process.stdout.read() == b""


@pytest.mark.slow
def test_quiet_and_verbose(tmp_path: Path) -> None:
    quiet = toy(tmp_path, "hydra.sweeper.console=quiet")
    assert quiet.returncode == 0, quiet.stderr[-3000:]
    lines = quiet.stderr.splitlines()
    assert len(lines) == 4 and lines[1].startswith("Best parameters: {'x': ") and lines[3].startswith(FINAL)
    (tmp_path / "v").mkdir()
    verbose = toy(tmp_path / "v", "hydra.sweeper.console=verbose")
    assert verbose.returncode == 0, verbose.stderr[-3000:]
    assert "Launching 1 jobs locally" in verbose.stdout  # Hydra's launcher lines, and the jobs' log
    trials_lines = [line for line in verbose.stderr.splitlines() if line.startswith("trials ")]
    assert len(trials_lines) == 4 and trials_lines[-1].startswith(FINAL)  # one per batch but the last, + final
    bad = toy(tmp_path, "hydra.sweeper.console=loud")
    assert bad.returncode == 2 and bad.stderr.startswith("error: hydra.sweeper.console: unknown console mode")


@pytest.mark.slow
def test_rbfn_sweep_tables_go_to_the_job_logs(tmp_path: Path) -> None:
    """The real app: the per-trial tables are in each job's log file, not on the console."""
    grid = ["hydra/sweeper=retarget_optuna", "hydra.sweeper.sampler.type=grid", "model.kernel=choice(linear,cubic)"]
    command = [str(BIN / "retarget-lab"), "-m", f"hydra.sweep.dir={tmp_path}/sweep", *grid, "model.shape_search=false"]
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "region " not in result.stdout + result.stderr and result.stdout == ""
    assert result.stderr.splitlines()[-1].startswith("trials 2/2 done, 0 running, 0 failed, 0 pruned | best ")
    for log in sorted((tmp_path / "sweep").glob("*/app.log")):
        assert "region          train        val       test" in log.read_text()


def test_best_per_region_of_a_swept_network_dict() -> None:
    """ann_search sweeps `network={region: ..., hidden: [...]}`: Optuna holds the dict as its override text, and
    the progress line still gives the best of each region (not one global best, always an eyes trial)."""
    trials = [
        trial(0, 0.05, network="{region: upper, hidden: [20,10]}"),
        trial(1, 0.01, network="{region: eyes, hidden: [25,20]}"),
        trial(2, 0.03, network="{region: upper, hidden: [10]}"),
        trial(3, 0.02, network="{hidden: [5], region: lower}"),
    ]
    assert best_text(trials) == "upper 0.03 (#2), eyes 0.01 (#1), lower 0.02 (#3)"
    assert best_text([trial(0, 0.5, network="{hidden: [5]}")]) == "0.5 (#0)"


def test_the_display_counts_the_trials_that_warned() -> None:
    warned = create_trial(state=TrialState.COMPLETE, value=0.1, user_attrs={"warnings": ["region eyes: ..."]})
    quiet = create_trial(state=TrialState.COMPLETE, value=0.2, user_attrs={"warnings": []})
    s = stats([warned, quiet, trial(2, 0.3)])
    assert s.warned == 1
    assert line(s, 3, 10.0, 0.0).endswith(" | 1 with warnings (their metrics.json, job logs; retarget-lab-report)")
    assert "warnings" not in line(stats([quiet]), 1, 10.0, 0.0)  # no count when none warned
