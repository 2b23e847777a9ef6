"""A sweep's Optuna study (or studies) and its job directories as tidy pandas tables.

Works on a sweep that is still running or was interrupted: RUNNING and FAIL trials keep their state, a job
directory that is gone or half-written is skipped, and a trial without curves.csv falls back to the values it
reported to Optuna while it ran (the objective split, every `trial.report_every`-th epoch).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import optuna
import pandas as pd
from omegaconf import OmegaConf
from optuna.storages import BaseStorage
from optuna.trial import FrozenTrial

from retarget_lab.errors import RetargetError
from retarget_lab.results import CURVES, SHAPE_SEARCH, write_csv
from retarget_lab.trial import JOURNAL_PREFIX, open_storage

DB_NAME = "optuna.db"
JOURNAL_NAME = "optuna.journal"  # the journal-file storage's name in a sweep directory (docs/population_sweeps.md)
DISCARDED = "discarded"  # user attr of a trial that never ran to its end (hydra_plugins...._ledger)
HIDDEN_ATTRS = ("sweeper", DISCARDED)  # bookkeeping, not results
DEFAULT_REGIONS = ("upper", "eyes", "lower")  # the pipeline's order when a job left no metrics.json
# Resolved job-config values every table row carries as `config/<key>`, whatever the sweep swept and however
# it named the param (e.g. `+sweeps/scale@preprocess=none` is `config/preprocess.scale` "none").
CONFIG_KEYS = (
    "model.name",
    "model.kernel",
    "model.select_on",
    "model.activation",
    "model.trainer",
    "model.init",
    "model.optimizer",
    "model.learning_rate",
    "model.hidden",
    "model.region_hidden",
    "model.epochs",
    "preprocess.regions",
    "preprocess.whiten",
    "preprocess.scale",
    "preprocess.pca_variance",
    "region",
    "objective",
)
CURVE_COLUMNS = ["study", "trial", "region", "split", "epoch", "mse", "source"]
SHAPE_COLUMNS = ["study", "trial", "kernel", "region", "epsilon", "split", "mse"]

optuna.logging.set_verbosity(optuna.logging.WARNING)


@dataclass
class SweepTables:
    """One sweep (one or more studies) as DataFrames; `params` and `metrics` name the trials' columns."""

    trials: pd.DataFrame  # one row per trial
    curves: pd.DataFrame  # one row per (trial, region, split, epoch)
    shape_search: pd.DataFrame  # one row per (trial, region, epsilon, split)
    params: list[str] = field(default_factory=list)
    metrics: list[str] = field(default_factory=list)
    studies: list[str] = field(default_factory=list)

    def write(self, out_dir: Path) -> list[Path]:
        """Each table as Parquet and CSV in `out_dir`."""
        out_dir.mkdir(parents=True, exist_ok=True)
        written = []
        for name in ("trials", "curves", "shape_search"):
            frame = _parquet_safe(getattr(self, name))
            frame.to_parquet(out_dir / f"{name}.parquet", index=False)
            write_csv(out_dir / f"{name}.csv", frame)
            written += [out_dir / f"{name}.parquet", out_dir / f"{name}.csv"]
        return written


def storage_url(source: str | Path) -> str:
    """The storage URL of `source`: a sweep directory (its optuna.db, else its optuna.journal) or a URL as it is."""
    text = str(source)
    if "://" in text or text.startswith(JOURNAL_PREFIX):
        if text.startswith("sqlite:///") and not Path(text[len("sqlite:///") :]).is_file():
            raise RetargetError(text, "no such SQLite file")
        if text.startswith(JOURNAL_PREFIX) and not Path(text[len(JOURNAL_PREFIX) :]).is_file():
            raise RetargetError(text, "no such journal file")
        return text
    path = Path(text)
    if not path.is_dir():
        raise RetargetError(text, "no such sweep directory")
    db, journal = path / DB_NAME, path / JOURNAL_NAME
    if db.is_file():
        return f"sqlite:///{db.resolve()}"
    if journal.is_file():  # a sweep run with hydra.sweeper.storage=journal:<sweep dir>/optuna.journal
        return f"{JOURNAL_PREFIX}{journal.resolve()}"
    raise RetargetError(text, f"no {DB_NAME} here: not a retarget_optuna sweep directory (or not started)")


