"""For a Hydra app's console entry: Hydra's errors as one `error:` line and exit status 2.

Hydra parses the command line before any sweeper runs and reports a grammar error as several lines and exit
status 1. `check_overrides(sys.argv[1:])`, called before the `@hydra.main` function, parses the overrides the
same way first (with Hydra's own argument and override parsers) and raises RetargetError instead. What only
composition finds (a key no config has, a value of the wrong type for Hydra's own or the sweeper's structured
config, a missing config group option, an interpolation that does not resolve: `${oc.env:UNSET}`, `${nope}`)
is turned into one RetargetError by `hydra_errors_as_one_line` around the call into Hydra, and by
`check_resolves` where the app or the sweeper resolves a config itself.
"""

from __future__ import annotations

import difflib
import os
import re
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from hydra._internal.utils import get_args_parser
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException, MissingConfigException
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import (
    ConfigAttributeError,
    ConfigKeyError,
    InterpolationResolutionError,
    InterpolationToMissingValueError,
    MissingMandatoryValue,
    OmegaConfBaseException,
)

from retarget_lab.errors import RetargetError


def check_overrides(argv: Sequence[str]) -> None:
    """Raise RetargetError naming the first override in `argv` that Hydra's grammar rejects."""
    overrides = get_args_parser().parse_known_args(list(argv))[0].overrides
    parser = OverridesParser.create()
    for text in overrides:
        try:
            parser.parse_override(text)
        except Exception as err:
            problem = " ".join(str(err).split())
            raise RetargetError(text.split("=", 1)[0], f"cannot parse '{text}': {problem}") from None


# ---------------------------------------------------------------------------------------------- Hydra's errors
# Hydra reports a composition or interpolation error as several lines (its message, OmegaConf's full_key /
# object_type lines, a hint about HYDRA_FULL_ERROR) and exit status 1, or, for `hydra.run.dir`, as a traceback.
# With HYDRA_FULL_ERROR=1 it raises the exception instead; `hydra_errors_as_one_line` sets it for the app's call
# into Hydra and turns the exception into a RetargetError naming the option.


@contextmanager
def hydra_errors_as_one_line(argv: Sequence[str], config_module: str | None = None) -> Iterator[None]:
    """Around the call into Hydra: its config errors as one RetargetError (a user's own HYDRA_FULL_ERROR=1
    keeps Hydra's report and traceback). `config_module`: the app's primary config package (config.yaml), to
    name the key of an interpolation error that Hydra raises without one."""
    if os.environ.get("HYDRA_FULL_ERROR") == "1":
        yield
        return
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        yield
    except (HydraException, OmegaConfBaseException) as err:
        raise hydra_error(err, argv, config_module) from None
    finally:
        os.environ.pop("HYDRA_FULL_ERROR", None)


def hydra_error(err: BaseException, argv: Sequence[str] = (), config_module: str | None = None) -> RetargetError:
    """The option and the problem of a Hydra or OmegaConf exception, on one line."""
    if isinstance(err, MissingConfigException) and err.missing_cfg_file:
        group, _, name = err.missing_cfg_file.rpartition("/")
        return RetargetError(group or "defaults", f"no config {name!r} (choose from {', '.join(err.options or [])})")
    ours = next((e for e in _chain(err) if isinstance(e, RetargetError)), None)
    if ours is not None:  # a resolver of ours failed (the sweeper's ${ann_grid:} on a bad data.path): its own line
        return ours
    cause = err if isinstance(err, OmegaConfBaseException) else err.__cause__
    if not isinstance(cause, OmegaConfBaseException):
        return RetargetError("config", _first_line(err))
    where = _full_key(cause, argv) or _override_reading(cause, argv)
    if not where and isinstance(cause, InterpolationResolutionError):
        named = _hydra_key_failing(argv, config_module)  # e.g. the sweeper instantiated with a failing sweep dir
        if named is not None:
            return named
    where = where or "config"
    if isinstance(cause, (ConfigAttributeError, ConfigKeyError)) and "not in" in _first_line(cause):
        parent = getattr(cause, "parent_node", None)
        known = [str(k) for k in parent.keys()] if isinstance(parent, DictConfig) else []
        key = where.rpartition(".")[2]
        close = difflib.get_close_matches(key, known, n=1)
        hint = f"; did you mean {where[: len(where) - len(key)]}{close[0]}?" if close else ""
        return RetargetError(where, f"unknown option{hint} (known: {', '.join(known)})")
    if isinstance(cause, InterpolationResolutionError):
        return RetargetError(where, interpolation_problem(cause))
    return RetargetError(where, _first_line(cause))


