"""The sweeper's structured config, registered as `hydra/sweeper=retarget_optuna` and, for sweep files written
for hydra-optuna-sweeper (lightning-hydra-template's `override /hydra/sweeper: optuna`), as `optuna` too.

Every value field is typed `Any` here (the comment says what it holds): OmegaConf would refuse `n_trials=abc` or
`n_jobs=1.5` at composition as a multi-line error, before the sweeper runs. The sweeper checks each value
itself, against the one declaration of every option (`retarget_lab.experiments.options.SWEEPER`, `SAMPLER`,
`PRUNER`), before any trial runs or the storage is touched: one line naming `hydra.sweeper.<key>`, exit 2.
An unknown key is still refused by Hydra's composition (the node is closed), which the app reports as one line."""

# No `from __future__ import annotations`: Hydra's plugin scan runs this module before it is in sys.modules,
# where dataclasses cannot resolve string annotations; OmegaConf wants typing's Dict and Optional here.
from dataclasses import dataclass, field
from typing import Any, Dict, Optional  # noqa: UP035

from hydra.core.config_store import ConfigStore


@dataclass
class SamplerConf:
    """Which Optuna sampler proposes the params of each trial: these keys, or hydra-optuna-sweeper's spelling
    `{_target_: optuna.samplers.TPESampler, seed: 1, ...}` (any sampler class with its keyword arguments)."""

    # tpe | random | grid | cmaes | bruteforce. grid and bruteforce visit every point of the choice/range
    # params once (n_trials is capped at the grid size); cmaes needs the `cmaes` package.
    type: str = "tpe"
    seed: Optional[int] = None  # noqa: UP045 - reproducible single-process sweeps; give concurrent workers different seeds
    n_startup_trials: int = 10  # tpe, cmaes: random trials before the model is used
    multivariate: bool = False  # tpe: model the params jointly
    constant_liar: bool = False  # tpe: treat running trials as bad, so parallel trials spread out


SAMPLER_DEFAULTS = {k: v.default for k, v in SamplerConf.__dataclass_fields__.items()}


@dataclass
class PrunerConf:
    """Which Optuna pruner stops hopeless trials, judging the values jobs report (retarget_lab.sweep.trial)."""

    type: Any = "none"  # median | hyperband | none (grids usually want full curves, hence off by default)
    n_startup_trials: Any = 5  # median: trials that finish before any trial is pruned
    n_warmup_steps: Any = 0  # median: steps of each trial that are never pruned
    interval_steps: Any = 1  # median: check every k-th reported step
    min_resource: Any = 1  # hyperband: steps before the first rung
    max_resource: Any = "auto"  # hyperband: the most steps a trial reports, or "auto"
    reduction_factor: Any = 3  # hyperband: 1/reduction_factor of the trials survive each rung