def connect(url: str) -> BaseStorage:
    try:
        return open_storage(url)
    except Exception as err:  # a missing driver, a refused connection, a file that is not a database
        raise RetargetError(url, f"cannot open the storage: {' '.join(str(err).split())}") from None


def study_names(storage: BaseStorage, url: str, wanted: Sequence[str] | None = None) -> list[str]:
    """The studies in `storage`, or the `wanted` ones after checking they exist."""
    names = [s.study_name for s in optuna.get_all_study_summaries(storage, include_best_trial=False)]
    if not names:
        raise RetargetError(url, "holds no study yet")
    for name in wanted or ():
        if name not in names:
            raise RetargetError("--study", f"no study '{name}' in {url} (studies: {', '.join(names)})")
    return list(wanted) if wanted else names


def load_sweep(source: str | Path, study: str | Sequence[str] | None = None) -> SweepTables:
    """A sweep directory or storage URL as tables; `study` picks one (or some) of its studies (default: all)."""
    return load_sweeps([source], [study] if isinstance(study, str) else study)


def load_sweeps(sources: Iterable[str | Path], studies: Sequence[str] | None = None) -> SweepTables:
    """Several sweeps (e.g. sigmoid and tanh searches) as one set of tables, told apart by `study`."""
    rows, curves, shapes, params, metrics, names = [], [], [], {}, {}, []
    for source in sources:
        url = storage_url(source)
        storage = connect(url)
        present = study_names(storage, url)
        chosen = [s for s in present if s in studies] if studies else present
        if studies and not chosen:
            raise RetargetError("--study", f"none of {', '.join(studies)} in {url} (studies: {', '.join(present)})")
        for name in chosen:
            trials = optuna.load_study(study_name=name, storage=storage).get_trials(deepcopy=False)
            names.append(name)
            for trial in trials:
                if DISCARDED in trial.user_attrs:
                    continue
                job = JobDir.of(trial)
                row = trial_row(name, trial, job)
                params |= dict.fromkeys(trial.params)
                metrics |= dict.fromkeys(k for k in trial.user_attrs if _is_metric(k))
                rows.append(row)
                curves.append(trial_curves(name, trial, job))
                shapes.append(trial_shapes(name, trial, job, row.get("config/model.kernel")))
    trials_frame = pd.DataFrame(rows)
    return SweepTables(
        trials=trials_frame,
        curves=_concat(curves, CURVE_COLUMNS),
        shape_search=_concat(shapes, SHAPE_COLUMNS),
        params=list(params),
        metrics=list(metrics),
        studies=names,
    )


# ---------------------------------------------------------------------------- one trial


@dataclass
class JobDir:
    """What a trial's job directory still holds (None where it is gone or was not written yet)."""

    path: Path | None
    config: dict[str, Any] | None
    metrics: dict[str, Any] | None

    @classmethod
    def of(cls, trial: FrozenTrial) -> JobDir:
        text = trial.user_attrs.get("job_dir")
        path = Path(text) if text else None
        if path is None or not path.is_dir():
            return cls(None, None, None)
        return cls(path, _job_config(path), _read_json(path / "metrics.json"))

    def csv(self, name: str) -> pd.DataFrame | None:
        if self.path is None or not (self.path / name).is_file():
            return None
        try:
            return pd.read_csv(self.path / name)
        except (OSError, ValueError):  # half-written by a job that is still running elsewhere
            return None


def trial_row(study: str, trial: FrozenTrial, job: JobDir) -> dict[str, Any]:
    duration = trial.duration.total_seconds() if trial.duration is not None else math.nan
    row: dict[str, Any] = {
        "study": study,
        "number": trial.number,
        "state": trial.state.name,
        "value": trial.value if trial.value is not None else math.nan,
        "datetime_start": trial.datetime_start,
        "datetime_complete": trial.datetime_complete,
        "duration_s": duration,
    }
    row |= dict(trial.params)
    row |= {k: _number(v) for k, v in trial.user_attrs.items() if _is_metric(k)}
    row["fail_reason"] = trial.user_attrs.get("fail_reason")
    row["job_dir"] = trial.user_attrs.get("job_dir")
    for key in CONFIG_KEYS:
        row[f"config/{key}"] = _config_value(job.config, trial.params, key)
    return row


