"""Callbacks of a sweep (`hydra.sweeper.callbacks`) and an MLflow logger of every trial.

`hydra.sweeper.callbacks` is a list of `{_target_: dotted.name, key: value, ...}`, each an Optuna callback:
a class instantiated with the other keys (`optuna_integration.MLflowCallback`, `MLflowLogger` here) or a plain
function `f(study, trial)` given without keys. The sweeper calls each after every trial it tells (a
population job's trials one by one), as `study.optimize(callbacks=...)` does, with the study and the told
`FrozenTrial`. A target that accepts `sweep_dir` and is not given one receives the sweep folder.

`MLflowLogger` writes one MLflow run per trial under the experiment named after the study: the trial's params,
its final value and numeric user attrs (the job's metrics, `mse/val/overall`, ...) as metrics, the curve the job
reported (the objective split's MSE every `trial.report_every` epochs) as the step series `objective`, its
other attrs and the study's provenance (retarget_lab.experiments.provenance) as tags. The store: a tracking URI
(`http://host:port` of `mlflow server`, any URI MLflow takes), else $MLFLOW_TRACKING_URI, else a local store
inside the sweep folder (`sqlite:///<sweep_dir>/mlflow.db`; MLflow 3 no longer writes its old `./mlruns` folder).

No Hydra here; mlflow is imported only by MLflowLogger (`pip install "retarget-lab[mlflow]"`).
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import logging
import math
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import optuna
from optuna.storages import BaseStorage
from optuna.trial import FrozenTrial, TrialState

from retarget_lab.errors import RetargetError

Callback = Callable[[optuna.Study, FrozenTrial], None]
WHERE = "hydra.sweeper.callbacks"
MAX_TAG = 5000  # MLflow refuses longer tag values (8000 on a file store, less on some servers)
STATUS = {TrialState.COMPLETE: "FINISHED", TrialState.FAIL: "FAILED", TrialState.PRUNED: "KILLED"}


def make_callbacks(specs: Sequence[Any] | None, sweep_dir: str | Path) -> list[Callback]:
    """The callbacks of `hydra.sweeper.callbacks`, built before the sweep touches its storage; RetargetError
    naming the entry for a target that cannot be imported, is not callable or refuses its keys."""
    if specs is None:
        return []
    if isinstance(specs, (str, Mapping)) or not isinstance(specs, Sequence):
        raise RetargetError(WHERE, f"must be a list of {{_target_: ..., key: value}}, got {type(specs).__name__}")
    return [_make(spec, f"{WHERE}[{i}]", sweep_dir) for i, spec in enumerate(specs)]


def _make(spec: Any, where: str, sweep_dir: str | Path) -> Callback:
    if not isinstance(spec, Mapping) or not isinstance(spec.get("_target_"), str):
        raise RetargetError(where, "must be a mapping with a _target_ (a dotted name) and its keyword arguments")
    kwargs = {str(k): v for k, v in spec.items() if k != "_target_"}
    target = _import(spec["_target_"], f"{where}._target_")
    if not inspect.isclass(target):
        if kwargs:
            raise RetargetError(where, f"{spec['_target_']} is a function: it takes no keys ({', '.join(kwargs)})")
        return target
    params = inspect.signature(target).parameters
    if "sweep_dir" in params and "sweep_dir" not in kwargs:
        kwargs["sweep_dir"] = str(sweep_dir)
    try:
        made = target(**kwargs)
    except RetargetError:
        raise
    except Exception as err:  # an unknown key, a value the class refuses, a missing optional package
        raise RetargetError(where, f"{spec['_target_']}: {type(err).__name__}: {_line(err)}") from None
    if not callable(made):
        raise RetargetError(where, f"{spec['_target_']}(...) is not callable as callback(study, trial)")
    return made


def _import(name: str, where: str) -> Any:
    module, _, attr = name.rpartition(".")
    try:
        found = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError, ValueError) as err:
        raise RetargetError(where, f"cannot import {name!r} ({_line(err)})") from None
    if not callable(found):
        raise RetargetError(where, f"{name!r} is not a class or function")
    return found


class Callbacks:
    """The sweep's callbacks, called for each told trial. A callback that raises does not stop the sweep (the
    trial is stored in the study whatever it does): the first failure of each is one warning line."""

    def __init__(self, callbacks: list[Callback]) -> None:
        self.callbacks = callbacks
        self.failed: dict[int, int] = {}  # callback index -> failures so far

    def told(self, study: optuna.Study, storage: BaseStorage, trial_id: int, say: Callable[[str], None]) -> None:
        """Call every callback with `study` and trial `trial_id` as told (state, value, attrs, curve)."""
        if not self.callbacks:
            return
        trial = storage.get_trial(trial_id)
        for index, callback in enumerate(self.callbacks):
            try:
                callback(study, trial)
            except Exception as err:
                self.failed[index] = self.failed.get(index, 0) + 1
                if self.failed[index] == 1:
                    say(
                        f"warning: {WHERE}[{index}]: failed on trial #{trial.number} ({type(err).__name__}: "
                        f"{_line(err)}); the trial is stored in the study; later failures of it are not shown"
                    )


class MLflowLogger:
    """An Optuna callback writing each finished trial as an MLflow run (see the module docstring)."""

    def __init__(
        self, tracking_uri: str | None = None, experiment: str | None = None, sweep_dir: str | None = None
    ) -> None:
        if importlib.util.find_spec("mlflow") is None:
            raise RetargetError(WHERE, 'MLflowLogger needs mlflow: pip install "retarget-lab[mlflow]"')
        if tracking_uri is None:
            tracking_uri = os.environ.get("MLFLOW_TRACKING_URI") or None
        if tracking_uri is None:
            # MLflow 3's file store (./mlruns) is read-only ("maintenance mode"): a SQLite file is its local store
            tracking_uri = f"sqlite:///{Path(sweep_dir or '.').absolute() / 'mlflow.db'}"
        self.tracking_uri = str(tracking_uri)
        self.experiment = experiment
        self._client = None  # made at the first trial: nothing is written before the sweep starts
        self._experiment_ids: dict[str, str] = {}

    @property
    def client(self) -> Any:
        if self._client is None:
            from mlflow.tracking import MlflowClient

            for name in ("mlflow", "alembic"):  # "Creating initial MLflow database tables..." amid the progress
                logging.getLogger(name).setLevel(logging.WARNING)
            self._client = MlflowClient(tracking_uri=self.tracking_uri)
        return self._client

    def __call__(self, study: optuna.Study, trial: FrozenTrial) -> None:
        from mlflow.entities import Metric, Param, RunTag

        experiment_id = self._experiment_id(self.experiment or study.study_name)
        tags = {"optuna.study": study.study_name, "optuna.trial": str(trial.number), "optuna.state": trial.state.name}
        tags |= _flat("provenance", study.user_attrs.get("provenance_last", {}))
        metrics, attrs = _metrics(trial)
        tags |= {f"attr.{k}": v for k, v in attrs.items()}
        start = _ms(trial.datetime_start)
        run = self.client.create_run(experiment_id, start_time=start, run_name=f"trial-{trial.number}")
        run_id = run.info.run_id
        params = [Param(k, _text(v)) for k, v in sorted(trial.params.items())]
        tag_rows = [RunTag(k, _text(v)) for k, v in sorted(tags.items())]
        stamp = _ms(trial.datetime_complete) or start or 0
        metric_rows = [Metric(k, v, stamp, 0) for k, v in sorted(metrics.items())]
        metric_rows += [
            Metric("objective", float(v), stamp, int(step))
            for step, v in sorted(trial.intermediate_values.items())
            if math.isfinite(v)
        ]
        try:
            for rows, size, key in ((params, 100, "params"), (tag_rows, 100, "tags"), (metric_rows, 1000, "metrics")):
                for i in range(0, len(rows), size):  # MLflow's log_batch limits
                    self.client.log_batch(run_id, **{key: rows[i : i + size]})
        except Exception:  # a run half written is marked so, not left RUNNING
            self.client.set_terminated(run_id, status="FAILED")
            raise
        self.client.set_terminated(
            run_id, status=STATUS.get(trial.state, "FAILED"), end_time=_ms(trial.datetime_complete)
        )

    def _experiment_id(self, name: str) -> str:
        if name not in self._experiment_ids:
            found = self.client.get_experiment_by_name(name)
            if found is None:
                try:
                    self._experiment_ids[name] = self.client.create_experiment(name)
                except Exception:  # another sweeper of the study created it meanwhile
                    found = self.client.get_experiment_by_name(name)
                    if found is None:
                        raise
            if found is not None:
                self._experiment_ids[name] = found.experiment_id
        return self._experiment_ids[name]


def _metrics(trial: FrozenTrial) -> tuple[dict[str, float], dict[str, Any]]:
    """(the final value and every finite numeric user attr, the other user attrs)."""
    metrics: dict[str, float] = {}
    values = trial.values or []
    for i, value in enumerate(values):  # one objective: `value`; several (a Pareto sweep): `value/0`, `value/1`, ...
        if math.isfinite(value):
            metrics["value" if len(values) == 1 else f"value/{i}"] = float(value)
    others = {}
    for key, value in trial.user_attrs.items():
        numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
        if numeric and math.isfinite(value):
            metrics[key] = float(value)
        else:
            others[key] = value
    return metrics, others


def _flat(prefix: str, value: Any) -> dict[str, Any]:
    """Nested mappings as dotted keys: {"git": {"commit": c}} -> {"provenance.git.commit": c}."""
    if not isinstance(value, Mapping):
        return {prefix: value}
    out: dict[str, Any] = {}
    for key, inner in value.items():
        out |= _flat(f"{prefix}.{key}", inner)
    return out


def _text(value: Any) -> str:
    text = str(value)
    return text if len(text) <= MAX_TAG else text[: MAX_TAG - 3] + "..."


def _ms(when: Any) -> int | None:
    return None if when is None else int(when.timestamp() * 1000)


def _line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text[:300] if text else type(err).__name__
