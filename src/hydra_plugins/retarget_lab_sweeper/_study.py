"""Factories: the storage URL a job can use, the Optuna storage, sampler and study."""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import optuna
from omegaconf import OmegaConf
from optuna.pruners import BasePruner
from optuna.samplers import BaseSampler, BruteForceSampler, CmaEsSampler, GridSampler, RandomSampler, TPESampler
from optuna.storages import BaseStorage

from retarget_lab.errors import RetargetError
from retarget_lab.sweep.trial import JOURNAL_PREFIX, check_url, open_storage, scrub, storage_kind

from ._params import one_line
from .config import SAMPLER_DEFAULTS, SamplerConf

SAMPLERS = ("tpe", "random", "grid", "cmaes", "bruteforce")
EXHAUSTIVE = ("grid", "bruteforce")  # samplers that visit each point of a discrete space once
SQLITE_PREFIX = "sqlite:///"


def absolute_storage_url(url: str, where: str = "hydra.sweeper.storage") -> str:
    """`url` with a relative SQLite or journal path made absolute, so that jobs that change directory or run
    elsewhere reach the same file; the file's folder is created. Any other storage_kind is an error."""
    try:
        kind = storage_kind(url)
    except ValueError as err:
        raise RetargetError(where, str(err)) from None
    check_url(url, where)
    prefix = ""
    if kind == "journal":
        prefix = JOURNAL_PREFIX if url.startswith(JOURNAL_PREFIX) else ""
    elif url.startswith(SQLITE_PREFIX) and url != SQLITE_PREFIX + ":memory:":
        prefix = SQLITE_PREFIX
    else:
        return url
    path = Path(url[len(prefix) :]).expanduser().absolute()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RetargetError(where, f"cannot create {path.parent}: {one_line(err)}") from None
    return prefix + str(path)


def connect(url: str, attempts: int = 5) -> BaseStorage:
    for attempt in range(attempts):
        try:
            return open_storage(url)
        except RetargetError:  # already one line naming the file (a journal damaged in the middle)
            raise
        except Exception as err:  # a missing driver, a refused connection, a file that is not a database...
            # Processes opening a new storage together (workers, a report) race to create its tables and to
            # stamp its schema version ("table ... already exists", "UNIQUE constraint failed:
            # alembic_version...", "database is locked"): the loser tries again and finds them made.
            racing = any(s in str(err) for s in ("already exists", "alembic_version", "database is locked"))
            if racing and attempt + 1 < attempts:
                time.sleep(0.2 * (attempt + 1))
                continue
            problem = scrub(f"cannot open {url}: {one_line(err)}", url)
            raise RetargetError("hydra.sweeper.storage", problem) from None
    raise AssertionError("unreachable")


def make_sampler(spec: Mapping[str, Any]) -> tuple[BaseSampler, str]:
    """The sampler of `hydra.sweeper.sampler` and its kind (one of SAMPLERS, or "target" for a `_target_` class
    other than Grid/BruteForce). For `grid` the sweeper picks the points itself (Optuna's GridSampler can hand
    one point to two concurrent processes); the study's sampler is then unused."""
    spec = {k: v for k, v in spec.items() if v is not None}  # null: the default (SamplerConf's or the class's)
    if "_target_" in spec:
        return _target_sampler(spec)
    for key in spec:
        if key not in SAMPLER_DEFAULTS:
            raise RetargetError(
                f"hydra.sweeper.sampler.{key}",
                f"unknown key (known: {', '.join(SAMPLER_DEFAULTS)}; or _target_: optuna.samplers.<Class>)",
            )
    try:
        conf = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(SamplerConf), spec))
    except Exception as err:  # a value of the wrong type
        raise RetargetError("hydra.sweeper.sampler", one_line(err)) from None
    kind, seed = conf.type, conf.seed
    if kind == "tpe":
        sampler = TPESampler(
            seed=seed,
            n_startup_trials=conf.n_startup_trials,
            multivariate=conf.multivariate,
            constant_liar=conf.constant_liar,
        )
        return sampler, kind
    if kind in ("random", "grid"):
        return RandomSampler(seed=seed), kind
    if kind == "bruteforce":
        return BruteForceSampler(seed=seed), kind
    if kind == "cmaes":
        if importlib.util.find_spec("cmaes") is None:
            raise RetargetError("hydra.sweeper.sampler.type", "cmaes needs the 'cmaes' package: pip install cmaes")
        return CmaEsSampler(seed=seed, n_startup_trials=conf.n_startup_trials), kind
    raise RetargetError("hydra.sweeper.sampler.type", f"unknown sampler '{kind}' (known: {', '.join(SAMPLERS)})")


def _target_sampler(spec: dict[str, Any]) -> tuple[BaseSampler, str]:
    """hydra-optuna-sweeper's spelling: `{_target_: optuna.samplers.TPESampler, seed: 1, ...}`. Exactly the
    keys given are passed (the config's default sampler is empty); the class's own defaults apply to the rest."""
    target = str(spec.pop("_target_"))
    if spec.pop("type", "tpe") != "tpe":  # "tpe" is the config's default type, merged in beside a _target_
        raise RetargetError("hydra.sweeper.sampler.type", "give the sampler's type or its _target_, not both")
    module, _, name = target.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError, ValueError):
        raise RetargetError("hydra.sweeper.sampler._target_", f"cannot import {target!r}") from None
    if not (isinstance(cls, type) and issubclass(cls, BaseSampler)):
        raise RetargetError("hydra.sweeper.sampler._target_", f"{target!r} is not an Optuna sampler class")
    kwargs = spec
    params = inspect.signature(cls).parameters
    for key in kwargs:
        if key not in params:
            raise RetargetError(f"hydra.sweeper.sampler.{key}", f"is not an argument of {target}")
    if issubclass(cls, GridSampler):  # the grid is the params' points; the sweeper visits them itself
        if kwargs.get("search_space") is not None:
            raise RetargetError("hydra.sweeper.sampler.search_space", "the grid comes from hydra.sweeper.params")
        return RandomSampler(seed=kwargs.get("seed")), "grid"
    try:
        sampler = cls(**kwargs)
    except Exception as err:  # a value the class rejects
        raise RetargetError("hydra.sweeper.sampler", f"{target}: {one_line(err)}") from None
    return sampler, "bruteforce" if isinstance(sampler, BruteForceSampler) else "target"


def open_study(
    storage: BaseStorage, url: str, name: str, directions: list[str], sampler: BaseSampler, pruner: BasePruner
) -> optuna.Study:
    """Load study `name` or create it (one objective per direction); a stored study that optimises another way
    is an error (untouched)."""
    try:
        study = optuna.load_study(study_name=name, storage=storage, sampler=sampler, pruner=pruner)
    except KeyError:  # not there yet; another process may be creating it right now, hence load_if_exists
        study = optuna.create_study(
            study_name=name,
            storage=storage,
            sampler=sampler,
            pruner=pruner,
            directions=directions,
            load_if_exists=True,
        )
    stored = [d.name.lower() for d in study.directions]
    if stored != directions:
        raise RetargetError(
            "hydra.sweeper.direction",
            f"'{' and '.join(directions)}' but study '{name}' in {url} was created to {' and '.join(stored)}; "
            "use that direction or another study_name",
        )
    return study
