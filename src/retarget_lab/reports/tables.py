"""A sweep's Optuna study (or studies) and its job directories as tidy pandas tables.

Works on a sweep that is still running or was interrupted: RUNNING and FAIL trials keep their state, a job
directory that is gone or half-written is skipped, and a trial without a curves file (curves.parquet, or curves.csv
from `curves_format=csv`) falls back to the values it reported to Optuna while it ran (the objective split, every
`trial.report_every`-th epoch). The curves table is kept compact (categories, int32), because a 360-trial search
has 5.4 million curve rows.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from omegaconf import OmegaConf
from optuna.storages import BaseStorage
from optuna.trial import FrozenTrial
from scipy.stats import spearmanr

from retarget_lab.errors import RetargetError, few
from retarget_lab.evaluation.uncertainty import bootstrap_interval
from retarget_lab.io.run_files import CURVES, SHAPE_SEARCH, write_csv, write_parquet
from retarget_lab.io.safefile import is_regular, read_text
from retarget_lab.sweep.trial import (
    JOURNAL_PREFIX,
    JOURNAL_SUFFIXES,
    journal_path,
    mask_url,
    open_storage,
    scrub,
    storage_kind,
)

MAX_CONFIG_BYTES = 64 << 20  # a job's config.json, metrics.json or .hydra/config.yaml: kilobytes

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
JOB_CURVE_COLUMNS = ["region", "split", "epoch", "mse"]  # what the tables read of a job's curves file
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

    def write(self, out_dir: Path, curves_csv: bool = False) -> list[Path]:
        """Each table as Parquet in `out_dir`, and as CSV beside it, except the curves (a 360-trial search's
        curves.csv is ~340 MB beside a ~50 MB Parquet file) unless `curves_csv`."""
        written = []
        for name in ("trials", "curves", "shape_search"):
            frame = _parquet_safe(getattr(self, name))
            write_parquet(out_dir / f"{name}.parquet", frame)
            written.append(out_dir / f"{name}.parquet")
            if name != "curves" or curves_csv:
                write_csv(out_dir / f"{name}.csv", frame)
                written.append(out_dir / f"{name}.csv")
        return written


def storage_url(source: str | Path) -> str:
    """The storage URL of `source`: a sweep directory (its optuna.db, else its optuna.journal), a journal file
    (a path ending in .log or .journal, or journal:PATH) or a URL as it is."""
    text = str(source)
    shown = mask_url(text)  # a password never reaches a message
    journal_file = text.endswith(JOURNAL_SUFFIXES) and not Path(text).is_dir()
    if "://" in text or text.startswith(JOURNAL_PREFIX) or journal_file:
        if text.startswith("sqlite:///") and not Path(text[len("sqlite:///") :]).is_file():
            raise RetargetError(shown, "no such SQLite file")
        if storage_kind(text) == "journal" and not Path(journal_path(text)).is_file():
            raise RetargetError(shown, "no such journal file")
        return text
    path = Path(text)
    if not path.is_dir():
        raise RetargetError(text, "no such sweep directory")
    db, journal = path / DB_NAME, path / JOURNAL_NAME
    if db.is_file():
        return f"sqlite:///{db.resolve()}"
    if journal.is_file():  # a sweep whose hydra.sweeper.storage is <sweep dir>/optuna.journal
        return str(journal.resolve())
    raise RetargetError(text, f"no {DB_NAME} here: not a retarget_optuna sweep directory (or not started)")


def connect(url: str) -> BaseStorage:
    try:
        return open_storage(url)
    except RetargetError:  # already one line naming the file (a journal damaged in the middle)
        raise
    except Exception as err:  # a missing driver, a refused connection, a file that is not a database
        problem = scrub(f"cannot open the storage: {' '.join(str(err).split())}", url)
        raise RetargetError(mask_url(url), problem) from None


def study_names(storage: BaseStorage, url: str, wanted: Sequence[str] | None = None) -> list[str]:
    """The studies in `storage`, or the `wanted` ones after checking they exist."""
    names = [s.study_name for s in optuna.get_all_study_summaries(storage, include_best_trial=False)]
    if not names:
        raise RetargetError(mask_url(url), "holds no study yet")
    for name in wanted or ():
        if name not in names:
            raise RetargetError("--study", f"no study '{name}' in {mask_url(url)} (studies: {', '.join(names)})")
    return list(wanted) if wanted else names


def load_sweep(source: str | Path, study: str | Sequence[str] | None = None) -> SweepTables:
    """A sweep directory or storage URL as tables; `study` picks one (or some) of its studies (default: all)."""
    return load_sweeps([source], [study] if isinstance(study, str) else study)


def load_sweeps(sources: Iterable[str | Path], studies: Sequence[str] | None = None) -> SweepTables:
    """Several sweeps (e.g. sigmoid and tanh searches) as one set of tables, told apart by `study`."""
    rows, curves, shapes, params, metrics, names = [], CurveParts(), [], {}, {}, []
    for source in sources:
        url = storage_url(source)
        storage = connect(url)
        present = study_names(storage, url)
        chosen = [s for s in present if s in studies] if studies else present
        if studies and not chosen:
            where = f"none of {', '.join(studies)} in {mask_url(url)}"
            raise RetargetError("--study", f"{where} (studies: {', '.join(present)})")
        for name in chosen:
            loaded = optuna.load_study(study_name=name, storage=storage)
            trials, directions = loaded.get_trials(deepcopy=False), ",".join(d.name.lower() for d in loaded.directions)
            directions = directions if "," in directions else ""
            names.append(name)
            for trial in trials:
                if DISCARDED in trial.user_attrs:
                    continue
                job = JobDir.of(trial)
                row = trial_row(name, trial, job)
                if directions:  # a multi-objective study: reports.pareto reads its front's sense
                    row["directions"] = directions
                row |= frame_intervals(trial, job) | trial_warnings(trial, job)
                params |= dict.fromkeys(trial.params)
                metrics |= dict.fromkeys(k for k in trial.user_attrs if _is_metric(k))
                rows.append(row)
                job_curves = job.curves()
                if job_curves is not None and len(job_curves):  # its columns as they are (the bulk of the report)
                    curves.add_job(name, trial.number, job_curves)
                else:
                    curves.add(trial_curves(name, trial, job, job_curves))
                shapes.append(trial_shapes(name, trial, job, row.get("config/model.kernel")))
    trials_frame = pd.DataFrame(rows)
    return SweepTables(
        trials=trials_frame,
        curves=curves.frame(),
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
        if path is None or not path.is_dir():  # gone, or on another machine: the config the job stored with it
            return cls(None, stored_config(trial), None)
        return cls(path, _job_config(path), _read_json(path / "metrics.json"))

    def csv(self, name: str) -> pd.DataFrame | None:
        if self.path is None or not is_regular(self.path / name):  # not Path.is_file: a FIFO or a huge file
            return None
        try:
            return pd.read_csv(self.path / name)
        except (OSError, ValueError):  # half-written by a job that is still running elsewhere
            return None

    def curves(self) -> pd.DataFrame | None:
        """The job's curves (curves.parquet, else curves.csv): only the columns the tables use. A file without
        them is an error naming it; one that cannot be read yet (half-written by a job still running
        elsewhere) is None, and the trial's reported values stand in."""
        if self.path is None:
            return None
        parquet, csv = self.path / CURVES, self.path / "curves.csv"
        path = parquet if is_regular(parquet) else csv if is_regular(csv) else None
        if path is None:
            return None
        file = None
        try:
            if path == parquet:  # region and split as categories: what CurveParts keeps (~5x faster to read)
                file = pq.ParquetFile(parquet, read_dictionary=["region", "split"])
                columns = file.schema_arrow.names
            else:
                columns = list(pd.read_csv(path, nrows=0).columns)
        except (OSError, ValueError, pa.ArrowException):
            return None
        try:
            # outside the try below: RetargetError is a ValueError, and a file without the columns is an error
            _need_columns(columns, JOB_CURVE_COLUMNS, path, added=())
            try:
                if file is not None:  # one thread: 344 small files, where a pool's start-up costs more than it saves
                    return file.read(columns=JOB_CURVE_COLUMNS, use_threads=False).to_pandas(use_threads=False)
                return pd.read_csv(csv, usecols=JOB_CURVE_COLUMNS)
            except (OSError, ValueError, pa.ArrowException):
                return None
        finally:
            if file is not None:
                file.close()


