"""The value checks every option is declared with (types, ranges, choices), and the memory bounds.

A command line hands Hydra strings, and YAML is loose about types: `preprocess.regions=off` arrives as the
string "off" (truthy), `model.epochs=true` as a bool (== 1), `preprocess.pca_components=2.7` as a float that
`int()` would quietly cut to 2. A `Check` is `(where, value) -> value`, normalised, or a one-line
`RetargetError(where, ...)`: booleans only true/false, integers only integers, numbers only finite numbers.

They sit at the bottom of the package (beside errors.py) so that every layer declares its options with them: the
estimators their parameters (`models/params.py`), `experiments/options.py` the run config, `io/` its size limits.
Options that cost memory in proportion to their value are also bounded by an explicit estimate of the bytes they
allocate (`ann_bytes`, `shape_grid_bytes`, `epoch_bytes`) against `memory_budget()` (default 8 GiB,
`RETARGET_LAB_MAX_MEMORY_GB` to change it).
"""

from __future__ import annotations

import difflib
import math
import os
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from retarget_lab.errors import RetargetError

Check = Callable[[str, Any], Any]  # (where, value) -> the value, normalised; raises RetargetError

MAX_GRID_VALUES = 100  # a cross-validated hyper-parameter list (KRR, RBFI): each value is a leave-one-out pass
MAX_LAYER_UNITS = 100_000  # an ANN layer wider than this is a typo, whatever the memory
MAX_GRID_POINTS = 100_000  # shape-grid values (the paper's grid has 401)
MAX_SEED = 2**32 - 1  # numpy's RandomState (Optuna's samplers, the legacy seeding) refuses larger or negative seeds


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


def shown(v: Any) -> str:
    """A value as an error line quotes it: its repr, cut to 60 characters."""
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def boolean(where: str, v: Any) -> bool:
    if not _is_bool(v):
        raise RetargetError(where, f"must be true or false, got {shown(v)}")
    return bool(v)


def integer(low: int | None = None, high: int | None = None) -> Check:
    """An integer in [low, high] (either bound optional)."""
    rng = f" in [{low}, {high}]" if low is not None and high is not None else f" >= {low}" if low is not None else ""

    def check(where: str, v: Any) -> int:
        if not _is_int(v) or (low is not None and v < low) or (high is not None and v > high):
            raise RetargetError(where, f"must be an integer{rng}, got {shown(v)}{_as_integer(v)}")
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
        raise RetargetError(where, f"must be an integer seed in [0, {MAX_SEED}], got {shown(v)}{_as_integer(v)}")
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
            raise RetargetError(where, f"must be a number{rng}, got {shown(v)}")
        return float(v)

    return check


def _num(b: float) -> str:
    return str(int(b)) if float(b).is_integer() else str(b)


def choice(options: tuple[str, ...], noun: str = "value") -> Check:
    def check(where: str, v: Any) -> str:
        if not isinstance(v, str) or v not in options:
            raise RetargetError(where, f"unknown {noun} {shown(v)} (choose from {', '.join(options)})")
        return v

    check.choices = tuple(options)  # type: ignore[attr-defined] - read by the one-declaration test
    return check


def nullable(inner: Check) -> Check:
    def check(where: str, v: Any) -> Any:
        return None if v is None else inner(where, v)

    return check


def text(where: str, v: Any) -> str:
    if not isinstance(v, str) or not v:
        raise RetargetError(where, f"must be a non-empty string, got {shown(v)}")
    return v


def device(where: str, v: Any) -> str:
    if not isinstance(v, str) or not (v == "cpu" or v == "cuda" or v.startswith("cuda:")):
        raise RetargetError(where, f"must be 'cpu' or 'cuda', got {shown(v)}")
    return v


def hidden_layers(where: str, v: Any) -> str | tuple[int, ...]:
    """'huang' or a non-empty list of layer sizes, each an integer in [1, MAX_LAYER_UNITS]."""
    if v is not None and not isinstance(v, str) and isinstance(v, (list, tuple)) and not v:
        raise RetargetError(where, f"must be 'huang' or a list of layer sizes, got {shown(v)}")
    return network_layers(where, v)


