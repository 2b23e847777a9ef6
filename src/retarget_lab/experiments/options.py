"""Every experiment option's type and range, checked before any work, from each option's one declaration.

A command line hands Hydra strings, and YAML is loose about types (`preprocess.regions=off` arrives as the string
"off"), so every `model.*` and `preprocess.*` value, and the top-level `seed`, is checked against an explicit type
and range (`retarget_lab.checks`), and a wrong one stops with one line naming the option and what it must be.
The `model.*` options are the estimators' own declarations (`retarget_lab.models.params`, which each estimator's
`check_params` reads too); this module adds the model names, the preprocessing, the top level and the sweeper.

Every option's default lives in the packaged config (conf/, read by `retarget_lab.defaults`): `model_options` and
`preprocess_options` complete what a caller leaves out from conf/model/<name>.yaml and conf/preprocess/paper.yaml,
so the Python API and the app run the same experiment for the same words.

Options that cost memory in proportion to their value (an ANN's layer sizes, the RBF shape grid, the epochs) are
also bounded by an explicit estimate of the bytes they allocate (`retarget_lab.checks`). Every seed lies in
numpy's range (`seed`). An unknown key is an error naming the closest known one (`unknown_option`), at the top
level too unless an interpolation reads it (a sweep file's helper key). The sweeper's own options
(`hydra.sweeper.*`: `SWEEPER`, `SAMPLER`, `PRUNER`, `check_sweeper`) are declared here as well, and checked by the
sweeper.
"""

from __future__ import annotations

import re
from collections.abc import Collection, Mapping, Sequence
from typing import Any

from retarget_lab.checks import (
    MAX_GRID_POINTS,
    Check,
    boolean,
    check_ann_memory,
    check_epoch_memory,
    choice,
    grid_points,
    integer,
    nullable,
    number,
    seed,
    shown,
    text,
    unknown_option,
)
from retarget_lab.checks import apply as _apply
from retarget_lab.defaults import group_defaults
from retarget_lab.errors import RetargetError
from retarget_lab.models import params
from retarget_lab.pipeline.params import check_postprocess, check_preprocess

MAX_WORKERS = 1024  # threads of a population job: more is a typo, whatever the machine


# ---------------------------------------------------------------------------------------------- the schema
FIT_ONLY = ("initial_weights", "sample_orders", "shape_names")  # Python-only parameters (ANN, blendfit): no config key
ANN_PARAMS = tuple(k for k in params.ANN if k not in ("hidden", *FIT_ONLY))  # the config's keys ANNRegressor takes
# Each model's keys: its estimator's parameters (models.params), and what its config adds beside them.
CONFIG_ONLY = {"rbfn": params.RBFN_SEARCH, "ann": params.ANN_CONFIG}
SCHEMAS: dict[str, dict[str, Check]] = {
    name: {k: v for k, v in table.items() if k not in FIT_ONLY} | CONFIG_ONLY.get(name, {})
    for name, table in params.ESTIMATORS.items()
}
MODEL_NAMES = tuple(SCHEMAS)
COMMON_MODEL: dict[str, Check] = {"name": choice(MODEL_NAMES, "model")}
POSE_SELECTIONS = ("random", "farthest")  # retarget_lab.data.poses.SELECTIONS


def poses(where: str, v: Any) -> dict:
    """The `poses.*` options: n (null = every training pose, else an integer >= 2), selection, seed."""
    if not isinstance(v, Mapping):
        raise RetargetError(where, f"must be a mapping with n, selection and seed, got {shown(v)}")
    unknown = sorted(set(v) - {"n", "selection", "seed"})
    if unknown:
        raise RetargetError(f"{where}.{unknown[0]}", "unknown option (known: n, selection, seed)")
    schema = {"n": nullable(integer(2)), "selection": choice(POSE_SELECTIONS, "selection"), "seed": seed}
    return _apply(schema, v, f"{where}.")


