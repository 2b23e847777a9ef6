"""The one declaration of every experiment option's type and range, checked before any work.

A command line hands Hydra strings, and YAML is loose about types: `preprocess.regions=off` arrives as the
string "off" (truthy), `model.epochs=true` as a bool (== 1), `preprocess.pca_components=2.7` as a float that
`int()` would quietly cut to 2. So every `model.*` and `preprocess.*` value, and the top-level `seed`, is
checked here against an explicit type (booleans only true/false, integers only integers, numbers only finite
numbers) and range, and a wrong one stops with one line naming the option and what it must be.

Every option's default lives in the packaged config (conf/, read by `retarget_lab.defaults`): `model_options` and
`preprocess_options` complete what a caller leaves out from conf/model/<name>.yaml and conf/preprocess/paper.yaml,
so the Python API and the app run the same experiment for the same words.

Options that cost memory in proportion to their value (an ANN's layer sizes, the RBF shape grid, the epochs) are
also bounded by an explicit estimate of the bytes they allocate (`ann_bytes`, `shape_grid_bytes`, `epoch_bytes`)
against `memory_budget()` (default 8 GiB, `RETARGET_LAB_MAX_MEMORY_GB` to change it). Every seed lies in numpy's
range (`seed`). An unknown key is an error naming the closest known one (`unknown_option`), at the top level too
unless an interpolation reads it (a sweep file's helper key). The sweeper's own options (`hydra.sweeper.*`:
`SWEEPER`, `SAMPLER`, `PRUNER`, `check_sweeper`) are declared here as well, and checked by the sweeper.
"""

from __future__ import annotations

import difflib
import math
import os
import re
from collections.abc import Callable, Collection, Mapping
from typing import Any

import numpy as np

from retarget_lab.defaults import group_defaults
from retarget_lab.errors import RetargetError

Check = Callable[[str, Any], Any]  # (where, value) -> the value, normalised; raises RetargetError

ACTIVATIONS = ("sigmoid", "tanh")
OPTIMIZERS = ("sgd", "adam")
REDUCTIONS = ("sum", "mean")
INITS = ("pybrain", "uniform", "normal")  # "normal" is the old name of "pybrain"
TRAINERS = ("online", "batch")
KERNEL_NAMES = ("multiquadric", "inverse", "gaussian", "linear", "cubic", "quintic", "thin_plate")
RBFI_KERNEL_NAMES = (
    "thin_plate_spline",
    "cubic",
    "quintic",
    "linear",
    "multiquadric",
    "inverse_multiquadric",
    "inverse_quadratic",
    "gaussian",
)
MODEL_NAMES = ("rbfn", "ann", "krr", "gp", "rbfi", "blendfit")
MAX_GRID_VALUES = 100  # a cross-validated hyper-parameter list (KRR, RBFI): each value is a leave-one-out pass
MAX_LAYER_UNITS = 100_000  # an ANN layer wider than this is a typo, whatever the memory
MAX_GRID_POINTS = 100_000  # shape-grid values (the paper's grid has 401)
MAX_SEED = 2**32 - 1  # numpy's RandomState (Optuna's samplers, the legacy seeding) refuses larger or negative seeds
MAX_WORKERS = 1024  # threads of a population job: more is a typo, whatever the machine


def memory_budget() -> float:
    """Bytes one experiment may allocate for its largest arrays (RETARGET_LAB_MAX_MEMORY_GB, default 8)."""
    raw = os.environ.get("RETARGET_LAB_MAX_MEMORY_GB", "8")
    try:
        gb = float(raw)
    except ValueError:
        raise RetargetError("RETARGET_LAB_MAX_MEMORY_GB", f"must be a number of GiB, got {raw!r}") from None
    if not (math.isfinite(gb) and gb > 0):
        raise RetargetError("RETARGET_LAB_MAX_MEMORY_GB", f"must be a number of GiB > 0, got {raw!r}")
    return gb * 2**30


# ---------------------------------------------------------------------------------------------- value checks
def _is_bool(v: Any) -> bool:
    return isinstance(v, (bool, np.bool_))


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not _is_bool(v)


def _is_number(v: Any) -> bool:
    return (_is_int(v) or isinstance(v, (float, np.floating))) and math.isfinite(float(v))