def trial_row(study: str, trial: FrozenTrial, job: JobDir) -> dict[str, Any]:
    duration = trial.duration.total_seconds() if trial.duration is not None else math.nan
    row: dict[str, Any] = {
        "study": study,
        "number": trial.number,
        "state": trial.state.name,
        # a multi-objective trial has values, not a value (FrozenTrial.value raises): the first, then value_1, ...
        "value": trial.values[0] if trial.values else math.nan,
        **{f"value_{i}": v for i, v in enumerate((trial.values or [])[1:], 1)},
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


def trial_curves(study: str, trial: FrozenTrial, job: JobDir, curves: pd.DataFrame | None = None) -> pd.DataFrame:
    """The job's curves file (`curves`: already read), or else the trial's intermediate values mapped back to
    (region, epoch)."""
    curves = job.curves() if curves is None else curves
    if curves is not None and len(curves):  # study and source constant: one-category columns, cheap to build
        constant = {"study": _constant(study, len(curves)), "source": _constant("job", len(curves))}
        return pd.DataFrame({"trial": np.full(len(curves), trial.number), **constant, **curves}, copy=False)[
            CURVE_COLUMNS
        ]
    if not trial.intermediate_values:
        return pd.DataFrame(columns=CURVE_COLUMNS)
    regions = _regions(job, trial)
    epochs = _config_value(job.config, trial.params, "model.epochs")
    split = _config_value(job.config, trial.params, "objective")
    split = first_objective(split)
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
    _need_columns(search, SHAPE_COLUMNS, job.path / SHAPE_SEARCH, added=("study", "trial", "kernel"))
    return search.assign(study=study, trial=trial.number, kernel=kernel)[SHAPE_COLUMNS]


# ---------------------------------------------------------------------------- uncertainty over frames

FRAME_ERRORS = "frame_errors"  # trial attrs frame_errors/<split>/<region>, metrics.json["frame_errors"]
FRAME_KEYS = "frame_keys"  # trial attrs frame_keys/<split>/take|frame, metrics.json["frame_keys"]: newer runs only


def trial_frame_errors(trial: FrozenTrial, job: JobDir) -> dict[str, dict[str, np.ndarray]]:
    """{split: {region: per-frame squared errors}} of a trial's val and test frames: from its attrs, else its
    job's metrics.json; empty for a trial that stored neither (older runs)."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for key, values in trial.user_attrs.items():
        parts = key.split("/")
        if parts[0] == FRAME_ERRORS and len(parts) == 3 and isinstance(values, list):
            out.setdefault(parts[1], {})[parts[2]] = _floats(values)
    if not out and job.metrics is not None:
        for split, table in (job.metrics.get(FRAME_ERRORS) or {}).items():
            out[split] = {region: _floats(values) for region, values in table.items()}
    return out


def trial_frame_keys(trial: FrozenTrial, job: JobDir) -> dict[str, dict[str, list]]:
    """{split: {"take": [...], "frame": [...]}}: the take and frame number of each per-frame error, from the
    trial's attrs, else its job's metrics.json; a split without both (a run from before they were stored) is
    left out, and its interval then resamples single frames and says so (`uncertainty.bootstrap_interval`)."""
    found: dict[str, dict[str, list]] = {}
    for key, values in trial.user_attrs.items():
        parts = key.split("/")
        if parts[0] == FRAME_KEYS and len(parts) == 3 and isinstance(values, list):
            found.setdefault(parts[1], {})[parts[2]] = values
    if not found and job.metrics is not None:
        found = {s: dict(t) for s, t in (job.metrics.get(FRAME_KEYS) or {}).items() if isinstance(t, dict)}
    return {s: t for s, t in found.items() if isinstance(t.get("take"), list) and isinstance(t.get("frame"), list)}


def frame_intervals(trial: FrozenTrial, job: JobDir) -> dict[str, Any]:
    """mse_lo/<split>/<region> and mse_hi/<split>/<region>: the 95 % bootstrap interval of the trial's MSE over
    its labelled frames (`uncertainty.bootstrap_interval`: neighbouring frames of a take resampled together),
    ci_unit/<split>/<region>: what it resampled, in words (ci_n: the same for a table cell, "9 frames" or
    "6 blocks"), and n_frames/<split>: how many frames it rests on."""
    row: dict[str, Any] = {}
    keys = trial_frame_keys(trial, job)
    for split, table in trial_frame_errors(trial, job).items():
        take, frame = keys.get(split, {}).get("take"), keys.get(split, {}).get("frame")
        for region, errors in table.items():
            usable = take is not None and len(take) == len(frame) == len(errors)
            interval = bootstrap_interval(errors, take if usable else None, frame if usable else None)
            row[f"mse_lo/{split}/{region}"], row[f"mse_hi/{split}/{region}"] = interval
            row[f"ci_unit/{split}/{region}"], row[f"ci_n/{split}/{region}"] = interval.unit, interval.short
            row[f"n_frames/{split}"] = int(np.isfinite(errors).sum())
    return row


def trial_warnings(trial: FrozenTrial, job: JobDir) -> dict[str, Any]:
    """warnings: the run's warnings (shape parameter on its grid's edge, epoch minimum at the last epoch) joined
    by ' | ', from the trial's attrs or its metrics.json; None when it had none."""
    found = trial.user_attrs.get("warnings")
    if found is None and job.metrics is not None:
        found = job.metrics.get("warnings")
    return {"warnings": " | ".join(map(str, found)) if found else None}