def network_layers(where: str, v: Any) -> str | tuple[int, ...]:
    """An estimator's `hidden`: as `hidden_layers`, or empty (no hidden layer: a linear model)."""
    if v == "huang":
        return v
    if isinstance(v, str) or not isinstance(v, (list, tuple)):
        raise RetargetError(where, f"must be 'huang' or a list of layer sizes, got {shown(v)}")
    for i, h in enumerate(v):
        if not _is_int(h) or not 1 <= h <= MAX_LAYER_UNITS:
            raise RetargetError(
                f"{where}[{i}]", f"must be an integer layer size in [1, {MAX_LAYER_UNITS}], got {shown(h)}"
            )
    return tuple(int(h) for h in v)


def region_hidden(where: str, v: Any) -> dict:
    if not isinstance(v, Mapping):
        raise RetargetError(where, f"must be a mapping region -> layer sizes, got {shown(v)}")
    return {str(r): hidden_layers(f"{where}.{r}", h) for r, h in v.items()}


def scale_range(where: str, v: Any) -> tuple[float, float]:
    if isinstance(v, str) or not isinstance(v, (list, tuple)) or len(v) != 2 or not all(map(_is_number, v)):
        raise RetargetError(where, f"must be [low, high] with low < high, or null; got {shown(v)}")
    if not float(v[0]) < float(v[1]):
        raise RetargetError(where, f"must be [low, high] with low < high, or null; got {shown(v)}")
    return float(v[0]), float(v[1])


def number_list(ge: float | None = None, gt: float | None = None) -> Check:
    """A non-empty list of at most MAX_GRID_VALUES finite numbers (>= ge or > gt); a single number is a list of one."""
    bound = f" >= {_num(ge)}" if ge is not None else f" > {_num(gt)}" if gt is not None else ""

    def check(where: str, v: Any) -> tuple[float, ...]:
        values = [v] if _is_number(v) else v
        ok = isinstance(values, (list, tuple)) and 0 < len(values) <= MAX_GRID_VALUES
        ok = ok and all(_is_number(x) and (ge is None or x >= ge) and (gt is None or x > gt) for x in values)
        if not ok:
            raise RetargetError(where, f"must be a list of 1 to {MAX_GRID_VALUES} numbers{bound}, got {shown(v)}")
        return tuple(float(x) for x in values)

    return check


MAX_NAME_PAIRS = 1000  # pairs of shape names (blendfit's exclusive pairs): more is a typo


def name_pairs(where: str, v: Any) -> tuple[tuple[str, str], ...]:
    """A list of at most MAX_NAME_PAIRS pairs of two different non-empty shape names."""
    if isinstance(v, str) or not isinstance(v, (list, tuple)) or len(v) > MAX_NAME_PAIRS:
        raise RetargetError(where, f"must be a list of [name, name] pairs (at most {MAX_NAME_PAIRS}), got {shown(v)}")
    for i, pair in enumerate(v):
        ok = isinstance(pair, (list, tuple)) and len(pair) == 2 and all(isinstance(n, str) and n for n in pair)
        if not ok or pair[0] == pair[1]:
            raise RetargetError(f"{where}[{i}]", f"must be two different shape names, got {shown(pair)}")
    return tuple((str(a), str(b)) for a, b in v)


def positive_range(where: str, v: Any) -> tuple[float, float]:
    low, high = scale_range(where, v)
    if not low > 0:
        raise RetargetError(where, f"must be [low, high] with 0 < low < high, got {shown(v)}")
    return low, high


def apply(schema: Mapping[str, Check], values: Mapping, prefix: str) -> dict:
    """`values` with every key the schema declares checked and normalised (`prefix` + key names the option)."""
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


def check_params(estimator: Any, prefix: str = "model.") -> dict:
    """An estimator's parameters checked against its `_parameter_checks` (each parameter's one declaration),
    as a dict of the normalised values; the estimator itself is left as it is (scikit-learn's rule)."""
    return apply(type(estimator)._parameter_checks, estimator.get_params(deep=False), prefix)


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
