"""Factories: the storage URL a job can use, the Optuna storage, sampler and study."""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path
from typing import Any

import optuna
from optuna.pruners import BasePruner
from optuna.samplers import BaseSampler, BruteForceSampler, CmaEsSampler, RandomSampler, TPESampler
from optuna.storages import BaseStorage

from retarget_lab.errors import RetargetError
from retarget_lab.trial import JOURNAL_PREFIX, open_storage

from ._params import one_line

SAMPLERS = ("tpe", "random", "grid", "cmaes", "bruteforce")
EXHAUSTIVE = ("grid", "bruteforce")  # samplers that visit each point of a discrete space once
SQLITE_PREFIX = "sqlite:///"


def absolute_storage_url(url: str) -> str:
    """`url` with a relative SQLite or journal path made absolute, so that jobs that change directory or run
    elsewhere reach the same file; the file's folder is created."""
    for prefix in (SQLITE_PREFIX, JOURNAL_PREFIX):
        if url.startswith(prefix) and url != SQLITE_PREFIX + ":memory:":
            path = Path(url[len(prefix) :]).expanduser().absolute()
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise RetargetError("hydra.sweeper.storage", f"cannot create {path.parent}: {one_line(err)}") from None
            return prefix + str(path)
    return url


def connect(url: str, attempts: int = 5) -> BaseStorage:
    for attempt in range(attempts):
        try:
            return open_storage(url)
        except Exception as err:  # a missing driver, a refused connection, a file that is not a database...
            # Processes opening a new storage together (workers, a report) race to create its tables and to
            # stamp its schema version ("table ... already exists", "UNIQUE constraint failed:
            # alembic_version...", "database is locked"): the loser tries again and finds them made.
            racing = any(s in str(err) for s in ("already exists", "alembic_version", "database is locked"))
            if racing and attempt + 1 < attempts:
                time.sleep(0.2 * (attempt + 1))
                continue
            raise RetargetError("hydra.sweeper.storage", f"cannot open {url}: {one_line(err)}") from None
    raise AssertionError("unreachable")


def make_sampler(conf: Any) -> BaseSampler:
    """The sampler of `hydra.sweeper.sampler`. For `grid` the sweeper picks the points itself (Optuna's
    GridSampler can hand one point to two concurrent processes); the study's sampler is then unused."""
    kind, seed = conf.type, conf.seed
    if kind == "tpe":
        return TPESampler(
            seed=seed,
            n_startup_trials=conf.n_startup_trials,
            multivariate=conf.multivariate,
            constant_liar=conf.constant_liar,
        )
    if kind in ("random", "grid"):
        return RandomSampler(seed=seed)
    if kind == "bruteforce":
        return BruteForceSampler(seed=seed)
    if kind == "cmaes":
        if importlib.util.find_spec("cmaes") is None:
            raise RetargetError("hydra.sweeper.sampler.type", "cmaes needs the 'cmaes' package: pip install cmaes")
        return CmaEsSampler(seed=seed, n_startup_trials=conf.n_startup_trials)
    raise RetargetError("hydra.sweeper.sampler.type", f"unknown sampler '{kind}' (known: {', '.join(SAMPLERS)})")


def open_study(
    storage: BaseStorage, url: str, name: str, direction: str, sampler: BaseSampler, pruner: BasePruner
) -> optuna.Study:
    """Load study `name` or create it; a stored study that optimises the other way is an error (untouched)."""
    try:
        study = optuna.load_study(study_name=name, storage=storage, sampler=sampler, pruner=pruner)
    except KeyError:  # not there yet; another process may be creating it right now, hence load_if_exists
        study = optuna.create_study(
            study_name=name,
            storage=storage,
            sampler=sampler,
            pruner=pruner,
            direction=direction,
            load_if_exists=True,
        )
    stored = [d.name.lower() for d in study.directions]
    if stored != [direction]:
        raise RetargetError(
            "hydra.sweeper.direction",
            f"'{direction}' but study '{name}' in {url} was created to {' and '.join(stored)}; "
            "use that direction or another study_name",
        )
    return study