def directions(where: str, v: Any) -> str | list[str]:
    """`minimize` | `maximize`, or a list of them (a multi-objective study: one per value the job returns)."""
    one = choice(("minimize", "maximize"), "direction")
    if isinstance(v, str):
        return one(where, v)
    if isinstance(v, (list, tuple)) and v:
        return [one(f"{where}[{i}]", d) for i, d in enumerate(v)]
    raise RetargetError(where, f"must be minimize, maximize or a non-empty list of them, got {shown(v)}")


# What may follow the split in a list `objective: [val, <name>, ...]` (a multi-objective sweep, one
# hydra.sweeper.direction each): the run's metric each name stands for, as a path into metrics.json.
EXTRA_OBJECTIVES: dict[str, tuple[str, ...]] = {
    "smoothness": ("every_frame", "smoothness", "ratio"),  # predicted / true frame-to-frame jitter, every frame
    "fit_seconds": ("fit_seconds",),
}


def objectives(where: str, v: Any) -> str | list[str]:
    """`objective`: a split (train | val | test: its overall MSE), or a list of the split then EXTRA_OBJECTIVES."""
    split = choice(("train", "val", "test"), "split")
    if not isinstance(v, (list, tuple)):
        return choice(("train", "val", "test"))(where, v)
    if v:
        extra = choice(tuple(EXTRA_OBJECTIVES), "objective")
        return [split(f"{where}[0]", v[0]), *(extra(f"{where}[{i}]", x) for i, x in enumerate(v[1:], 1))]
    raise RetargetError(where, f"must be a split or a list [split, {', '.join(EXTRA_OBJECTIVES)}...], got {shown(v)}")


def objective_split(objective: str | Sequence[str]) -> str:
    """The split whose MSE a run optimises: `objective` itself, or a list's first entry."""
    return objective if isinstance(objective, str) else str(objective[0])


def objective_values(metrics: Mapping, objective: str | Sequence[str]) -> float | list[float]:
    """What a job returns: metrics["objective"], or, for an objective list, it and each extra's metric."""
    if isinstance(objective, str):
        return metrics["objective"]
    values = [metrics["objective"]]
    for name in objective[1:]:
        value: Any = metrics
        for key in EXTRA_OBJECTIVES[name]:
            value = value.get(key) if isinstance(value, Mapping) else None
        if not isinstance(value, (int, float)):
            path = ".".join(EXTRA_OBJECTIVES[name])
            raise RetargetError(
                "objective", f"{name}: the run has no {path} (a session without true weights on every frame?)"
            )
        values.append(float(value))
    return values


TOP: dict[str, Check] = {
    "poses": poses,
    "seed": seed,
    "objective": objectives,
    "region": nullable(text),
    "overwrite": boolean,
    "curves_format": choice(("parquet", "csv")),
}
# The sweeper's block (`trial.*`): storage, study, id and batch are filled in per job by the sweeper.
TRIAL: dict[str, Check] = {"report_every": integer(1), "workers": integer(1, MAX_WORKERS)}
TRIAL_FILLED = ("storage", "study", "id", "batch")
BLOCKS = ("data", "model", "preprocess", "postprocess", "trial", "hydra")  # the top-level keys that are config blocks


def check_model(spec: Mapping) -> dict:
    """The `model.*` options of the named model, type- and range-checked (keys of the other model are left
    alone: a sweep may carry both), plus the shape grid's size bound."""
    spec = _apply(COMMON_MODEL, spec, "model.")
    spec = _apply(SCHEMAS.get(spec.get("name"), SCHEMAS["ann"]), spec, "model.")
    if spec.get("name") in (*params.KERNEL_MODEL_NAMES, "blendfit"):
        return spec
    if spec.get("name") == "rbfn":
        if "shape_width" not in spec and "shape_step" not in spec:  # a saved model's parameters: no grid
            return spec
        grid = group_defaults("model", "rbfn") | spec
        points = grid_points(grid["shape_width"], grid["shape_step"])
        if points > MAX_GRID_POINTS:
            raise RetargetError(
                "model.shape_step",
                f"the shape grid would have {points:.3g} values (2 * shape_width / shape_step + 1); "
                f"at most {MAX_GRID_POINTS} (raise shape_step)",
            )
    else:
        layers = [spec.get("hidden")] if spec.get("hidden") is not None else (spec.get("region_hidden") or {}).values()
        for hidden in layers:
            if not isinstance(hidden, str):
                check_ann_memory(hidden, n_in=1, n_out=1, n_samples=1)  # hidden-to-hidden weights alone
        if "epochs" in spec:  # one sample, one curve: what any data needs at least
            check_epoch_memory(spec["epochs"], n_samples=1 if spec.get("trainer") != "batch" else 0, n_curves=1)
    return spec


