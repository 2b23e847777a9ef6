"""The sweep: check all input first, then ask, launch and tell batches until the study holds n_trials."""

from __future__ import annotations

import json
import logging
import math
import os
import random
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import optuna
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import OverrideType
from hydra.core.plugins import Plugins
from hydra.core.utils import JobReturn
from hydra.types import HydraContext, TaskFunction
from hydra.utils import get_method
from omegaconf import DictConfig, OmegaConf, open_dict
from optuna.distributions import check_distribution_compatibility
from optuna.trial import TrialState
from sqlalchemy.exc import SQLAlchemyError

from retarget_lab.cli.overrides import check_resolves
from retarget_lab.errors import RetargetError, few
from retarget_lab.experiments.options import TRIAL, check_sweeper, check_trial
from retarget_lab.experiments.provenance import record_study_provenance
from retarget_lab.io.run_files import TRIAL_WARNINGS_LOGGER, unwritable_dir
from retarget_lab.sweep.callbacks import Callbacks, make_callbacks
from retarget_lab.sweep.console import Console
from retarget_lab.sweep.identity import FINGERPRINT_ATTR, IDENTITY_ATTR, differences, fingerprint, identity, summary
from retarget_lab.sweep.journal import LOCK_ENV as JOURNAL_LOCK_ENV
from retarget_lab.sweep.ledger import (
    FAIL_REASON,
    FAULT_ATTR,
    OWNER,
    counts,
    discard,
    environment_fault,
    holds_place,
    is_stale,
    me,
    surplus,
)
from retarget_lab.sweep.trial import (
    MEMORY_PREFIX,
    PRUNER_ATTR,
    STORAGE_ENV,
    create_trials,
    make_pruner,
    mask_url,
    scrub,
    storage_kind,
    write_trials,
)

from ._params import Param, SearchSpace, hydra_text, one_line, parse_search_space
from ._results import RESULTS_FILE, report_command, result_lines, results, write_results
from ._study import EXHAUSTIVE, absolute_storage_url, connect, make_sampler, open_study
from .config import RetargetOptunaSweeperConf
from .slurm_launcher import JobNotFinished

log = logging.getLogger(__name__)

JOB_DIR = "job_dir"  # user attr: the job's output directory
DEFAULT_SUBDIR = "${hydra.job.num}"
NULL_STORAGE = "optuna.journal"  # `storage: null`: the study's journal file in the sweep dir (the report's name)
BATCH_KEY = "batch"  # population mode: the trial block's key that receives the batch (JSON)
_ABSENT = object()


# A job that raised one of these did not fail on its own: its storage went away (a restarted database server).
STORAGE_ERRORS = (optuna.exceptions.StorageInternalError, SQLAlchemyError)


class Interrupted(Exception):
    """Ctrl-C or SIGTERM ended the sweep; args: how many running trials were marked FAIL (interrupted), the
    signal's number, and what is still missing (`OptunaSweep._missing`)."""


# The signals that stop a sweep cleanly, each with the handler it has when nobody set one: Ctrl-C and SIGTERM (a
# `kill`, a scheduler or service manager stopping the sweeper). Started with one ignored (nohup, `cmd &` in a
# script) or handled by the caller, the sweep leaves it alone.
STOP_SIGNALS = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL}


# Code a signal must not interrupt: the storage libraries. A KeyboardInterrupt raised inside SQLAlchemy (in the
# weakref callback that rolls a connection back and hands it to the pool, say) leaves that connection holding
# SQLite's lock, and marking the running trials FAIL then fails with "database is locked".
STORAGE_CODE = tuple(os.sep + os.path.join(*parts) + os.sep for parts in (("sqlalchemy",), ("optuna", "storages")))


def inside_storage(frame: Any) -> bool:
    """Whether `frame` (where a signal landed) or a caller of it runs the storage libraries' code."""
    while frame is not None:
        if any(part in frame.f_code.co_filename for part in STORAGE_CODE):
            return True
        frame = frame.f_back
    return False


@dataclass(frozen=True)
class Asked:
    """A trial this process created and will launch."""

    number: int
    trial_id: int
    params: dict[str, Any]


