"""The one reader of the experiment defaults for the Hydra-free core: the Hydra configs of `retarget-lab` (the
checkout's conf/, shipped as the data package retarget_lab.conf), read as plain YAML.

Every experiment option's default is written once, in these YAML files: `retarget-lab model=ann` composes them
with Hydra, and `run_experiment(session, model={"name": "ann"})` fills the keys a notebook leaves out from the
same file (`group_defaults("model", "ann")`), read here as plain YAML. The files hold every value, not only what
differs from the code, so `retarget-lab --cfg job` shows the whole experiment and a sweep's identity (the
resolved job config) changes whenever a default does.

The only interpolation a group file may use is a whole value `${key}` naming a top-level key of config.yaml
(`seed: ${seed}`); it resolves to that key's value in config.yaml, as Hydra resolves it for a run that does not
override the key.
"""

from __future__ import annotations

import copy
import re
from functools import cache
from importlib import resources
from typing import Any

import yaml


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader reading numbers as Hydra (OmegaConf) does: YAML 1.2 floats, so 1.0e3 and 1e-6 are
    numbers, not strings."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?|[0-9][0-9_]*[eE][-+]?[0-9]+)$"),
    list("-+0123456789"),
)

CONF_PACKAGE = "retarget_lab.conf"  # the checkout's conf/, shipped inside the package (pyproject.toml)
TOP_LEVEL = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}")
NOT_OPTIONS = ("defaults", "hydra", "_target_")  # Hydra's own keys: not an experiment option


def top_defaults() -> dict[str, Any]:
    """config.yaml's options (seed, poses, objective, region, curves_format, overwrite, trial), without the
    defaults list and the hydra node."""
    return {k: v for k, v in _read("config.yaml").items() if k not in NOT_OPTIONS}


def default_option(group: str) -> str:
    """The option config.yaml's defaults list picks for `group` (model: rbfn, preprocess: paper, ...)."""
    for entry in _read("config.yaml")["defaults"]:
        if isinstance(entry, dict) and group in entry:
            return entry[group]
    raise KeyError(f"config.yaml has no default for the group {group!r}")


def group_defaults(group: str, option: str | None = None) -> dict[str, Any]:
    """conf/<group>/<option>.yaml (the group's default option when None) as plain data, `${key}` resolved
    against config.yaml. A missing file is a KeyError."""
    option = option or default_option(group)
    values = _read(f"{group}/{option}.yaml")
    top = _read("config.yaml")
    return {k: _resolve(v, top, f"{group}/{option}.yaml: {k}") for k, v in values.items() if k not in NOT_OPTIONS}


def group_target(group: str, option: str) -> str | None:
    """conf/<group>/<option>.yaml's `_target_` (the factory a data option calls), None when it has none."""
    return _read(f"{group}/{option}.yaml").get("_target_")


def group_options(group: str) -> list[str]:
    """The options of a config group (the names of its YAML files), sorted."""
    folder = resources.files(CONF_PACKAGE).joinpath(group)
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def _resolve(value: Any, top: dict, where: str) -> Any:
    if isinstance(value, dict):
        return {k: _resolve(v, top, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, list):
        return [_resolve(v, top, where) for v in value]
    if isinstance(value, str) and "${" in value:
        match = TOP_LEVEL.fullmatch(value)
        if match is None or match.group(1) not in top:
            raise ValueError(f"{where}: only a whole ${{key}} of a config.yaml key resolves here, got {value!r}")
        return copy.deepcopy(top[match.group(1)])
    return value


def _read(name: str) -> dict:
    return copy.deepcopy(_load(name))  # callers may change what they get


@cache
def _load(name: str) -> dict:
    return yaml.load(resources.files(CONF_PACKAGE).joinpath(name).read_text(), Loader=_Loader) or {}  # noqa: S506 - a safe loader