def rank_agreement(trials: pd.DataFrame) -> pd.DataFrame:
    """Per study and region: the Spearman rank correlation between the COMPLETE trials' val and test MSE (does
    a selection on val pick what is best on test?), the number of trials, and the test MSE of the val pick
    against the best test MSE. Columns: study, region, trials, spearman, val_pick_test, best_test."""
    rows = []
    done = trials[trials["state"] == "COMPLETE"] if len(trials) else trials
    regions = sorted({c.split("/")[2] for c in done.columns if c.startswith("mse/val/")} - {"overall"})
    for study, mine in done.groupby("study", sort=False):
        for region in regions:
            pair = mine[[f"mse/val/{region}", f"mse/test/{region}"]].apply(pd.to_numeric, errors="coerce").dropna()
            if len(pair) < 3:
                continue
            val, test = pair.iloc[:, 0].to_numpy(), pair.iloc[:, 1].to_numpy()
            rows.append(
                {
                    "study": study,
                    "region": region,
                    "trials": len(pair),
                    "spearman": float(spearmanr(val, test).statistic),
                    "val_pick_test": float(test[np.argmin(val)]),
                    "best_test": float(test.min()),
                }
            )
    return pd.DataFrame(rows, columns=["study", "region", "trials", "spearman", "val_pick_test", "best_test"])


