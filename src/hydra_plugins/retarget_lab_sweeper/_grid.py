"""Search grids built from the session a sweep runs on: the OmegaConf resolvers a sweep file names.

- `${ann_grid:}` -> the (region, topology) pairs of the paper's ANN search for the job config's own data
  (`data`, `poses`, `preprocess`): each region's Huang topology shrunk in steps of 5
  (`retarget_lab.experiments.search.ann_search_grid`), as a list, which the sweeper reads as a choice().
  `${ann_grid:upper}`: one region's topologies only (a list of hidden-layer lists).
- `${ann_grid_trials:4}` -> 4 x the number of networks: `n_trials` / `n_jobs` of a grid that crosses the networks
  with a 4-point param (sweeps/ann_search.yaml's PCA variances).

Hydra resolves `hydra.sweeper` when it instantiates the sweeper, i.e. once at sweep start; the grid is computed
once per process (cached on the data, poses and preprocess options), and the sweeper's `setup` says it on stderr
(`say_grids`), before its own first line: how many networks, per region, from which session. The library
function does the work; this module only reads the config (the core stays Hydra-free).
"""

from __future__ import annotations

import json
import sys
from typing import Any

from omegaconf import DictConfig, OmegaConf

from retarget_lab.errors import RetargetError

_GRIDS: dict[str, tuple[str, list[dict]]] = {}  # the job config's data/poses/preprocess (JSON) -> line, pairs
_SAID: set[str] = set()  # the grids whose line was printed


def register() -> None:
    """Make the resolvers known to OmegaConf (called when Hydra's plugin scan imports sweeper.py)."""
    OmegaConf.register_new_resolver("ann_grid", ann_grid, replace=True)
    OmegaConf.register_new_resolver("ann_grid_trials", ann_grid_trials, replace=True)


def ann_grid(region: str | None = None, *, _root_: DictConfig) -> list:
    pairs = session_grid(_root_)
    if region is None:
        return pairs
    hidden = [p["hidden"] for p in pairs if p["region"] == region]
    if not hidden:
        regions = ", ".join(dict.fromkeys(p["region"] for p in pairs))
        raise RetargetError("hydra.sweeper.params", f"${{ann_grid:{region}}}: no region {region!r} (has {regions})")
    return hidden


def ann_grid_trials(times: Any = 1, *, _root_: DictConfig) -> int:
    if isinstance(times, bool) or not isinstance(times, int) or times < 1:
        raise RetargetError("hydra.sweeper", f"${{ann_grid_trials:{times}}}: the factor must be a whole number >= 1")
    return times * len(session_grid(_root_))


def session_grid(root: DictConfig) -> list[dict]:
    """The ANN search's pairs for the session `root.data` describes, with the job's poses and preprocess."""
    if not isinstance(root.get("data"), DictConfig):
        raise RetargetError("hydra.sweeper.params", "${ann_grid:} needs the job config's `data` block")
    options = {k: OmegaConf.to_container(root[k], resolve=True) if k in root else None for k in GRID_KEYS}
    key = json.dumps(options, sort_keys=True, default=str)
    if key not in _GRIDS:
        _GRIDS[key] = _build(options)
    return _GRIDS[key][1]


def say_grids(config: DictConfig) -> None:
    """The line of each grid built so far, once, judged against the sweep's composed config (Hydra also reads
    the values while it composes, e.g. to apply `~hydra.sweeper.params.network`, before the overrides are in)."""
    for key, (line, _) in _GRIDS.items():
        if key not in _SAID:
            _SAID.add(key)
            print(line + _replaced(config), file=sys.stderr, flush=True)


GRID_KEYS = ("data", "poses", "preprocess")  # what decides the regions and their training rows


def _replaced(root: DictConfig) -> str:
    """What the first line adds when the grid is not what the sweep searches: a command-line sweep override in
    its place, or no param that reads it (`~hydra.sweeper.params.network`)."""
    params = OmegaConf.select(root, "hydra.sweeper.params", default=None, throw_on_resolution_failure=False)
    task = OmegaConf.select(root, "hydra.overrides.task", default=None, throw_on_resolution_failure=False) or []
    raw = OmegaConf.to_container(params, resolve=False) if isinstance(params, DictConfig) else {}
    ours = {str(k) for k, v in raw.items() if isinstance(v, str) and "${ann_grid:" in v}
    if not ours:
        return " (no hydra.sweeper.params entry reads it)"
    given = [k for k in (str(o).split("=", 1)[0].lstrip("+~") for o in task) if k in ours]
    return f" (the command line's {given[0]}= replaces it)" if given else ""


def _build(options: dict[str, Any]) -> tuple[str, list[dict]]:
    """(the sweep's line about the grid, the pairs)."""
    # Imported here: the app and the search pull in torch and scikit-learn, and the plugin scan runs at every start.
    from retarget_lab.cli.app import load_data
    from retarget_lab.data.poses import select_poses
    from retarget_lab.experiments.search import ann_search_grid, describe_grid

    session = select_poses(load_data(OmegaConf.create(options["data"])), **(options["poses"] or {}))
    pairs = ann_search_grid(session, options["preprocess"])
    return f"grid: {len(pairs)} networks from {_which(options['data'])}: {describe_grid(pairs)}", pairs


def _which(data: dict[str, Any]) -> str:
    """'the rig session', 'session folder /x (data=session)': the data option whose factory `data` calls."""
    from retarget_lab.defaults import group_options, group_target

    target = data.get("_target_")
    choice = next((o for o in group_options("data") if group_target("data", o) == target), target)
    if data.get("path") is not None:
        return f"session folder {data['path']} (data={choice})"
    return f"the {choice} session"
