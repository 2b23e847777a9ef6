"""The end of a sweep as hydra-optuna-sweeper ends one: its `Best parameters` / `Best value` lines (or the Pareto
solutions of a multi-objective study) and `optimization_results.yaml` in the sweep dir, in its format; and what
to run next (the report command for where the study is)."""

from __future__ import annotations

import os
import shlex
from pathlib import Path
from typing import Any

import optuna
from omegaconf import OmegaConf
from optuna.trial import TrialState

from retarget_lab.errors import RetargetError
from retarget_lab.sweep.trial import journal_path, storage_kind

from ._params import one_line

RESULTS_FILE = "optimization_results.yaml"  # hydra-optuna-sweeper's name, in the sweep dir
REPORT_NAMES = ("optuna.db", "optuna.journal")  # what retarget-lab-report finds in a sweep dir (reports.tables)


def results(study: optuna.Study) -> dict[str, Any] | None:
    """hydra-optuna-sweeper's results: {name: optuna, best_params, best_value}, or {name, solutions: [{params,
    values}]} (the Pareto set) for several directions; None before any trial completed."""
    if not study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        return None
    if len(study.directions) == 1:
        best = study.best_trial
        return {"name": "optuna", "best_params": dict(best.params), "best_value": best.value}
    solutions = [{"params": dict(t.params), "values": list(t.values)} for t in study.best_trials]
    return {"name": "optuna", "solutions": solutions}


def result_lines(found: dict[str, Any] | None) -> list[str]:
    """The plugin's log lines for `found`, for the console."""
    if found is None:
        return ["Best parameters: none (no trial completed)"]
    if "solutions" not in found:
        return [f"Best parameters: {found['best_params']}", f"Best value: {found['best_value']}"]
    lines = [f"Number of Pareto solutions: {len(found['solutions'])}"]
    return lines + [f"    Values: {s['values']}, Params: {s['params']}" for s in found["solutions"]]


def write_results(sweep_dir: Path, found: dict[str, Any]) -> Path:
    """`optimization_results.yaml`, replaced whole (a reader never sees half a file)."""
    path = sweep_dir / RESULTS_FILE
    part = path.with_name(f".{RESULTS_FILE}.part")
    try:
        part.write_text(OmegaConf.to_yaml(OmegaConf.create(found)))
        os.replace(part, path)
    except OSError as err:
        raise RetargetError(str(path), f"cannot write: {one_line(err)}") from None
    return path


def report_command(sweep_dir: str, url: str, shown: str, study: str) -> str:
    """`retarget-lab-report <sweep dir>` where the report finds the study there, else the storage form."""
    directory = Path(sweep_dir).absolute()
    if _in_dir(directory, url):
        return f"retarget-lab-report {shlex.quote(sweep_dir)}"
    out = shlex.quote(str(Path(sweep_dir) / "report"))
    return f"retarget-lab-report --storage {shlex.quote(shown)} --study {shlex.quote(study)} --out {out}"


def _in_dir(directory: Path, url: str) -> bool:
    """Whether `url` is the storage retarget-lab-report reads from `directory` (its optuna.db, else optuna.journal)."""
    db, journal = (directory / name for name in REPORT_NAMES)
    if url.startswith("sqlite:///"):
        return Path(url[len("sqlite:///") :]) == db
    if storage_kind(url) == "journal":
        return Path(journal_path(url)) == journal and not db.is_file()
    return False