MODEL_KEYS = tuple(dict.fromkeys(k for schema in (COMMON_MODEL, *SCHEMAS.values()) for k in schema))


def check_model_keys(spec: Mapping) -> None:
    """No `model.*` key that no model has (`model.kernal`); a key of another model is left alone (a sweep over
    `model` may carry both models' keys)."""
    name = spec.get("name")
    known = [*COMMON_MODEL, *SCHEMAS[name]] if name in SCHEMAS else list(MODEL_KEYS)
    unknown_option("model.", [k for k in spec if k not in MODEL_KEYS], known)


def model_options(spec: Mapping) -> dict:
    """The `model.*` options of `spec` with the keys it leaves out taken from its model's config
    (conf/model/<name>.yaml), checked: `{"name": "ann"}` is the experiment `retarget-lab model=ann` runs.
    A key given replaces the default's value whole: `region_hidden` names every region's topology (those it
    leaves out get Huang's), where Hydra's `model.region_hidden={upper: [5]}` merges into the YAML's mapping."""
    name = _apply(COMMON_MODEL, spec, "model.").get("name")
    if name not in MODEL_NAMES:
        raise RetargetError("model.name", f"unknown model {shown(name)} (choose from {', '.join(MODEL_NAMES)})")
    check_model_keys(spec)
    return check_model(group_defaults("model", name) | dict(spec))


def preprocess_options(options: Mapping) -> dict:
    """The `preprocess.*` options with the keys left out taken from the default preprocessing config
    (conf/preprocess/paper.yaml), checked."""
    return check_preprocess(group_defaults("preprocess") | dict(options))


def check_top(config: Mapping) -> dict:
    """The top-level `seed`, `objective` and `region`."""
    return _apply(TOP, config, "")


def check_trial(block: Mapping, prefix: str = "trial.") -> dict:
    """The `trial.*` block: report_every and workers typed; the keys the sweeper fills; nothing else."""
    unknown_option(prefix, block, [*TRIAL_FILLED, *TRIAL])
    return _apply(TRIAL, {k: v for k, v in block.items() if v is not None}, prefix)


def interpolated_keys(raw: Any) -> set[str]:
    """The top-level keys that an interpolation `${key...}` anywhere in `raw` (a config not yet resolved) reads:
    a sweep file's helper key (`network: {...}` read by `region: ${network.region}`) is used, not unknown."""
    if isinstance(raw, Mapping):
        return set().union(*(interpolated_keys(v) for v in raw.values()))
    if isinstance(raw, (list, tuple)):
        return set().union(*(interpolated_keys(v) for v in raw))
    return set(re.findall(r"\$\{\s*([A-Za-z_][\w-]*)[\w.\-\[\]]*\s*\}", raw)) if isinstance(raw, str) else set()


def check_config(config: Mapping, raw: Mapping | None = None, added: Collection[str] | None = None) -> None:
    """Every option of a composed run config (top level, model, preprocess, trial), before any data is loaded.
    An unknown key is an error, at the top level too, unless an interpolation of `raw` (the same config
    unresolved) reads it; with `added` (the top-level keys the command line adds), only those are checked there."""
    top = [k for k in config if k not in interpolated_keys(raw or {}) and (added is None or k in added)]
    unknown_option("", top, [*TOP, *BLOCKS])
    check_top(config)
    check_model_keys(config.get("model") or {})
    check_model(config.get("model") or {})
    check_preprocess(config.get("preprocess") or {})
    if config.get("postprocess") is not None:
        check_postprocess(config["postprocess"])
    check_trial(config.get("trial") or {})


