"""The params grammar -> Optuna distributions, parsed by Hydra's own OverridesParser.

The grammar is hydra-optuna-sweeper's, so configs port:

- `choice(a, b, c)` or `a,b,c` (elements may be lists or dicts: `choice([10,10],[15,10],[25])`), or a YAML
  list -> a categorical;
- `range(start, stop[, step])`, stop exclusive as everywhere in Hydra. Points are computed in decimal from the
  literals, so `range(0.8, 1.0, 0.05)` is exactly 0.8, 0.85, 0.9, 0.95. An int range is an IntDistribution
  (ordered); a float range is a categorical over its exact points, so that no sampler proposes a value between
  or beside them (use `interval` for a continuous float);
- `interval(low, high)` -> a FloatDistribution; `tag(int, interval(...))` an IntDistribution; `tag(log, ...)`
  on an interval or on an int range with step 1 samples on a log scale;
- `shuffle(...)` is accepted and changes nothing (Optuna decides the order).

Anything else (`x=5`) is not swept: it is passed to every job unchanged.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from decimal import ROUND_CEILING, Decimal
from typing import Any

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import ChoiceSweep, IntervalSweep, Override, QuotedString, RangeSweep
from optuna.distributions import BaseDistribution, CategoricalDistribution, FloatDistribution, IntDistribution

from retarget_lab.errors import RetargetError


@dataclass(frozen=True)
class Param:
    """One swept parameter: its Optuna distribution and, when discrete, the exact points a grid visits."""

    name: str  # the override key as written (`model.kernel`, `+extra`): also the Optuna param name
    where: str  # where the user wrote it, for error messages
    override: Override
    distribution: BaseDistribution
    points: Sequence[Any] | None  # the values as Optuna stores them (an int range: a lazy range); None: interval
    texts: tuple[str, ...] = ()  # a categorical's choices in override syntax

    def to_override(self, value: Any) -> str:
        """`name=value` in override syntax, for the job's command line."""
        if self.texts:
            return f"{self.name}={self.texts[int(self.distribution.to_internal_repr(value))]}"
        return f"{self.name}={hydra_text(value)}"


@dataclass(frozen=True)
class SearchSpace:
    params: dict[str, Param]
    fixed: tuple[str, ...]  # overrides that are not swept, passed to every job unchanged

    @property
    def distributions(self) -> dict[str, BaseDistribution]:
        return {name: p.distribution for name, p in self.params.items()}

    def grid(self) -> list[dict[str, Any]]:
        """Every combination of the params' points, in order (the params must all be discrete)."""
        names = list(self.params)
        size = math.prod(len(self.params[n].points or ()) for n in names)
        if size > MAX_GRID:  # the list below holds every point: bound it before building it
            raise RetargetError(
                "hydra.sweeper.params", f"the grid has {size} points, at most {MAX_GRID}; sample it instead"
            )
        return [
            dict(zip(names, combo, strict=True)) for combo in itertools.product(*(self.params[n].points for n in names))
        ]

    def job_overrides(self, values: Mapping[str, Any]) -> list[str]:
        return [*self.fixed, *(p.to_override(values[name]) for name, p in self.params.items())]


def parse_search_space(params: Mapping[str, Any], arguments: Sequence[str], parser: OverridesParser) -> SearchSpace:
    """`hydra.sweeper.params` plus the command-line overrides (which win) as a SearchSpace."""
    entries: dict[str, tuple[str, str]] = {}  # key -> (where, override text)
    for key, value in params.items():
        text = (
            f"choice({', '.join(hydra_text(v) for v in value)})"
            if isinstance(value, Sequence) and not isinstance(value, str)
            else str(value)
        )
        entries[str(key)] = (f"hydra.sweeper.params.{key}", f"{key}={text}")
    for argument in arguments:
        key = argument.split("=", 1)[0]
        entries[key] = (key, argument)

    swept: dict[str, Param] = {}
    fixed: list[str] = []
    for where, text in entries.values():
        override = _parse(parser, where, text)
        if override.is_sweep_override():
            name = override.get_key_element()
            swept[name] = Param(name, where, override, *_distribution(override, where))
        else:
            fixed.append(text)
    return SearchSpace(swept, tuple(fixed))


def _parse(parser: OverridesParser, where: str, text: str) -> Override:
    try:
        return parser.parse_override(text)
    except Exception as err:  # Hydra raises HydraException with multi-line messages
        raise RetargetError(where, f"cannot parse '{text}': {one_line(err)}") from None