def _floats(values: Sequence[Any]) -> np.ndarray:
    return np.array([np.nan if v is None else _number(v) for v in values], dtype=float)


# ---------------------------------------------------------------------------- helpers


def _need_columns(frame: pd.DataFrame | list[str], columns: Sequence[str], path: Path, added: Sequence[str]) -> None:
    """A job's file must have the columns the report reads (other than those it adds itself)."""
    present = list(frame.columns) if isinstance(frame, pd.DataFrame) else list(frame)
    missing = [c for c in columns if c not in present and c not in added]
    if missing:
        raise RetargetError(str(path), f"missing columns: {few(missing)} (has {few(present)})")


def config_attrs(config: Mapping[str, Any]) -> dict[str, Any]:
    """The trial attrs `config/<key>` a job stores for CONFIG_KEYS (resolved, as plain scalars), so that a report
    from the database alone (job folders on another machine) still names each trial's model, topology, epochs..."""
    return {f"config/{key}": _config_value(config, {}, key) for key in CONFIG_KEYS}


def stored_config(trial: FrozenTrial) -> dict[str, Any] | None:
    """The nested config of the trial's `config/<key>` attrs (config_attrs), or None for a trial without them."""
    config: dict[str, Any] = {}
    for key, value in trial.user_attrs.items():
        if key.startswith("config/"):
            *parents, leaf = key[len("config/") :].split(".")
            node = config
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = value
    return config or None


def _job_config(path: Path) -> dict[str, Any] | None:
    """The resolved job config: config.json (written when the job ends) or Hydra's .hydra/config.yaml."""
    config = _read_json(path / "config.json")
    if config is not None:
        return config
    hydra_config = path / ".hydra" / "config.yaml"
    if not is_regular(hydra_config, MAX_CONFIG_BYTES):
        return None
    try:
        loaded = OmegaConf.create(read_text(hydra_config))
        try:
            return OmegaConf.to_container(loaded, resolve=True)  # type: ignore[return-value]
        except Exception:  # an interpolation that needs Hydra's runtime: keep the raw values
            return OmegaConf.to_container(loaded, resolve=False)  # type: ignore[return-value]
    except Exception:
        return None


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(read_text(path, limit=MAX_CONFIG_BYTES))  # a FIFO or a huge file: RetargetError
    except (OSError, ValueError, RetargetError):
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


def first_objective(value: Any) -> Any:
    """The split of a `config/objective` value: itself, or the first of an objective list ("[val,fit_seconds]")."""
    return value.strip("[]").split(",")[0] if isinstance(value, str) and value.startswith("[") else value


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


