"""The job side of a sweep: report per-epoch values to the job's Optuna trial and learn whether to stop early.

The `retarget_optuna` sweeper fills a job's config block `trial` with `storage` (a URL), `study` (a name) and
`id` (the trial's id in the storage); the block also holds `report_every`. `open_reporter(cfg.trial)` turns
those plain values into a `TrialReporter` that reaches the trial through the storage, so it works in whichever
process runs the job: the sweeper's own (Hydra's basic launcher), a joblib worker, or a SLURM node. Outside a
sweep (`id` is null) it returns a `NullReporter` whose methods do nothing, so the training code is the same.

A job that decides to stop raises `optuna.TrialPruned`; the sweeper records the trial as PRUNED.

Writes per trial are bounded: `report` writes one intermediate value every `report_every`-th step plus the
last step reported (written by `close`, i.e. when the `with` block ends), so at most
ceil(steps / report_every) + 1 rows; `set_user_attrs` writes one row per key. `should_prune` only reads, and
only right after a step that was written.

No Hydra here: a notebook can build a reporter from hand-written values.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Any

import optuna
from optuna.pruners import BasePruner, HyperbandPruner, MedianPruner, NopPruner
from optuna.storages import BaseStorage, RDBStorage
from optuna.storages.journal import JournalFileBackend, JournalStorage

from retarget_lab.errors import RetargetError

JOURNAL_PREFIX = "journal:"
PRUNER_ATTR = "pruner"  # study user attr: the pruner spec, written by the sweeper, read by every job
PRUNERS = ("median", "hyperband", "none")


@functools.cache
def open_storage(url: str) -> BaseStorage:
    """The Optuna storage behind `url`: `journal:PATH` for a journal file, anything else an RDB URL.

    Cached so that a sweeper and the jobs it runs in the same process share one connection pool.
    """
    if url.startswith(JOURNAL_PREFIX):
        return JournalStorage(JournalFileBackend(url[len(JOURNAL_PREFIX) :]))
    # SQLite serialises writers; wait for a concurrent sweep's write instead of failing at once.
    engine_kwargs = {"connect_args": {"timeout": 60}} if url.startswith("sqlite") else None
    return RDBStorage(url, engine_kwargs=engine_kwargs)


def make_pruner(spec: Mapping[str, Any] | None) -> BasePruner:
    """An Optuna pruner from the sweeper's `pruner` config (stored with the study, so every job agrees)."""
    spec = dict(spec or {})
    kind = spec.get("type", "none")
    if kind == "none":
        return NopPruner()
    if kind == "median":
        return MedianPruner(
            n_startup_trials=spec.get("n_startup_trials", 5),
            n_warmup_steps=spec.get("n_warmup_steps", 0),
            interval_steps=spec.get("interval_steps", 1),
        )
    if kind == "hyperband":
        return HyperbandPruner(
            min_resource=spec.get("min_resource", 1),
            max_resource=spec.get("max_resource", "auto"),
            reduction_factor=spec.get("reduction_factor", 3),
        )
    raise RetargetError("hydra.sweeper.pruner.type", f"unknown pruner '{kind}' (known: {', '.join(PRUNERS)})")


class NullReporter:
    """The reporter of a plain run: the same interface as `TrialReporter`, doing nothing."""

    def report(self, step: int, value: float) -> None:
        """Record `value` (e.g. the test MSE) at `step` (e.g. the epoch)."""

    def should_prune(self) -> bool:
        """Whether the pruner asks the job to stop after the latest step; the job then raises TrialPruned."""
        return False

    def set_user_attrs(self, attrs: Mapping[str, Any]) -> None:
        """Store extra metrics (JSON-serialisable values) with the trial."""

    def close(self) -> None:
        """Write what is still buffered (the last step)."""

    def __enter__(self) -> NullReporter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class TrialReporter(NullReporter):
    """Reports to the running trial `trial_id` of study `study` in the storage at `storage`."""

    def __init__(self, storage: str, study: str, trial_id: int, report_every: int = 1) -> None:
        if not isinstance(report_every, int) or report_every < 1:
            raise RetargetError("trial.report_every", f"must be a positive integer, got {report_every!r}")
        self.report_every = report_every
        store = open_storage(storage)
        pruner = make_pruner(store.get_study_user_attrs(store.get_study_id_from_name(study)).get(PRUNER_ATTR))
        self._trial = optuna.trial.Trial(optuna.load_study(study_name=study, storage=store, pruner=pruner), trial_id)
        self._pending: tuple[int, float] | None = None  # the latest step, when it was not written yet
        self._written = False  # whether the latest report() was written, so the pruner has news to judge

    def report(self, step: int, value: float) -> None:
        self._written = step % self.report_every == 0
        if self._written:
            self._trial.report(float(value), step)
            self._pending = None
        else:
            self._pending = (step, float(value))

    def should_prune(self) -> bool:
        return self._written and self._trial.should_prune()

    def set_user_attrs(self, attrs: Mapping[str, Any]) -> None:
        for key, value in attrs.items():
            self._trial.set_user_attr(key, _plain(value))

    def close(self) -> None:
        if self._pending is not None:
            step, value = self._pending
            self._trial.report(value, step)
            self._pending = None


def open_reporter(trial: Mapping[str, Any] | None) -> NullReporter:
    """The reporter for a job with config block `trial`: a TrialReporter inside a sweep, else a no-op."""
    if trial is None or trial.get("id") is None:
        return NullReporter()
    return TrialReporter(
        storage=str(trial["storage"]),
        study=str(trial["study"]),
        trial_id=int(trial["id"]),
        report_every=trial.get("report_every") or 1,
    )


def _plain(value: Any) -> Any:
    """numpy scalars -> Python numbers so the storage can serialise them; NaN and inf as strings (JSON)."""
    if hasattr(value, "item") and callable(value.item):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value