def interpolation_problem(err: BaseException) -> str:
    """'${oc.env:HOME_X}: environment variable HOME_X is not set' and the like, from an interpolation's error."""
    text = " ".join(_first_line(e) for e in _chain(err))
    env = re.search(r"Environment variable '([^']*)' not found", text)
    if env:
        name = env[1]
        return f"${{oc.env:{name}}}: environment variable {name} is not set (or give a default: ${{oc.env:{name},...}})"
    key = re.search(r"Interpolation key '([^']*)' not found", text)
    if key:
        return f"${{{key[1]}}}: no key {key[1]!r} in the config"
    if isinstance(err, (MissingMandatoryValue, InterpolationToMissingValueError)):
        return "reads a value that is not given (???)"
    return _first_line(err)


def check_resolves(cfg: DictConfig, keys: Iterable[str], definite_only: bool = False) -> None:
    """Raise RetargetError naming the first of `keys` (and every value below it) whose interpolation does not
    resolve. `definite_only`: only an unset environment variable or a key that is nowhere (in a sweep's master
    config, `${hydra.job.num}` and the like resolve only in a job)."""
    for key in keys:
        for path in _leaves(OmegaConf.select(cfg, key, throw_on_resolution_failure=False), key):
            try:
                OmegaConf.select(cfg, path, throw_on_resolution_failure=True)
            except (InterpolationResolutionError, MissingMandatoryValue) as err:
                problem = interpolation_problem(err)
                if not definite_only or problem.startswith("${"):
                    raise RetargetError(path, problem) from None


def _leaves(node: Any, path: str) -> Iterator[str]:
    if isinstance(node, DictConfig):
        for k in node.keys():
            yield from _leaves(node._get_node(k), f"{path}.{k}" if path else str(k))
    elif isinstance(node, ListConfig):
        for i in range(len(node)):
            yield from _leaves(node._get_node(i), f"{path}[{i}]")
    else:
        yield path


def _full_key(err: OmegaConfBaseException, argv: Sequence[str]) -> str:
    key = str(getattr(err, "full_key", "") or "")
    if key and "." not in key:  # a `+a.b.key=` merged into a structured node names only the key
        given = [a.partition("=")[0].lstrip("+") for a in argv if "=" in a]
        key = next((g for g in given if g.endswith(f".{key}")), key)
    return key


def _hydra_key_failing(argv: Sequence[str], config_module: str | None) -> RetargetError | None:
    """The first of Hydra's own paths (the sweep and run dirs, the sweeper's options) that does not resolve, as
    one RetargetError: Hydra resolves the sweeper's options when it instantiates it, and its error names no key.
    Only on that error path, the config is composed again (Hydra's compose API) to find it; None if that fails."""
    from hydra import compose, initialize_config_module

    if config_module is None:
        return None
    try:
        given = get_args_parser().parse_known_args(list(argv))[0].overrides
        parsed = OverridesParser.create().parse_overrides(given)
        overrides = [text for text, o in zip(given, parsed) if not o.is_sweep_override()]  # as a sweep's master
        with initialize_config_module(config_module=config_module, version_base="1.3"):
            cfg = compose("config", overrides, return_hydra_config=True)
    except Exception:  # noqa: BLE001 - a diagnosis only: the caller says "config"
        return None
    try:
        check_resolves(cfg, ["hydra.sweep.dir", "hydra.run.dir", "hydra.sweeper"], definite_only=True)
    except RetargetError as err:
        return err
    return None


def _override_reading(err: BaseException, argv: Sequence[str]) -> str:
    """The command-line override whose value holds the environment variable or key an interpolation missed."""
    text = " ".join(_first_line(e) for e in _chain(err))
    named = re.findall(r"'([^']*)' not found", text)
    for arg in argv:
        key, eq, value = arg.partition("=")
        if eq and "${" in value and any(n in value for n in named):
            return key.lstrip("+")
    return ""


def _chain(err: BaseException | None) -> Iterator[BaseException]:
    while err is not None:
        yield err
        err = err.__cause__ or err.__context__


def _first_line(err: BaseException) -> str:
    text = str(getattr(err, "msg", None) or err)
    return " ".join(text.strip().splitlines()[0].split()) if text.strip() else type(err).__name__