class CurveParts:
    """The curve rows of many trials, kept as compact columns and joined once: study, region, split and source as
    categories (one byte a row), trial and epoch as int32, mse as float64. A 360-trial search's 5.4 million rows
    then take ~110 MB, where object strings took ~400 MB."""

    def __init__(self) -> None:
        self.keys: list[tuple[str, int, str]] = []  # (study, trial, source) of each part
        self.columns: dict[str, list] = {c: [] for c in JOB_CURVE_COLUMNS}

    def add(self, frame: pd.DataFrame) -> None:
        """One trial's curves (CURVE_COLUMNS, one study, trial and source)."""
        if not len(frame):
            return
        first = frame.iloc[0]
        self.keys.append((str(first["study"]), int(first["trial"]), str(first["source"])))
        for c in ("region", "split"):
            self.columns[c].append(_string_categories(frame[c]))
        self.columns["epoch"].append(frame["epoch"].to_numpy(np.int32))
        self.columns["mse"].append(frame["mse"].to_numpy(np.float64))

    def add_job(self, study: str, trial: int, curves: pd.DataFrame) -> None:
        """One trial's job curves (JOB_CURVE_COLUMNS): what `add(trial_curves(...))` keeps of them, without
        building the trial's whole curve table first."""
        self.keys.append((study, int(trial), "job"))
        for c in ("region", "split"):
            self.columns[c].append(_string_categories(curves[c]))
        self.columns["epoch"].append(curves["epoch"].to_numpy(np.int32))
        self.columns["mse"].append(curves["mse"].to_numpy(np.float64))

    def frame(self) -> pd.DataFrame:
        if not self.keys:
            return pd.DataFrame(columns=CURVE_COLUMNS)
        sizes = np.array([len(e) for e in self.columns["epoch"]])
        out = {
            "study": _repeated_category([k[0] for k in self.keys], sizes),
            "trial": np.repeat(np.array([k[1] for k in self.keys], dtype=np.int32), sizes),
            "source": _repeated_category([k[2] for k in self.keys], sizes),
        }
        # one column at a time, dropping its parts as it is joined, so the parts and the result never both
        # exist whole
        for c in ("region", "split"):
            out[c] = pd.api.types.union_categoricals(self.columns.pop(c), sort_categories=True)
        for c in ("epoch", "mse"):
            out[c] = np.concatenate(self.columns.pop(c))
        return pd.DataFrame(out, copy=False)[CURVE_COLUMNS]


def _constant(value: str, n: int) -> pd.Categorical:
    return pd.Categorical.from_codes(np.zeros(n, dtype=np.int8), [value])


def _string_categories(column: pd.Series) -> pd.Categorical:
    """`column` as a Categorical of strings. A column read as categories already (a job's curves.parquet) is kept
    as it is, less unused categories: the same values and categories as converting its strings."""
    if isinstance(column.dtype, pd.CategoricalDtype) and pd.api.types.is_string_dtype(column.dtype.categories.dtype):
        values = column.array
        counts = np.bincount(values.codes + 1, minlength=len(values.categories) + 1)
        if counts[0] == 0:  # no missing value (it would become the string "nan" below)
            return values if counts.all() else values.remove_unused_categories()
    return pd.Categorical(column.astype(str))


def _repeated_category(values: list[str], sizes: np.ndarray) -> pd.Categorical:
    categories = sorted(set(values))
    codes = np.array([categories.index(v) for v in values], dtype=np.int8 if len(categories) < 128 else np.int32)
    return pd.Categorical.from_codes(np.repeat(codes, sizes), categories)


def _concat(frames: list[pd.DataFrame], columns: list[str]) -> pd.DataFrame:
    frames = [f for f in frames if len(f)]
    if not frames:
        return pd.DataFrame(columns=columns)
    return pd.concat(frames, ignore_index=True)


def _parquet_safe(frame: pd.DataFrame) -> pd.DataFrame:
    """Parquet wants one type per column: a column that mixes types (True and "none") becomes text. The frame
    itself when no column does (no copy of a large curves table)."""
    mixed = {}
    for column in frame.columns:
        if frame[column].dtype == object:
            kinds = {type(v) for v in frame[column] if v is not None and not (isinstance(v, float) and math.isnan(v))}
            if len(kinds) > 1:
                mixed[column] = frame[column].map(lambda v: None if v is None else str(v))
    return frame.assign(**mixed) if mixed else frame