def trial_curves(study: str, trial: FrozenTrial, job: JobDir) -> pd.DataFrame:
    """The job's curves.csv, or else the trial's intermediate values mapped back to (region, epoch)."""
    curves = job.csv(CURVES)
    if curves is not None and len(curves):
        curves = curves.assign(study=study, trial=trial.number, source="job")
        return curves[CURVE_COLUMNS]
    if not trial.intermediate_values:
        return pd.DataFrame(columns=CURVE_COLUMNS)
    regions = _regions(job, trial)
    epochs = _config_value(job.config, trial.params, "model.epochs")
    split = _config_value(job.config, trial.params, "objective")
    rows = []
    for step, value in sorted(trial.intermediate_values.items()):
        if len(regions) > 1 and isinstance(epochs, int) and epochs > 0:
            index = min((step - 1) // epochs, len(regions) - 1)
            region, epoch = regions[index], step - index * epochs
        else:
            region, epoch = regions[0], step
        rows.append((study, trial.number, region, split if isinstance(split, str) else "val", epoch, value, "optuna"))
    return pd.DataFrame(rows, columns=CURVE_COLUMNS)


def trial_shapes(study: str, trial: FrozenTrial, job: JobDir, kernel: Any) -> pd.DataFrame:
    search = job.csv(SHAPE_SEARCH)
    if search is None or not len(search):
        return pd.DataFrame(columns=SHAPE_COLUMNS)
    return search.assign(study=study, trial=trial.number, kernel=kernel)[SHAPE_COLUMNS]


# ---------------------------------------------------------------------------- helpers


def _job_config(path: Path) -> dict[str, Any] | None:
    """The resolved job config: config.json (written when the job ends) or Hydra's .hydra/config.yaml."""
    config = _read_json(path / "config.json")
    if config is not None:
        return config
    hydra_config = path / ".hydra" / "config.yaml"
    if not hydra_config.is_file():
        return None
    try:
        loaded = OmegaConf.load(hydra_config)
        try:
            return OmegaConf.to_container(loaded, resolve=True)  # type: ignore[return-value]
        except Exception:  # an interpolation that needs Hydra's runtime: keep the raw values
            return OmegaConf.to_container(loaded, resolve=False)  # type: ignore[return-value]
    except Exception:
        return None


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _config_value(config: Mapping[str, Any] | None, params: Mapping[str, Any], key: str) -> Any:
    """`key` from the job config, else from a param of that name, as a plain scalar (lists as text)."""
    value: Any = None
    found = False
    if config is not None:
        node: Any = config
        for part in key.split("."):
            if not isinstance(node, Mapping) or part not in node:
                break
            node = node[part]
        else:
            value, found = node, True
    if not found and key in params:
        value = params[key]
    return _scalar(value)


def _scalar(value: Any) -> Any:
    if value is None:
        return "none"
    if isinstance(value, Mapping):
        return " ".join(f"{k}:{_scalar(v)}" for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(str(_scalar(v)) for v in value) + "]"
    return value


def _regions(job: JobDir, trial: FrozenTrial) -> list[str]:
    region = _config_value(job.config, trial.params, "region")
    if isinstance(region, str) and region != "none":
        return [region]
    if job.metrics is not None and job.metrics.get("regions"):
        return list(job.metrics["regions"])
    if _config_value(job.config, trial.params, "preprocess.regions") is False:
        return ["face"]
    return list(DEFAULT_REGIONS)


def _is_metric(key: str) -> bool:
    return key.startswith(("mse/", "baseline_mse/", "pca_components/")) or key == "fit_seconds"


def _number(value: Any) -> Any:
    """Metric attrs as numbers (the sweeper stores NaN and inf as text)."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def _concat(frames: list[pd.DataFrame], columns: list[str]) -> pd.DataFrame:
    frames = [f for f in frames if len(f)]
    if not frames:
        return pd.DataFrame(columns=columns)
    return pd.concat(frames, ignore_index=True)


def _parquet_safe(frame: pd.DataFrame) -> pd.DataFrame:
    """Parquet wants one type per column: a column that mixes types (True and "none") becomes text."""
    out = frame.copy()
    for column in out.columns:
        if out[column].dtype == object:
            kinds = {type(v) for v in out[column] if v is not None and not (isinstance(v, float) and math.isnan(v))}
            if len(kinds) > 1:
                out[column] = out[column].map(lambda v: None if v is None else str(v))
    return out