@dataclass
class RetargetOptunaSweeperConf:
    """`hydra.sweeper` when `hydra/sweeper=retarget_optuna`: see docs of each field."""

    _target_: str = "hydra_plugins.retarget_lab_sweeper.sweeper.RetargetOptunaSweeper"
    _recursive_: bool = False  # Hydra must not instantiate `sampler._target_` itself: the sweeper does (_study)
    # config key -> grammar: choice(a, b), a,b,c, range(start, stop[, step]) (stop exclusive, exact for
    # floats), interval(low, high), tag(log, interval(...)), tag(int, interval(...)), tag(log, range(...)),
    # or a YAML list (a choice). Sweep overrides on the command line join these and win.
    params: Dict[str, Any] = field(default_factory=dict)  # noqa: UP006
    # The total number of trials the study should hold: a re-run tops up to it. COMPLETE, PRUNED and FAIL
    # trials count; trials left RUNNING by a killed sweep do not (they are marked FAIL with "discarded").
    n_trials: Any = 20  # int
    n_jobs: Any = 1  # int: trials asked per batch = one launcher call; match the launcher's parallelism
    # minimize | maximize, or a list of them (a multi-objective study: the job returns one value each); must agree
    # with a stored study
    direction: Any = "minimize"
    study_name: Any = "${hydra.job.name}"  # str; null: the job name too
    # As Optuna spells it: an RDB URL (sqlite:///PATH, postgresql://...), an Optuna journal file (a path ending
    # in .log or .journal; journal:PATH too), or null (hydra-optuna-sweeper's "in memory"): a journal file
    # `${hydra.sweep.dir}/optuna.journal`, so that the report and a re-run (resume) find the study.
    # $RETARGET_LAB_STORAGE, when set, wins over this (not over hydra.sweeper.storage= on the command line).
    storage: Any = "sqlite:///${hydra.sweep.dir}/optuna.db"  # str or null
    # SamplerConf's keys, or {_target_: optuna.samplers.XSampler, kwarg: value, ...}. The keys are present (so
    # `hydra.sweeper.sampler.seed=1` overrides without a `+`) but null: make_sampler fills SamplerConf's
    # defaults into the type form, and a `_target_` sampler receives exactly the keys the sweep file sets.
    sampler: Dict[str, Any] = field(  # noqa: UP006
        default_factory=lambda: {k: ("tpe" if k == "type" else None) for k in SAMPLER_DEFAULTS}
    )
    pruner: PrunerConf = field(default_factory=PrunerConf)
    # Stop with an error once more than this fraction of the trials this run set out to run have failed
    # (0: at the first failure; 1: never).
    max_failure_rate: Any = 0.5  # float
    trial_key: Any = "trial"  # the job config block that receives storage, study and id
    # Train each batch of n_jobs asked trials as one population inside one job (docs/population_sweeps.md):
    # the job gets `<trial_key>.batch` (the trials' ids, numbers and params as JSON) instead of one id and
    # returns each trial's outcome; Hydra's per-job overhead is paid per batch. Config-group params (model=...,
    # +group@pkg=...) cannot be applied inside a job: trials that differ in them go to separate jobs.
    population: Any = False  # bool
    # Population mode: at most this many trials per job, so that a batch (a grid) is split into several jobs
    # that a cluster launcher (hydra/launcher=slurm) runs at once on several nodes or CPUs (docs/cluster.md).
    # null: the whole batch in one job (one per set of config-group params).
    population_size: Any = None  # int or null
    # A re-run of a sweep whose stored configuration (everything but the swept params and `hydra`) differs
    # stops with exit 2 naming the keys (docs/sweeps.md): auto. force: add to the stored study anyway.
    resume: Any = "auto"
    # What the sweep prints (docs/sweeps.md): progress (a live bar on a terminal, else a line every
    # progress_every seconds; jobs log to their files) | quiet (start, failures, final line) | verbose (every
    # job's log and the launcher's lines too, a line per batch; also with hydra.verbose=true).
    console: Any = "progress"
    progress_every: Any = 30.0  # float
    # hydra-optuna-sweeper's: a dotpath to `f(cfg: DictConfig, trial: optuna.trial.Trial) -> None`, called after
    # the params are suggested, that suggests more (`trial.suggest_float("z", ...)`); each becomes `name=value`.
    custom_search_space: Any = None  # str or null
    # Optuna callbacks called after each told trial: [{_target_: dotted.Class, key: value}, ...], e.g.
    # retarget_lab.sweep.callbacks.MLflowLogger (docs/tracking.md). null: none.
    callbacks: Optional[Any] = None  # noqa: UP045 - a list of mappings, or null
    # A journal storage's lock (docs/cluster.md): symlink (Optuna's default; NFSv2+) | open (O_EXCL; NFSv3+).
    journal_lock: Any = "symlink"


# `optuna`: hydra-optuna-sweeper's name, so that its sweep files select this sweeper unchanged; their
# `_target_: hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper` resolves to it too (sweeper.py).
for _name in ("retarget_optuna", "optuna"):
    ConfigStore.instance().store(
        group="hydra/sweeper", name=_name, node=RetargetOptunaSweeperConf, provider="retarget_lab"
    )