class OptunaSweep:
    def __init__(
        self,
        conf: dict[str, Any],
        *,
        hydra_context: HydraContext,
        task_function: TaskFunction,
        config: DictConfig,
    ) -> None:
        merged = OmegaConf.merge(OmegaConf.structured(RetargetOptunaSweeperConf), conf)
        self.conf: RetargetOptunaSweeperConf = OmegaConf.to_object(merged)  # type: ignore[assignment]
        self.capped = ""  # what the start line says when n_trials exceeds the grid
        if self.conf.study_name is None:  # hydra-optuna-sweeper's `study_name: null`
            self.conf.study_name = str(config.hydra.job.name)
        self.config = config
        self.task_function = task_function
        self.config_loader = hydra_context.config_loader
        self.launcher = Plugins.instance().instantiate_launcher(
            hydra_context=hydra_context, task_function=task_function, config=config
        )

    # ---- checks: every one before the storage is touched, except the direction of a stored study

    def run(self, arguments: list[str]) -> None:
        conf = self.conf
        self._check_options()
        self.parser = OverridesParser.create(config_loader=self.config_loader)
        space = parse_search_space(conf.params, arguments, self.parser)
        self.space = space
        sampler, self.sampler_kind = make_sampler(conf.sampler)
        self.exhaustive = self.sampler_kind in EXHAUSTIVE
        self.n_trials = self._n_trials(space)
        self.extend = self._custom_search_space()
        self.directions = self._directions()
        pruner_spec = asdict(conf.pruner)
        try:
            pruner = make_pruner(pruner_spec)
        except RetargetError:  # already names the option (and is a ValueError itself)
            raise
        except (ValueError, TypeError) as err:  # Optuna rejects a knob, e.g. a negative n_startup_trials
            raise RetargetError("hydra.sweeper.pruner", one_line(err)) from None
        sweep_dir = Path(self.config.hydra.sweep.dir)
        problem = unwritable_dir(sweep_dir)  # before the storage, which by default lives in it
        if problem:
            raise RetargetError("hydra.sweep.dir", f"cannot create {sweep_dir}: {problem}")
        self.shown = None  # one job is composed (and checked) without the storage, before its URL makes its folder
        self._check_job_config(space)
        self.callbacks = Callbacks(make_callbacks(conf.callbacks, sweep_dir))  # retarget_lab.sweep.callbacks
        os.environ[JOURNAL_LOCK_ENV] = conf.journal_lock  # this process's and its jobs' (sweep/journal.py)
        self.url = self._storage_url()
        self.shown = mask_url(self.url)  # what every message, log and job config holds (no password)
        self._hide_password()

        if not (conf.console == "verbose" or self.config.hydra.get("verbose")):
            optuna.logging.set_verbosity(optuna.logging.WARNING)  # "A new study created ..." and the like
        self.storage = connect(self.url)
        self.study = open_study(self.storage, self.shown, conf.study_name, self.directions, sampler, pruner)
        self.study_id = self.storage.get_study_id_from_name(conf.study_name)
        self._check_identity()
        self._check_stored_space()
        self.study.set_user_attr(PRUNER_ATTR, pruner_spec)  # the jobs build their pruner from it
        data = OmegaConf.to_container(self.config.data, resolve=True) if "data" in self.config else None
        record_study_provenance(self.study, data)  # retarget_lab.experiments.provenance: code, environment, data
        try:
            sweep_dir.mkdir(parents=True, exist_ok=True)
            OmegaConf.save(self.config, sweep_dir / "multirun.yaml")
        except OSError as err:
            raise RetargetError("hydra.sweep.dir", f"cannot write {sweep_dir}: {one_line(err)}") from None
        self._quiet_jobs()
        mode = "verbose" if self.config.hydra.get("verbose") else conf.console
        self.console = Console(
            lambda: self.study.get_trials(deepcopy=False),
            self.n_trials,
            mode=mode,
            every=conf.progress_every,
            maximize=self.directions == ["maximize"],
            directions=self.directions if len(self.directions) > 1 else None,
        )
        self.live: set[int] = set()  # numbers of the trials this process asked and has not told yet
        self.interrupted = False
        self.stopped_by = signal.SIGINT  # a KeyboardInterrupt without our handler is Ctrl-C
        taken = {s: h for s, h in STOP_SIGNALS.items() if signal.getsignal(s) is h}
        for number in taken:
            signal.signal(number, self._on_signal)
        self.previous_unraisablehook, sys.unraisablehook = sys.unraisablehook, self._on_unraisable
        try:
            self._loop()
        except KeyboardInterrupt:
            raise Interrupted(self._interrupt(), int(self.stopped_by), self._missing()) from None
        except (OSError, optuna.exceptions.StorageInternalError, SQLAlchemyError) as err:
            # The storage went away mid-sweep (a removed folder, a dropped database server). Every trial told so
            # far is stored; the running ones stay RUNNING there and the next run discards them as stale.
            raise RetargetError(
                "hydra.sweeper.storage",
                f"lost {self.shown} during the sweep ({scrub(cause(err), self.url)}); "
                f"the trials stored so far are kept: re-run the same command to resume{self._missing_if_local()}",
            ) from None
        finally:
            sys.unraisablehook = self.previous_unraisablehook
            for number, handler in taken.items():
                signal.signal(number, handler)

    def _storage_url(self) -> str:
        """hydra.sweeper.storage= on the command line, else $RETARGET_LAB_STORAGE, else the sweep file's (or the
        default) storage; null (hydra-optuna-sweeper's "in memory"): a journal file in the sweep dir, which the
        report and a re-run find, and any launcher's jobs reach."""
        overrides = self.config.hydra.overrides.hydra
        on_command_line = any(o.lstrip("+").startswith("hydra.sweeper.storage=") for o in overrides)
        from_env = os.environ.get(STORAGE_ENV)
        if from_env and not on_command_line:
            return absolute_storage_url(from_env, where=STORAGE_ENV)
        if self.conf.storage is None:
            return absolute_storage_url(str(Path(self.config.hydra.sweep.dir) / NULL_STORAGE))
        return absolute_storage_url(self.conf.storage)

    def _hide_password(self) -> None:
        """Keep a storage password out of every job's config (.hydra/*.yaml, config.json) and multirun.yaml: jobs
        get the masked URL and find the full one in $RETARGET_LAB_STORAGE, set here for the jobs this process
        starts (the basic launcher's, joblib's, submitit's all inherit it)."""
        if self.shown == self.url:
            return
        os.environ[STORAGE_ENV] = self.url
        with open_dict(self.config.hydra):
            self.config.hydra.sweeper.storage = self.shown
            overrides = self.config.hydra.overrides.hydra
            masked = False
            for i, text in enumerate(overrides):
                key, _, value = text.partition("=")
                if key.lstrip("+") == "hydra.sweeper.storage":
                    overrides[i] = f"{key}={hydra_text(mask_url(value.strip(chr(39) + chr(34))))}"
                    masked = True
            if not masked:  # from a sweep file or the environment: jobs are composed with the masked URL instead
                overrides.append(f"hydra.sweeper.storage={hydra_text(self.shown)}")

    def _quiet_jobs(self) -> None:
        """Unless verbose, every job logs to its log file only: its console handler is set to WARNING (through
        the master config's Hydra overrides, from which Hydra composes each job)."""
        verbose = self.conf.console == "verbose" or self.config.hydra.get("verbose")
        if verbose or OmegaConf.select(self.config, "hydra.job_logging.handlers.console") is None:
            return
        with open_dict(self.config.hydra):
            self.config.hydra.overrides.hydra.append("++hydra.job_logging.handlers.console.level=WARNING")
            if OmegaConf.select(self.config, "hydra.job_logging.handlers.file") is not None:
                # a run's warnings go to its log file only (and metrics.json): the display counts the trials
                # that warned, instead of one console line per trial
                key = f"++hydra.job_logging.loggers.{TRIAL_WARNINGS_LOGGER}"
                self.config.hydra.overrides.hydra += [f"{key}.handlers=[file]", f"{key}.propagate=false"]

    def _check_options(self) -> None:
        """Every hydra.sweeper.* value typed and bounded (options.check_sweeper), and the sweep dir's
        interpolations resolved, before the search space, the sampler or the storage is looked at."""
        check_sweeper(asdict(self.conf))
        check_resolves(self.config, ["hydra.sweep.dir"])

    def _custom_search_space(self) -> Callable[[DictConfig, optuna.trial.Trial], None] | None:
        """hydra-optuna-sweeper's `custom_search_space`: the function that suggests more params of each trial."""
        target = self.conf.custom_search_space
        if target is None:
            return None
        where = "hydra.sweeper.custom_search_space"
        if self.exhaustive or self.conf.population:
            mode = "population" if self.conf.population else f"the {self.sampler_kind} sampler"
            raise RetargetError(where, f"cannot be combined with {mode} (its trials' params are known in advance)")
        try:
            function = get_method(target)
        except Exception as err:  # Hydra's ImportError / ValueError, several lines
            raise RetargetError(where, f"cannot import {target!r}: {one_line(err)}") from None
        return function

    def _directions(self) -> list[str]:
        """One direction per value a job returns; several make a multi-objective study (its Pareto set)."""
        given = self.conf.direction
        found = [given] if isinstance(given, str) else list(given)
        if len(found) > 1 and self.conf.population:
            raise RetargetError("hydra.sweeper.direction", "several directions cannot be combined with population")
        if len(found) > 1 and self.conf.pruner.type != "none":
            raise RetargetError("hydra.sweeper.pruner.type", "Optuna prunes no multi-objective study: use none")
        return found

    def _n_trials(self, space: SearchSpace) -> int:
        if not self.exhaustive:
            return self.conf.n_trials
        for param in space.params.values():
            if param.points is None:
                raise RetargetError(
                    param.where,
                    f"an interval has no grid points; the {self.sampler_kind} sampler needs choice or range params",
                )
        size = math.prod(len(p.points or ()) for p in space.params.values())
        if self.conf.n_trials > size:
            self.capped = f" (n_trials {self.conf.n_trials} capped at the grid's {size} points)"
        return min(self.conf.n_trials, size)

    def _check_job_config(self, space: SearchSpace) -> None:
        key = self.conf.trial_key
        block = OmegaConf.select(self.config, key)
        needed = {"storage", "study", "id"} | ({BATCH_KEY} if self.conf.population else set())
        if not isinstance(block, DictConfig) or not needed <= set(block.keys()):
            raise RetargetError(
                "hydra.sweeper.trial_key",
                f"the job config has no block '{key}' with {', '.join(sorted(needed))} for the sweeper to fill; "
                f"add `{key}: {{storage: null, study: null, id: null, batch: null, report_every: 10}}`",
            )
        check_trial({k: v for k, v in block.items() if k in TRIAL}, f"{key}.")  # report_every, workers
        for param in space.params.values():
            self._check_key(param)
        # Compose one job as the launcher will: catches what the key check cannot (bad group option, type).
        first = Asked(0, 0, {name: p.points[0] if p.points else p.distribution.low for name, p in space.params.items()})
        overrides = self._population_jobs([first])[0][0] if self.conf.population else self._job_overrides(first)
        try:
            job = self.config_loader.load_sweep_config(self.config, overrides)
        except Exception as err:
            raise RetargetError("hydra.sweeper.params", f"a job config cannot be composed: {one_line(err)}") from None
        # `data.path=${oc.env:UNSET}`: every job would fail on it; ${hydra.job.num} and the like resolve in a job
        check_resolves(job, [k for k in job if k != "hydra"], definite_only=True)
        check_job = getattr(self.task_function, "check_job", None)  # the app's own checks (retarget-lab's options)
        if check_job is not None:
            check_job(job)

    def _check_key(self, param: Param) -> None:
        override = param.override
        if override.type != OverrideType.CHANGE or override.package is not None:
            return  # +key, ++key and key@package: Hydra's composition check decides
        key = override.key_or_group
        in_config = OmegaConf.select(self.config, key, default=_ABSENT) is not _ABSENT
        if not in_config and not self.config_loader.get_group_options(key):
            raise RetargetError(
                param.where, f"'{key}' is not in the job config (see --cfg job); write +{key} to add it"
            )

    def _identity(self) -> dict[str, Any]:
        """What every trial of this sweep shares (see _identity): the resolved job config less the swept keys."""
        raw = OmegaConf.to_container(self.config, resolve=False)
        config = {}
        for key in raw:
            if key != "hydra":
                try:
                    node = self.config[key]
                    config[key] = OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node
                except Exception:  # e.g. an interpolation that only a job can resolve: compare its text
                    config[key] = raw[key]
        swept = [
            p.override.key_or_group
            for p in self.space.params.values()
            if p.override.package is None and not self.config_loader.get_group_options(p.override.key_or_group)
        ]
        return identity(config, swept, self.conf.trial_key)

    def _check_identity(self) -> None:
        """A study that holds trials of another configuration is never reused silently (docs/sweeps.md)."""
        now = self._identity()
        attrs = self.study.user_attrs
        stored = attrs.get(IDENTITY_ATTR)
        if attrs.get(FINGERPRINT_ATTR) == fingerprint(now):
            return
        if stored is not None and self.study.get_trials(deepcopy=False):
            diffs = differences(stored, now)
            if self.conf.resume != "force":
                keys = [d.split(" ", 1)[0] for d in diffs]
                where = ", ".join(keys[:3]) + (", ..." if len(keys) > 3 else "")
                raise RetargetError(
                    where,
                    f"{'differs' if len(keys) == 1 else 'differ'} from the configuration of study "
                    f"'{self.conf.study_name}' in {self.shown} ({summary(diffs)}); for a new sweep give another "
                    "hydra.sweep.dir or hydra.sweeper.study_name, to add to this one anyway "
                    "hydra.sweeper.resume=force",
                )
            say(f"hydra.sweeper.resume=force: adding to study '{self.conf.study_name}' run with {summary(diffs)}")
        elif stored is None and self.study.get_trials(deepcopy=False):
            say(f"study '{self.conf.study_name}' holds trials but no configuration (older sweeper): storing this one")
        self.study.set_user_attr(IDENTITY_ATTR, now)
        self.study.set_user_attr(FINGERPRINT_ATTR, fingerprint(now))

    def _check_stored_space(self) -> None:
        """A param's distribution may not change within a study (Optuna refuses, e.g. other choices)."""
        stored: dict[str, Any] = {}
        for trial in self.study.get_trials(deepcopy=False):
            stored.update(trial.distributions)
        for name, param in self.space.params.items():
            if name in stored:
                try:
                    check_distribution_compatibility(stored[name], param.distribution)
                except ValueError as err:
                    raise RetargetError(
                        param.where,
                        f"differs from its distribution in study '{self.conf.study_name}' "
                        f"({one_line(err)}); use another study_name",
                    ) from None

    # ---- the loop

    def _loop(self) -> None:
        for trial in self.study.get_trials(deepcopy=False):
            if is_stale(trial):
                self._discard(trial.number, f"interrupted: its sweeper ({trial.user_attrs.get(OWNER)}) died")
        # The grid's order: seeded by hydra.sweeper.sampler.seed, so that a seeded sweep of n_trials < the grid
        # runs the same points every time; unseeded, random, so that concurrent sweeps rarely collide.
        self.rng = random.Random(self.conf.sampler.get("seed"))
        told, failures = 0, 0
        trials = self.study.get_trials(deepcopy=False)
        budget = max(self.n_trials - sum(map(holds_place, trials)), 0)
        say(
            f"study '{self.conf.study_name}' in {self.shown}: {self.n_trials - budget}/{self.n_trials} trials "
            f"done or running, {budget} to go{self.capped}"
        )
        self.console.start(trials)
        try:
            while True:
                trials = self.study.get_trials(deepcopy=False)
                missing = self.n_trials - sum(map(holds_place, trials))
                if missing <= 0:
                    break
                size = min(self.conf.n_jobs, missing)
                is_grid = self.sampler_kind == "grid"
                batch = self._ask_grid(size, trials) if is_grid else [self._ask() for _ in range(size)]
                if not batch:
                    self.console.say(f"no grid point is left for the {missing} missing trials (the study holds others)")
                    break
                batch = self._drop_surplus(batch)
                if not batch:
                    continue
                self.unfinished: list[tuple[str, str]] = []  # (where, why) of the jobs without a result
                failed = [reason for reason in self._launch(batch) if reason is not None]
                told += len(batch)
                failures += len(failed)
                self.console.update()
                if self.unfinished:
                    where, why = self.unfinished[0]
                    raise RetargetError(
                        where,
                        f"{why}; its trials are marked FAIL (interrupted) and the others of the batch are kept: "
                        f"re-run the same command to train them{self._missing()}",
                    )
                if failures > self.conf.max_failure_rate * budget:
                    raise RetargetError(
                        "hydra.sweeper.max_failure_rate",
                        f"{failures} of the {budget} trials of this run failed (last: {failed[-1]}); "
                        f"stopping{self._missing()}",
                    )
        except BaseException:
            self.console.close(final=False)  # the error (or the interruption) is the last line
            raise
        self._conclude()

    def _conclude(self) -> None:
        """hydra-optuna-sweeper's end (Best parameters / Best value, optimization_results.yaml in the sweep dir),
        then the final line: what is missing, where the sweep is and the report command to run next."""
        found = results(self.study)
        sweep_dir = str(self.config.hydra.sweep.dir)
        try:
            written = f" ({RESULTS_FILE})" if found is not None and write_results(Path(sweep_dir), found) else ""
        except RetargetError:  # the sweep dir went read-only: the error is the last line (the study holds all)
            self.console.close(final=False)
            raise
        report = report_command(sweep_dir, self.url, self.shown, self.conf.study_name)
        tail = f"{self._missing()} | sweep dir {sweep_dir}{written} | next: {report}"
        self.console.close(note=tail, lines=result_lines(found))

    def _missing_if_local(self) -> str:
        """_missing() for a storage in a file (read at once, or failing at once); a lost database server could
        hold the error line for a connection timeout, so its line says nothing of the missing trials."""
        local = self.url.startswith(("sqlite:", MEMORY_PREFIX)) or storage_kind(self.url) == "journal"
        return self._missing() if local else ""

    def _missing(self) -> str:
        """'' when the study counts all n_trials; else '; N of ... still missing: <grid points>', for the last line.
        A point (or place) only held by a RUNNING trial of a concurrent sweep is missing too: it may never end."""
        try:
            done = [t for t in self.study.get_trials(deepcopy=False) if counts(t)]
        except Exception:  # the storage is gone: the error line says so already
            return ""
        if not (
            self.exhaustive and self.n_trials == math.prod(len(p.points or ()) for p in self.space.params.values())
        ):
            left = self.n_trials - len(done)
            return f"; {left} of the {self.n_trials} trials still missing" if left > 0 else ""
        have = {self._point(t.params) for t in done}
        points = [p for p in self.space.grid() if self._point(p) not in have]
        if not points:
            return ""
        shown = [" ".join(f"{k}={v}" for k, v in p.items()) for p in points]
        return f"; {len(points)} of the grid's {self.n_trials} points still missing: {few(shown)}"

    def _on_signal(self, signum: int, frame: Any) -> None:
        """Ctrl-C or SIGTERM: a KeyboardInterrupt wherever the sweep is (the SLURM launcher cancels the jobs it
        submitted), remembered, so that a job whose code swallows the KeyboardInterrupt (or turns it into a
        trial's failure) cannot hide it: nothing of the batch it lands in is told (see _launch)."""
        self.interrupted = True
        self.stopped_by = signal.Signals(signum)
        if inside_storage(frame):  # raised there, it can leave a connection mid-transaction, holding SQLite's lock
            threading.Timer(0.05, signal.raise_signal, (signum,)).start()  # the same signal, once it has left
            return
        raise KeyboardInterrupt

    def _on_unraisable(self, unraisable: Any) -> None:
        """Our KeyboardInterrupt raised where Python cannot pass it on (a weakref callback during a garbage
        collection, a __del__) would be printed as "Exception ignored ... Traceback" and lost: it is raised again
        instead, at the next chance, through the same handler."""
        if isinstance(unraisable.exc_value, KeyboardInterrupt) and self.interrupted:
            threading.Timer(0.05, signal.raise_signal, (self.stopped_by,)).start()  # not inside this hook
            return
        self.previous_unraisablehook(unraisable)

    def _interrupt(self) -> int:
        """Ctrl-C or SIGTERM: mark every trial this process runs FAIL ("interrupted", not counted), so that a
        re-run runs them again; a second signal meanwhile is ignored. Returns how many there were."""
        for number in STOP_SIGNALS:
            signal.signal(number, signal.SIG_IGN)
        live = sorted(self.live)
        for number in live:
            self._discard(number, f"interrupted: the sweep was stopped ({self.stopped_by.name}) while the trial ran")
        return len(live)

    def _ask(self) -> Asked:
        trial = self.study.ask(self.space.distributions)
        trial_id = self.storage.get_trial_id_from_study_id_trial_number(self.study_id, trial.number)
        self.live.add(trial.number)
        self.storage.set_trial_user_attr(trial_id, OWNER, me())
        if self.extend is not None:
            try:
                self.extend(self.config, trial)
            except Exception as err:  # the user's function: its trial is given back, the sweep stops on one line
                self._discard(trial.number, f"interrupted: custom_search_space raised {type(err).__name__}")
                where, target = "hydra.sweeper.custom_search_space", self.conf.custom_search_space
                raise RetargetError(where, f"{target} raised {type(err).__name__}: {one_line(err)}") from None
        return Asked(trial.number, trial_id, trial.params)

    def _ask_grid(self, k: int, trials: list[optuna.trial.FrozenTrial]) -> list[Asked]:
        """k free grid points, picked at random so that concurrent sweeps rarely reach for the same one."""
        taken = {self._point(t.params) for t in trials if holds_place(t)}
        free = [p for p in self.space.grid() if self._point(p) not in taken]
        points = self.rng.sample(free, min(k, len(free)))
        templates = [
            optuna.trial.create_trial(
                state=TrialState.RUNNING,
                params=params,
                distributions=self.space.distributions,
                user_attrs={OWNER: me()},
            )
            for params in points
        ]
        asked = []
        for trial_id, params in zip(create_trials(self.storage, self.study_id, templates), points, strict=True):
            asked.append(Asked(self.storage.get_trial_number_from_id(trial_id), trial_id, params))
            self.live.add(asked[-1].number)
        return asked

    def _point(self, params: dict[str, Any]) -> tuple[Any, ...]:
        return tuple(params.get(name) for name in self.space.params)

    def _drop_surplus(self, batch: list[Asked]) -> list[Asked]:
        point = (lambda t: self._point(t.params)) if self.exhaustive else None
        extra = surplus(self.study.get_trials(deepcopy=False), self.n_trials, point)
        for asked in batch:
            if asked.number in extra:
                self._discard(asked.number, "surplus: a concurrent sweep took this place or grid point first")
        return [a for a in batch if a.number not in extra]

    def _discard(self, number: int, reason: str) -> None:
        trial_id = self.storage.get_trial_id_from_study_id_trial_number(self.study_id, number)
        discard(self.study, self.storage, trial_id, number, reason)
        self.live.discard(number)

    def _launch(self, batch: list[Asked]) -> list[str | None]:
        """Run the batch as one launcher call and tell Optuna each outcome; returns the failure reasons."""
        jobs = self._population_jobs(batch) if self.conf.population else [(self._job_overrides(a), [a]) for a in batch]
        self.console.quiet_loggers(self.launcher)
        try:
            returns = self.launcher.launch([overrides for overrides, _ in jobs], initial_job_idx=batch[0].number)
        except KeyboardInterrupt:
            raise  # run() frees every live trial
        except BaseException as err:  # a launcher error: free the places for the next run
            for asked in batch:
                self._discard(asked.number, "interrupted: the sweep stopped while the job ran")
            if isinstance(err, OSError) and err.filename is not None:  # e.g. a job folder that cannot be created
                raise RetargetError(
                    "hydra.sweep.dir", f"cannot write {err.filename}: {err.strerror or one_line(err)}"
                ) from None
            raise
        if self.interrupted:  # the job returned although Ctrl-C was pressed: its outcomes cannot be trusted
            raise KeyboardInterrupt
        if not self.conf.population:
            return [self._tell(asked, ret) for asked, ret in zip(batch, returns, strict=True)]
        told = [self._tell_batch(members, ret) for (_, members), ret in zip(jobs, returns, strict=True)]
        return [reason for reasons in told for reason in reasons]

    def _job_overrides(self, asked: Asked) -> list[str]:
        custom = [f"{k}={hydra_text(v)}" for k, v in asked.params.items() if k not in self.space.params]
        overrides = [
            *self.space.job_overrides(asked.params),
            *custom,  # suggested by custom_search_space
            *self._storage_overrides(),
            f"{self.conf.trial_key}.id={asked.trial_id}",
        ]
        return overrides + self._subdir_override(str(asked.number))

    def _storage_overrides(self) -> list[str]:
        """How every job reaches the study: `<trial_key>.storage` and `<trial_key>.study`."""
        key = self.conf.trial_key
        return [f"{key}.storage={hydra_text(self.shown)}", f"{key}.study={hydra_text(self.conf.study_name)}"]

    def _subdir_override(self, name: str) -> list[str]:
        """Hydra numbers jobs from 0 in every run; name the job directory after the trial (or batch) instead, so
        that a resumed sweep does not write into the directories of earlier trials. A user's subdir is kept."""
        if OmegaConf.to_container(self.config.hydra.sweep, resolve=False).get("subdir") == DEFAULT_SUBDIR:
            return [f"hydra.sweep.subdir={name}"]
        return []

    # ---- population mode: one job trains a whole batch of trials

    def _applied_in_job(self, param: Param) -> bool:
        """Whether the job can apply `param` to its config itself (a plain `key=value` on an existing key);
        config-group choices and `+`/`@` overrides need Hydra's composition, so they stay job overrides."""
        override = param.override
        if override.type != OverrideType.CHANGE or override.package is not None:
            return False
        key = override.key_or_group
        return not self.config_loader.get_group_options(key) and (
            OmegaConf.select(self.config, key, default=_ABSENT) is not _ABSENT
        )

    def _population_jobs(self, batch: list[Asked]) -> list[tuple[list[str], list[Asked]]]:
        """The batch as jobs: one per distinct combination of composed (config-group) params, each told the
        ids, numbers and in-job params of its trials through `<trial_key>.batch` (JSON in a quoted string)."""
        key = self.conf.trial_key
        in_job = {n: p for n, p in self.space.params.items() if self._applied_in_job(p)}
        values: dict[str, Any] = {}  # override -> its parsed value (Hydra's parser: ~5 ms a call; grids repeat)

        def value(override: str) -> Any:
            if override not in values:
                values[override] = self.parser.parse_override(override).value()
            return values[override]

        groups: dict[tuple[str, ...], list[Asked]] = {}
        for asked in batch:
            composed = tuple(p.to_override(asked.params[n]) for n, p in self.space.params.items() if n not in in_job)
            groups.setdefault(composed, []).append(asked)
        jobs = []
        for composed, members in self._split_populations(groups):
            entries = [
                {
                    "id": a.trial_id,
                    "number": a.number,
                    "params": {n: value(p.to_override(a.params[n])) for n, p in in_job.items()},
                }
                for a in members
            ]
            overrides = [
                *self.space.fixed,
                *composed,
                *self._storage_overrides(),
                f"{key}.{BATCH_KEY}={hydra_text(json.dumps(entries, separators=(',', ':')))}",
            ]
            jobs.append((overrides + self._subdir_override(f"batch_{members[0].number}"), members))
        return jobs

    def _split_populations(self, groups: dict[tuple[str, ...], list[Asked]]) -> list[tuple[tuple, list[Asked]]]:
        """Each group's trials in jobs of at most hydra.sweeper.population_size trials (all in one if null), in
        near-equal parts: 344 trials at size 172 are 2 jobs of 172, at size 100 4 jobs of 86."""
        size = self.conf.population_size
        jobs = []
        for composed, members in groups.items():
            parts = 1 if size is None else math.ceil(len(members) / size)
            bounds = [round(i * len(members) / parts) for i in range(parts + 1)]
            jobs += [(composed, members[a:b]) for a, b in zip(bounds, bounds[1:])]
        return jobs

    def _tell_batch(self, members: list[Asked], ret: JobReturn) -> list[str | None]:
        """Tell each trial of a population job the outcome the job returned for it: {number: {"state",
        "value", "reason", "job_dir"}}. A job that failed as a whole fails every trial with its reason."""
        batch_dir = ret.hydra_cfg.hydra.runtime.output_dir if ret.hydra_cfg is not None else ret.working_dir
        try:
            outcomes = ret.return_value  # re-raises the job's exception
            job_reason = None if isinstance(outcomes, dict) else f"the batch job returned {outcomes!r}, not a dict"
        except (JobNotFinished, *STORAGE_ERRORS) as err:
            self._unfinished(members, err)
            return []
        except Exception as err:
            if environment_fault(err):  # e.g. batch.json on a full disk: every trial runs again on resume
                self._unfinished(members, err)
                return []
            outcomes, job_reason = {}, f"{type(err).__name__}: {one_line(err)}"
        attrs, tells = [], []  # the trials' job_dir / fail_reason attrs go in one transaction, then each tell
        faulted: list[tuple[Asked, str]] = []
        for asked in members:
            outcome = outcomes.get(asked.number, outcomes.get(str(asked.number))) if job_reason is None else None
            if outcome is None:
                outcome = {"state": "FAIL", "reason": job_reason or "the batch job returned no outcome for it"}
            attrs.append((asked.trial_id, JOB_DIR, str(outcome.get("job_dir") or batch_dir)))
            state, reason = outcome.get("state"), outcome.get("reason")
            if outcome.get(FAULT_ATTR):  # the trial hit a full disk (or the like): run it again on resume
                faulted.append((asked, f"{outcome[FAULT_ATTR]}: {reason}"))
                continue
            if state == "PRUNED":
                tells.append((asked, {"state": TrialState.PRUNED}, None))
                continue
            if state == "COMPLETE":
                reason = _bad_objective(outcome.get("value"))
                if reason is None:
                    tells.append((asked, {"values": float(outcome["value"])}, None))
                    continue
            reason = reason or f"the batch job returned state {state!r}"
            attrs.append((asked.trial_id, FAIL_REASON, reason))
            tells.append((asked, {"state": TrialState.FAIL}, reason))
        write_trials(self.storage, [], attrs)
        for asked, outcome, reason in tells:
            self._finish(asked, **outcome)
            if reason is not None:
                self.console.say(f"trial #{asked.number} failed: {reason}")
        for asked, why in faulted:
            self._free([asked], "hydra.sweep.dir", f"a job could not write ({why})")
        return [reason for _, _, reason in tells]

    def _tell(self, asked: Asked, ret: JobReturn) -> str | None:
        job_dir = ret.hydra_cfg.hydra.runtime.output_dir if ret.hydra_cfg is not None else ret.working_dir
        self.storage.set_trial_user_attr(asked.trial_id, JOB_DIR, str(job_dir))
        try:
            value = ret.return_value  # re-raises the job's exception
        except (JobNotFinished, *STORAGE_ERRORS) as err:
            self._unfinished([asked], err)
            return None
        except optuna.TrialPruned:
            self._finish(asked, state=TrialState.PRUNED)
            return None
        except Exception as err:
            if environment_fault(err):  # a full disk, not the trial's config: run it again on resume
                self._unfinished([asked], err)
                return None
            reason = f"{type(err).__name__}: {one_line(err)}"
        else:
            reason = _bad_objective(value, len(self.directions))
            if reason is None:
                self._finish(asked, values=_objective_values(value))
                return None
        self.storage.set_trial_user_attr(asked.trial_id, FAIL_REASON, reason)
        self._finish(asked, state=TrialState.FAIL)
        self.console.say(f"trial #{asked.number} failed: {reason}")
        return reason

    def _unfinished(self, members: list[Asked], err: BaseException) -> None:
        """A job that ended without a result (scancel, a failed node, its time limit) or lost the storage (a
        database restart): its trials did not run out, so they are marked FAIL as interrupted (with the reason,
        not counted) for a re-run to train them; the sweep stops after telling the rest of the batch."""
        if isinstance(err, JobNotFinished):
            where, why = "hydra.launcher", str(err)
        elif fault := environment_fault(err):
            where = getattr(err, "where", None) or getattr(err, "filename", None) or "hydra.sweep.dir"
            problem = getattr(err, "problem", None) or one_line(err)
            where, why = str(where), f"a job could not write ({fault}: {problem})"
        else:
            where, why = "hydra.sweeper.storage", f"a job lost the storage ({cause(err)})"
        self._free(members, where, why)

    def _free(self, members: list[Asked], where: str, why: str) -> None:
        """Mark `members` FAIL (interrupted, not counted) for `why`; the sweep stops after this batch."""
        why = scrub(why, self.url)
        for asked in members:
            self._discard(asked.number, f"interrupted: {why}")
            self.console.say(f"trial #{asked.number} failed: interrupted: {why}")
        self.unfinished.append((where, why))

    def _finish(self, asked: Asked, **outcome: Any) -> None:
        try:
            self.study.tell(asked.number, **outcome)
            self.live.discard(asked.number)
        except RuntimeError as err:
            # BruteForceSampler calls study.stop() once the space is exhausted, which Optuna rejects outside
            # study.optimize() after the trial is stored; nothing is lost.
            if "Study.stop" not in str(err):
                raise
        self.callbacks.told(self.study, self.storage, asked.trial_id, self.console.say)