def _distribution(override: Override, where: str) -> tuple[Any, ...]:
    """(distribution, points, texts) for Param."""
    value = override.value()
    tags = set(getattr(value, "tags", ()))
    if isinstance(value, ChoiceSweep):
        _check_tags(tags, set(), where)
        if not value.list:
            raise RetargetError(where, "choice() needs at least one value")
        # Optuna's choices must be primitives: a list or dict is stored as its override text
        choices = tuple(v if isinstance(v, (str, int, float, bool)) else hydra_text(v) for v in value.list)
        return CategoricalDistribution(choices), choices, tuple(hydra_text(v) for v in value.list)
    if isinstance(value, RangeSweep):
        _check_tags(tags, {"log"}, where)
        points = range_points(value.start, value.stop, value.step, where)
        if isinstance(points, range):  # an int range stays lazy: O(1) however long
            step = abs(points.step) if len(points) > 1 else 1
            if "log" in tags and step != 1:
                raise RetargetError(where, "tag(log, range(...)) needs step 1 (Optuna cannot combine log and step)")
            low, high = min(points[0], points[-1]), max(points[0], points[-1])
            return IntDistribution(low, high, step=1 if "log" in tags else step, log="log" in tags), points
        if "log" in tags:
            raise RetargetError(where, "tag(log, ...) of a float range: use tag(log, interval(low, high))")
        return CategoricalDistribution(points), points, tuple(map(hydra_text, points))
    if isinstance(value, IntervalSweep):
        _check_tags(tags, {"log", "int"}, where)
        low, high = value.start, value.end
        if not low < high:
            raise RetargetError(where, f"interval({low}, {high}) is empty: low must be below high")
        if "log" in tags and low <= 0:
            raise RetargetError(where, "tag(log, interval(low, high)) needs low > 0")
        if "int" in tags:
            if low != int(low) or high != int(high):
                raise RetargetError(where, "tag(int, interval(low, high)) needs whole-number bounds")
            return IntDistribution(int(low), int(high), log="log" in tags), None
        return FloatDistribution(low, high, log="log" in tags), None
    raise RetargetError(where, f"unsupported sweep '{override.input_line}'")  # glob() and future Hydra sweeps


MAX_FLOAT_RANGE = 100_000  # a float range is a categorical: every point is stored in the study
MAX_GRID = 1_000_000  # grid points a grid sampler's sweep lists


def range_points(start: float, stop: float, step: float, where: str) -> Sequence[Any]:
    """The points of Hydra's range(start, stop, step), stop exclusive, computed in decimal: no float drift.
    An int range is a lazy `range` (never materialised); a float range a tuple of at most MAX_FLOAT_RANGE."""
    if step == 0:
        raise RetargetError(where, "range() step must not be 0")
    if all(isinstance(x, int) and not isinstance(x, bool) for x in (start, stop, step)):
        if not range(start, stop, step):
            raise RetargetError(where, f"range({start}, {stop}, {step}) is empty")
        return range(start, stop, step)
    # Python's repr of a float is the shortest text that reads back as it, i.e. the literal the user wrote.
    d_start, d_stop, d_step = (Decimal(repr(x)) for x in (start, stop, step))
    count = int(((d_stop - d_start) / d_step).to_integral_value(rounding=ROUND_CEILING))
    if count <= 0:
        raise RetargetError(where, f"range({start}, {stop}, {step}) is empty")
    if count > MAX_FLOAT_RANGE:
        raise RetargetError(
            where, f"range({start}, {stop}, {step}) has {count} points, at most {MAX_FLOAT_RANGE}; use interval()"
        )
    return tuple(float(d_start + i * d_step) for i in range(count))


def _check_tags(tags: set[str], known: set[str], where: str) -> None:
    if unknown := tags - known:
        raise RetargetError(where, f"unknown tag {', '.join(sorted(unknown))} (known here: {sorted(known) or 'none'})")


def hydra_text(value: Any) -> str:
    """`value` in Hydra's override syntax (strings quoted, so '1' stays a string)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, QuotedString):  # a quoted string inside a parsed dict or list: its text
        value = value.text
    if isinstance(value, str):
        # Hydra quoted strings: escape quotes, and double the backslashes that precede a quote or the end.
        return "'" + re.sub(r"(\\*)('|$)", lambda m: m.group(1) * 2 + ("\\'" if m.group(2) else ""), value) + "'"
    if isinstance(value, Mapping):
        return "{" + ",".join(f"{k}:{hydra_text(v)}" for k, v in value.items()) + "}"
    if isinstance(value, Sequence):
        return "[" + ",".join(hydra_text(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as a Hydra override value")


def one_line(err: BaseException) -> str:
    """An exception's message on one line."""
    return " ".join(str(err).split()) or type(err).__name__