# ---------------------------------------------------------------------------------------------- the sweeper
# `hydra.sweeper.*` of hydra/sweeper=retarget_optuna (hydra_plugins.retarget_lab_sweeper.config: its fields are
# typed Any there, so that a wrong value reaches these checks instead of OmegaConf's multi-line error).
MAX_TRIALS = 10_000_000  # a study's trials (a million trials of a second each is 12 days)
MAX_BATCH = 10_000  # trials asked, composed and launched together (n_jobs, population_size): each is a job config
SAMPLER_TYPES = ("tpe", "random", "grid", "cmaes", "bruteforce")
PRUNER_TYPES = ("median", "hyperband", "none")
CONSOLE_MODES = ("progress", "quiet", "verbose")  # retarget_lab.sweep.console.MODES
JOURNAL_LOCKS = ("symlink", "open")  # retarget_lab.sweep.journal.LOCKS


def callback_list(where: str, v: Any) -> list:
    """`hydra.sweeper.callbacks`: a list of {_target_: dotted.name, key: value, ...} (retarget_lab.sweep.callbacks
    imports and builds them)."""
    if isinstance(v, (str, bytes, Mapping)) or not isinstance(v, Collection):
        raise RetargetError(where, f"must be a list of {{_target_: dotted.name, key: value}}, got {shown(v)}")
    for i, item in enumerate(v):
        if not isinstance(item, Mapping) or not isinstance(item.get("_target_"), str) or not item["_target_"]:
            raise RetargetError(
                f"{where}[{i}]", f"must be a mapping with a _target_ (a dotted name), got {shown(item)}"
            )
    return list(v)


def resource(where: str, v: Any) -> Any:
    return v if v == "auto" else integer(1, MAX_TRIALS)(where, v)


SWEEPER: dict[str, Check] = {
    "n_trials": integer(1, MAX_TRIALS),
    "n_jobs": integer(1, MAX_BATCH),
    "direction": directions,
    "study_name": nullable(text),
    "storage": nullable(text),
    "max_failure_rate": number(ge=0, le=1),
    "trial_key": text,
    "population": boolean,
    "population_size": nullable(integer(1, MAX_BATCH)),
    "resume": choice(("auto", "force")),
    "console": choice(CONSOLE_MODES, "console mode"),
    "progress_every": number(gt=0),
    "custom_search_space": nullable(text),
    "journal_lock": choice(JOURNAL_LOCKS, "journal lock"),
    "callbacks": nullable(callback_list),
}
SAMPLER: dict[str, Check] = {
    "type": choice(SAMPLER_TYPES, "sampler"),
    "seed": nullable(seed),
    "n_startup_trials": integer(0, MAX_TRIALS),
    "multivariate": boolean,
    "constant_liar": boolean,
}
PRUNER: dict[str, Check] = {
    "type": choice(PRUNER_TYPES, "pruner"),
    "n_startup_trials": integer(0, MAX_TRIALS),
    "n_warmup_steps": integer(0),
    "interval_steps": integer(1),
    "min_resource": integer(1),
    "max_resource": resource,
    "reduction_factor": integer(2, 1000),
}


def check_sweeper(conf: Mapping) -> None:
    """Every `hydra.sweeper.*` value but `params` (the search space has its own grammar) typed and bounded; the
    sampler's keys as SAMPLER, or, for a `_target_` class, its seed (the class checks its other arguments)."""
    prefix = "hydra.sweeper."
    _apply(SWEEPER, conf, prefix)
    if isinstance(conf.get("pruner"), Mapping):
        _apply(PRUNER, conf["pruner"], f"{prefix}pruner.")
    sampler = conf.get("sampler")
    if isinstance(sampler, Mapping):
        given = {k: v for k, v in sampler.items() if v is not None}  # null: the default
        schema = {"seed": SAMPLER["seed"]} if "_target_" in given else SAMPLER
        _apply(schema, given, f"{prefix}sampler.")