def cause(err: BaseException) -> str:
    """What went wrong, in one line: Optuna's StorageInternalError says only "an exception is raised during the
    commit"; the database driver's error it wraps says why (a refused connection, a terminated session)."""
    root = err.__cause__ if isinstance(err, optuna.exceptions.StorageInternalError) and err.__cause__ else err
    root = getattr(root, "orig", None) or root  # SQLAlchemy's DBAPIError: the driver's error, without the SQL
    return f"{type(root).__name__}: {one_line(root)}"


def say(message: str) -> None:
    """A line for the user on stderr, where the progress is (Hydra's log goes to stdout)."""
    print(message, file=sys.stderr, flush=True)


def _bad_objective(value: Any, n: int = 1) -> str | None:
    """Why `value` is no objective (a float; a list of `n` floats for n directions), or None."""
    if n > 1:
        if not isinstance(value, (list, tuple)) or len(value) != n:
            return f"the job returned {value!r}, not a list of {n} floats (one per hydra.sweeper.direction)"
        return next(filter(None, map(_bad_objective, value)), None)
    try:
        number = float(value)
    except (TypeError, ValueError):
        return f"the job returned {value!r}, not a float"
    return "the job returned NaN" if math.isnan(number) else None


def _objective_values(value: Any) -> float | list[float]:
    return [float(v) for v in value] if isinstance(value, (list, tuple)) else float(value)