def _got(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def boolean(where: str, v: Any) -> bool:
    if not _is_bool(v):
        raise RetargetError(where, f"must be true or false, got {_got(v)}")
    return bool(v)


def integer(low: int | None = None, high: int | None = None) -> Check:
    """An integer in [low, high] (either bound optional)."""
    rng = f" in [{low}, {high}]" if low is not None and high is not None else f" >= {low}" if low is not None else ""

    def check(where: str, v: Any) -> int:
        if not _is_int(v) or (low is not None and v < low) or (high is not None and v > high):
            raise RetargetError(where, f"must be an integer{rng}, got {_got(v)}{_as_integer(v)}")
        return int(v)

    return check


def _as_integer(v: Any) -> str:
    """A hint for a whole number written as a float (`1e3`, `2.0`): integers are refused in float spelling, as
    2.7 is, rather than cut, so the hint says how to write it."""
    if isinstance(v, (float, np.floating)) and math.isfinite(v) and float(v).is_integer() and abs(v) < 1e16:
        return f" (write {int(v)})"
    return ""


def seed(where: str, v: Any) -> int:
    """A random seed: an integer numpy accepts everywhere (RandomState's [0, 2**32 - 1])."""
    if not _is_int(v) or not 0 <= v <= MAX_SEED:
        raise RetargetError(where, f"must be an integer seed in [0, {MAX_SEED}], got {_got(v)}{_as_integer(v)}")
    return int(v)


def number(gt: float | None = None, ge: float | None = None, le: float | None = None) -> Check:
    """A finite number with the given bounds (gt: >, ge: >=, le: <=)."""
    if gt is not None and le is not None:
        rng = f" in ({_num(gt)}, {_num(le)}]"
    elif ge is not None and le is not None:
        rng = f" in [{_num(ge)}, {_num(le)}]"
    else:
        rng = "".join(f" {op} {_num(b)}" for op, b in ((">", gt), (">=", ge), ("<=", le)) if b is not None)

    def check(where: str, v: Any) -> float:
        ok = _is_number(v)
        ok = ok and (gt is None or v > gt) and (ge is None or v >= ge) and (le is None or v <= le)
        if not ok:
            raise RetargetError(where, f"must be a number{rng}, got {_got(v)}")
        return float(v)

    return check


def _num(b: float) -> str:
    return str(int(b)) if float(b).is_integer() else str(b)


def choice(options: tuple[str, ...], noun: str = "value") -> Check:
    def check(where: str, v: Any) -> str:
        if not isinstance(v, str) or v not in options:
            raise RetargetError(where, f"unknown {noun} {_got(v)} (choose from {', '.join(options)})")
        return v

    return check


def nullable(inner: Check) -> Check:
    def check(where: str, v: Any) -> Any:
        return None if v is None else inner(where, v)

    return check


def text(where: str, v: Any) -> str:
    if not isinstance(v, str) or not v:
        raise RetargetError(where, f"must be a non-empty string, got {_got(v)}")
    return v


def device(where: str, v: Any) -> str:
    if not isinstance(v, str) or not (v == "cpu" or v == "cuda" or v.startswith("cuda:")):
        raise RetargetError(where, f"must be 'cpu' or 'cuda', got {_got(v)}")
    return v


def hidden_layers(where: str, v: Any) -> str | tuple[int, ...]:
    """'huang' or a non-empty list of layer sizes, each an integer in [1, MAX_LAYER_UNITS]."""
    if v == "huang":
        return v
    if isinstance(v, str) or not isinstance(v, (list, tuple)) or not v:
        raise RetargetError(where, f"must be 'huang' or a list of layer sizes, got {_got(v)}")
    for i, h in enumerate(v):
        if not _is_int(h) or not 1 <= h <= MAX_LAYER_UNITS:
            raise RetargetError(
                f"{where}[{i}]", f"must be an integer layer size in [1, {MAX_LAYER_UNITS}], got {_got(h)}"
            )
    return tuple(int(h) for h in v)


def region_hidden(where: str, v: Any) -> dict:
    if not isinstance(v, Mapping):
        raise RetargetError(where, f"must be a mapping region -> layer sizes, got {_got(v)}")
    return {str(r): hidden_layers(f"{where}.{r}", h) for r, h in v.items()}


def scale_range(where: str, v: Any) -> tuple[float, float]:
    if isinstance(v, str) or not isinstance(v, (list, tuple)) or len(v) != 2 or not all(map(_is_number, v)):
        raise RetargetError(where, f"must be [low, high] with low < high, or null; got {_got(v)}")
    if not float(v[0]) < float(v[1]):
        raise RetargetError(where, f"must be [low, high] with low < high, or null; got {_got(v)}")
    return float(v[0]), float(v[1])


def number_list(ge: float | None = None, gt: float | None = None) -> Check:
    """A non-empty list of at most MAX_GRID_VALUES finite numbers (>= ge or > gt); a single number is a list of one."""
    bound = f" >= {_num(ge)}" if ge is not None else f" > {_num(gt)}" if gt is not None else ""

    def check(where: str, v: Any) -> tuple[float, ...]:
        values = [v] if _is_number(v) else v
        ok = isinstance(values, (list, tuple)) and 0 < len(values) <= MAX_GRID_VALUES
        ok = ok and all(_is_number(x) and (ge is None or x >= ge) and (gt is None or x > gt) for x in values)
        if not ok:
            raise RetargetError(where, f"must be a list of 1 to {MAX_GRID_VALUES} numbers{bound}, got {_got(v)}")
        return tuple(float(x) for x in values)

    return check


def positive_range(where: str, v: Any) -> tuple[float, float]:
    low, high = scale_range(where, v)
    if not low > 0:
        raise RetargetError(where, f"must be [low, high] with 0 < low < high, got {_got(v)}")
    return low, high


# ---------------------------------------------------------------------------------------------- the schema
PREPROCESS: dict[str, Check] = {
    "stabilise": boolean,
    "refine_iterations": integer(0, 1000),
    "regions": boolean,
    "standardise": boolean,
    "pca_variance": nullable(number(gt=0, le=1)),
    "pca_components": nullable(integer(1)),
    "whiten": boolean,
    "scale": nullable(scale_range),
}
COMMON_MODEL: dict[str, Check] = {"name": choice(MODEL_NAMES, "model")}
RBFN: dict[str, Check] = {
    "kernel": choice(KERNEL_NAMES, "kernel"),
    "epsilon": nullable(number(gt=0)),
    "smooth": number(),
    "shape_search": boolean,
    "shape_width": number(gt=0),
    "shape_step": number(gt=0),
    "select_on": choice(("val", "test")),
}
ANN: dict[str, Check] = {
    "hidden": nullable(hidden_layers),
    "region_hidden": nullable(region_hidden),
    "activation": choice(ACTIVATIONS),
    "optimizer": choice(OPTIMIZERS),
    "learning_rate": number(gt=0),
    "epochs": integer(1),
    "loss_reduction": choice(REDUCTIONS),
    "init": choice(INITS),
    "trainer": choice(TRAINERS),
    "seed": seed,
    "device": device,
}
ANN_PARAMS = tuple(k for k in ANN if k not in ("hidden", "region_hidden"))  # ANNRegressor's, but for hidden
# The models beyond the paper (docs/beyond_paper.md): keys are their estimators' parameters.
KRR: dict[str, Check] = {"alphas": number_list(gt=0), "length_scales": number_list(gt=0)}
GP: dict[str, Check] = {
    "ard": boolean,
    "n_restarts": integer(0, 100),
    "length_scale_bounds": positive_range,
    "noise_bounds": positive_range,
    "seed": seed,
}
RBFI: dict[str, Check] = {
    "kernel": choice(RBFI_KERNEL_NAMES, "kernel"),
    "degree": nullable(integer(-1, 5)),
    "smoothings": number_list(ge=0),
    "epsilons": number_list(gt=0),
}

MAX_EXCLUSIVE = 1000  # exclusive pairs of blendfit: more is a typo


def name_pairs(where: str, v: Any) -> tuple[tuple[str, str], ...]:
    """A list of at most MAX_EXCLUSIVE pairs of two different non-empty shape names."""
    if isinstance(v, str) or not isinstance(v, (list, tuple)) or len(v) > MAX_EXCLUSIVE:
        raise RetargetError(where, f"must be a list of [name, name] pairs (at most {MAX_EXCLUSIVE}), got {_got(v)}")
    for i, pair in enumerate(v):
        ok = isinstance(pair, (list, tuple)) and len(pair) == 2 and all(isinstance(n, str) and n for n in pair)
        if not ok or pair[0] == pair[1]:
            raise RetargetError(f"{where}[{i}]", f"must be two different shape names, got {_got(pair)}")
    return tuple((str(a), str(b)) for a, b in v)


# blendfit (retarget_lab.models.blendfit): keys are its estimator's parameters but shape_names (set per region).
BLENDFIT: dict[str, Check] = {
    "source": choice(("labels", "rig"), "source"),
    "alphas": number_list(gt=0),
    "l1": number(ge=0),
    "l2": number(ge=0),
    "temporal": number(ge=0),
    "symmetry": number(ge=0),
    "exclusion": number(ge=0),
    "exclusive": name_pairs,
    "solve": choice(("frame", "take"), "solve"),
    "roughness": number(ge=0),
}
SCHEMAS: dict[str, dict[str, Check]] = {
    "rbfn": RBFN,
    "ann": ANN,
    "krr": KRR,
    "gp": GP,
    "rbfi": RBFI,
    "blendfit": BLENDFIT,
}
POSE_SELECTIONS = ("random", "farthest")  # retarget_lab.data.poses.SELECTIONS


def poses(where: str, v: Any) -> dict:
    """The `poses.*` options: n (null = every training pose, else an integer >= 2), selection, seed."""
    if not isinstance(v, Mapping):
        raise RetargetError(where, f"must be a mapping with n, selection and seed, got {_got(v)}")
    unknown = sorted(set(v) - {"n", "selection", "seed"})
    if unknown:
        raise RetargetError(f"{where}.{unknown[0]}", "unknown option (known: n, selection, seed)")
    schema = {"n": nullable(integer(2)), "selection": choice(POSE_SELECTIONS, "selection"), "seed": seed}
    return _apply(schema, v, f"{where}.")


TOP: dict[str, Check] = {
    "poses": poses,
    "seed": seed,
    "objective": choice(("train", "val", "test")),
    "region": nullable(text),
    "overwrite": boolean,
    "curves_format": choice(("parquet", "csv")),
}
# The sweeper's block (`trial.*`): storage, study, id and batch are filled in per job by the sweeper.
TRIAL: dict[str, Check] = {"report_every": integer(1), "workers": integer(1, MAX_WORKERS)}
TRIAL_FILLED = ("storage", "study", "id", "batch")
BLOCKS = ("data", "model", "preprocess", "trial", "hydra")  # the top-level keys that are config blocks


def _apply(schema: Mapping[str, Check], values: Mapping, prefix: str) -> dict:
    out = dict(values)
    for key, check in schema.items():
        if key in out:
            out[key] = check(f"{prefix}{key}", out[key])
    return out


def unknown_option(prefix: str, keys, known) -> None:
    """Refuse the first of `keys` not in `known`, naming the closest known key when one is close (a typo:
    `model.kernal` -> model.kernel), else listing them: an unknown key would be recorded and silently ignored."""
    unknown = sorted(set(keys) - set(known), key=str)
    if unknown:
        key = str(unknown[0])
        close = difflib.get_close_matches(key, [str(k) for k in known], n=1, cutoff=0.6)
        hint = f"; did you mean {prefix}{close[0]}?" if close else ""
        listed = ", ".join(str(k) for k in known)
        raise RetargetError(f"{prefix}{key}", f"unknown option{hint} (known: {listed})")


def check_preprocess(options: Mapping) -> dict:
    """The `preprocess.*` options, type- and range-checked; an unknown key is an error."""
    unknown_option("preprocess.", options, PREPROCESS)
    return _apply(PREPROCESS, options, "preprocess.")


def check_model(spec: Mapping) -> dict:
    """The `model.*` options of the named model, type- and range-checked (keys of the other model are left
    alone: a sweep may carry both), plus the shape grid's size bound."""
    spec = _apply(COMMON_MODEL, spec, "model.")
    spec = _apply(SCHEMAS.get(spec.get("name"), ANN), spec, "model.")
    if spec.get("name") in ("krr", "gp", "rbfi", "blendfit"):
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
        raise RetargetError("model.name", f"unknown model {_got(name)} (choose from {', '.join(MODEL_NAMES)})")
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
    check_trial(config.get("trial") or {})


# ---------------------------------------------------------------------------------------------- the sweeper
# `hydra.sweeper.*` of hydra/sweeper=retarget_optuna (hydra_plugins.retarget_lab_sweeper.config: its fields are
# typed Any there, so that a wrong value reaches these checks instead of OmegaConf's multi-line error).
MAX_TRIALS = 10_000_000  # a study's trials (a million trials of a second each is 12 days)
MAX_BATCH = 10_000  # trials asked, composed and launched together (n_jobs, population_size): each is a job config
SAMPLER_TYPES = ("tpe", "random", "grid", "cmaes", "bruteforce")
PRUNER_TYPES = ("median", "hyperband", "none")
CONSOLE_MODES = ("progress", "quiet", "verbose")  # retarget_lab.sweep.console.MODES


def resource(where: str, v: Any) -> Any:
    return v if v == "auto" else integer(1, MAX_TRIALS)(where, v)


SWEEPER: dict[str, Check] = {
    "n_trials": integer(1, MAX_TRIALS),
    "n_jobs": integer(1, MAX_BATCH),
    "direction": choice(("minimize", "maximize"), "direction"),
    "study_name": nullable(text),
    "storage": nullable(text),
    "max_failure_rate": number(ge=0, le=1),
    "trial_key": text,
    "population": boolean,
    "population_size": nullable(integer(1, MAX_BATCH)),
    "resume": choice(("auto", "force")),
    "console": choice(CONSOLE_MODES, "console mode"),
    "progress_every": number(gt=0),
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


# ---------------------------------------------------------------------------------------------- memory
def grid_points(width: float, step: float) -> float:
    """How many values `shape_grid(X, width, step)` has before dropping non-positive ones: 2 round(w/s) + 1."""
    return 2 * round(width / step) + 1


def ann_bytes(layers: list[int], n_samples: int) -> float:
    """An estimate of the bytes a full-batch MLP allocates: float64 weights and biases four times (values,
    gradients and Adam's two moments) and every layer's activations for the batch three times (forward,
    backward, the activation's derivative)."""
    params = sum((a + 1) * b for a, b in zip(layers[:-1], layers[1:]))
    return 8.0 * (4 * params + 3 * n_samples * sum(layers))


def check_ann_memory(hidden: tuple[int, ...], n_in: int, n_out: int, n_samples: int, where: str = "model.hidden"):
    need, budget = ann_bytes([n_in, *hidden, n_out], n_samples), memory_budget()
    if need > budget:
        raise RetargetError(
            where,
            f"layers {list(hidden)} need about {need / 2**30:.3g} GiB, more than the "
            f"{budget / 2**30:.3g} GiB budget (RETARGET_LAB_MAX_MEMORY_GB)",
        )


def epoch_bytes(epochs: int, n_samples: int, n_curves: int) -> float:
    """The arrays that grow with the epochs: the online trainer's sample orders (`epoch_orders`: (epochs, n)
    float64 keys and their int64 argsort) and every epoch's float64 MSE on each curve (train, each eval split)."""
    return 8.0 * epochs * (2 * n_samples + n_curves)


def check_epoch_memory(epochs: int, n_samples: int, n_curves: int, where: str = "model.epochs") -> None:
    need, budget = epoch_bytes(epochs, n_samples, n_curves), memory_budget()
    if need > budget:
        raise RetargetError(
            where,
            f"{epochs} epochs need about {need / 2**30:.3g} GiB for the per-epoch sample orders and curves, more "
            f"than the {budget / 2**30:.3g} GiB budget (RETARGET_LAB_MAX_MEMORY_GB)",
        )


def shape_grid_bytes(n_grid: int, n_train: int, n_eval: int, n_out: int) -> float:
    """The stacked RBF solve of every grid value (rbf_grid_predict): the (G, N, N) matrices twice (the kernel
    and LAPACK's copy), the (G, n_eval, N) evaluation kernel and the (G, N, m) and (G, n_eval, m) results."""
    return 8.0 * n_grid * (2 * n_train**2 + n_eval * n_train + (n_train + n_eval) * n_out)


def check_grid_memory(n_grid: int, n_train: int, n_eval: int, n_out: int) -> None:
    need, budget = shape_grid_bytes(n_grid, n_train, n_eval, n_out), memory_budget()
    if need > budget:
        raise RetargetError(
            "model.shape_step",
            f"the shape search over {n_grid} values needs about {need / 2**30:.3g} GiB, more than the "
            f"{budget / 2**30:.3g} GiB budget (raise shape_step or RETARGET_LAB_MAX_MEMORY_GB)",
        )
