"""`retarget-lab`: the Hydra app. One run = one experiment; `-m` sweeps.

Thin on purpose: compose the config, build the session, call `run_experiment`, save what it returns. All the
work happens in plain functions that a notebook can call without Hydra.
"""

from __future__ import annotations

import ast
import importlib.util
import inspect
import logging
import os
import sys
from importlib import metadata, resources
from pathlib import Path

import hydra
import yaml
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from hydra.utils import get_method
from omegaconf import DictConfig, OmegaConf

from hydra_plugins.retarget_lab_sweeper.cli import check_overrides
from retarget_lab import __version__
from retarget_lab.errors import EXIT_USAGE, RetargetError, exit_on_error
from retarget_lab.results import check_curves_format, save_result, unwritable_dir, write_json
from retarget_lab.session import CaptureSession

log = logging.getLogger("retarget_lab")
# The configs ship inside the package (pyproject.toml maps the checkout's conf/ to retarget_lab.conf and its
# sweeps/ to retarget_lab.conf.sweeps), so a wheel and an editable install find them the same way.
CONF_PACKAGE = "retarget_lab.conf"
CONF_DIR = str(resources.files(CONF_PACKAGE))  # the config folder itself (initialize_config_dir, --help)


def sweeps_root() -> Path:
    """The folder that holds the shipped sweeps/ group: the checkout in an editable install (where sweeps/ is a
    top-level folder beside conf/), retarget_lab/conf in a wheel (where it already is a group of the configs)."""
    return Path(str(resources.files(f"{CONF_PACKAGE}.sweeps"))).parent


def load_data(data: DictConfig) -> CaptureSession:
    """Call the `data._target_` factory with the other `data.*` keys (not `hydra.utils.instantiate`, which would
    wrap our one-line errors in its own exception)."""
    spec = OmegaConf.to_container(data, resolve=True)
    target = spec.pop("_target_")
    try:
        factory = get_method(target)
    except Exception:
        raise RetargetError("data._target_", f"cannot import {target!r}") from None
    try:
        inspect.signature(factory).bind(**spec)
    except TypeError as err:
        raise RetargetError("data", f"{target}: {err}") from None
    return factory(**spec)


def experiment(cfg: DictConfig) -> float | dict:
    """The job: returns the objective (overall MSE of `cfg.objective`) for the sweeper, or, for a population
    job (`trial.batch` set by `hydra.sweeper.population=true`), every trial's outcome."""
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    check_curves_format(cfg.get("curves_format", "parquet"))  # before training, not after
    # population_task is imported here, not at the top: torch and scikit-learn take ~3 s to import, and a run
    # that stops at its data (a bad file, a missing folder) should say so at once.
    if cfg.trial.get("batch") is not None:
        from retarget_lab.population_task import run_batch

        return run_batch(cfg, out_dir, load_data=lambda data: load_data(OmegaConf.create(data)), save=save_run)
    session = load_data(cfg.data)
    from retarget_lab.population_task import run_trial

    return run_trial(OmegaConf.to_container(cfg, resolve=True), session, out_dir, save_run)


def save_run(result, config: dict, out_dir: Path, session: CaptureSession) -> dict:
    """Write a run's files (config.json, model/, then save_result's, metrics.json last); its trial attrs."""
    from retarget_lab.model_io import save_retargeter
    from retarget_lab.provenance import provenance

    result.metrics["provenance"] = provenance(session)  # code, environment and data behind the numbers
    write_json(out_dir / "config.json", config)
    save_retargeter(
        result.retargeter,
        out_dir / "model",
        meta={"units": session.units, "rate": session.rate, "session": session.name},
    )
    save_result(result, out_dir, config.get("curves_format", "parquet"))  # last: metrics.json marks the run complete
    log.info("%s", summary(result.metrics, session))
    log.info("outputs: %s", out_dir)
    return trial_attrs(result.metrics)


def trial_attrs(metrics: dict) -> dict:
    """The flat metrics a sweep stores with each trial: mse/<split>/<region>, baseline and PCA counts."""
    attrs = {f"mse/{split}/{region}": v for split, table in metrics["mse"].items() for region, v in table.items()}
    attrs |= {f"baseline_mse/{s}/{r}": v for s, t in metrics["baseline_mse"].items() for r, v in t.items()}
    attrs |= {f"pca_components/{r}": n for r, n in metrics["pca_components"].items()}
    attrs["fit_seconds"] = metrics["fit_seconds"]
    return attrs


@hydra.main(version_base="1.3", config_path=f"pkg://{CONF_PACKAGE}", config_name="config")
def _hydra_entry(cfg: DictConfig) -> float:
    try:
        return experiment(cfg)
    except RetargetError as err:
        if HydraConfig.get().mode == RunMode.MULTIRUN:
            raise  # the sweeper records it as the trial's failure reason and goes on
        print(f"error: {err}", file=sys.stderr)
        sys.exit(EXIT_USAGE)


@exit_on_error
def main() -> None:
    # --version and --help are ours (Hydra's would print Hydra's version and "app is powered by Hydra"); Hydra's
    # own help stays at --hydra-help
    if "--version" in sys.argv[1:]:
        print(f"retarget-lab {__version__}")
        return
    if {"--help", "-h"} & set(sys.argv[1:]):
        print(help_text(sys.argv[1:]))
        return
    check_overrides(sys.argv[1:])  # a malformed sweep expression: one line and exit 2, before Hydra starts
    check_run_dir(sys.argv[1:])
    # conf/config.yaml adds ${oc.env:RETARGET_LAB_ROOT} to the search path: default it to the shipped sweeps' root
    # so that `retarget-lab -m +sweeps=...` works from any working directory, in any install.
    os.environ.setdefault("RETARGET_LAB_ROOT", str(sweeps_root()))
    _hydra_entry()


def help_text(argv: list[str]) -> str:
    """`retarget-lab --help`: what to run, the config groups, the sweep files (with their first comment line)
    and the project's other commands."""
    defaults = {k: v for d in yaml.safe_load(Path(CONF_DIR, "config.yaml").read_text())["defaults"]
                if isinstance(d, dict) for k, v in d.items()}  # fmt: skip
    lines = [
        f"retarget-lab {__version__}: one experiment per run (mocap markers -> blendshape weights), a Hydra app.",
        "",
        "  retarget-lab [GROUP=OPTION ...] [KEY=VALUE ...]    one experiment, e.g. model=ann data=rig",
        "  retarget-lab -m +sweeps=NAME [OVERRIDES ...]        one of the sweeps below (resumes when re-run)",
        "  retarget-lab --cfg job [OVERRIDES ...]              print the composed config instead of running",
        "  retarget-lab --version | --hydra-help               retarget_lab's version | Hydra's own options",
        "",
        "Config groups (GROUP=OPTION; * is the default):",
    ]
    for group, options in config_groups():
        marked = [f"{o}*" if defaults.get(group) == o else o for o in options]
        lines.append(f"  {group}: {', '.join(marked)}")
    lines += ["", "Sweeps (+sweeps=NAME; add your own in DIR/sweeps/ with --config-dir DIR):"]
    sweeps = sweep_files(argv)
    width = max((len(n) for n in sweeps), default=0)
    lines += [f"  {name:<{width}}  {doc}" for name, doc in sweeps.items()]
    lines += ["", "Other commands (each has --help):"]
    lines += [f"  {doc}" for doc in other_commands()]
    return "\n".join(lines)


def config_groups() -> list[tuple[str, list[str]]]:
    """(group, options) of the shipped configs, sweeps aside."""
    root = Path(CONF_DIR)
    groups = {}
    for path in sorted(root.rglob("*.yaml")):
        group = path.parent.relative_to(root).as_posix()
        if group != "." and group.split("/")[0] != "sweeps":
            groups.setdefault(group, []).append(path.stem)
    return list(groups.items())


def sweep_files(argv: list[str]) -> dict[str, str]:
    """NAME -> first comment line of every sweep file Hydra would find: the shipped ones, $RETARGET_LAB_ROOT's and
    those of a --config-dir / -cd given in `argv`."""
    roots = [Path(CONF_DIR), sweeps_root(), Path(os.environ.get("RETARGET_LAB_ROOT") or sweeps_root())]
    roots += [Path(argv[i + 1]) for i, a in enumerate(argv[:-1]) if a in ("--config-dir", "-cd")]
    found: dict[str, str] = {}
    for root in roots:
        for path in sorted((root / "sweeps").rglob("*.yaml")):
            name = path.relative_to(root / "sweeps").with_suffix("").as_posix()
            comments = [line[1:].strip() for line in path.read_text().splitlines() if line.startswith("#")]
            found.setdefault(name, next((c for c in comments if not c.startswith("@package")), ""))
    return found


def other_commands() -> list[str]:
    """The first docstring line of each of the project's other console scripts (read, not imported)."""
    docs = []
    for entry in sorted(metadata.entry_points(group="console_scripts"), key=lambda e: e.name):
        if entry.dist is None or entry.dist.name != "retarget-lab" or entry.name == "retarget-lab":
            continue
        spec = importlib.util.find_spec(entry.module)
        source = Path(spec.origin).read_text() if spec and spec.origin else ""
        doc = ast.get_docstring(ast.parse(source)) or entry.name
        docs.append(doc.splitlines()[0].replace("`", ""))
    return docs


def check_run_dir(argv: list[str]) -> None:
    """A `hydra.run.dir=` that cannot be created (below a regular file, in a read-only folder) as one line and exit
    status 2: Hydra creates the folder before the app runs and reports a failure as a traceback."""
    if "-m" in argv or "--multirun" in argv:
        return  # the sweeper checks hydra.sweep.dir
    for arg in argv:
        key, _, value = arg.partition("=")
        if key.lstrip("+") != "hydra.run.dir" or not value:
            continue
        path = Path(value.split("${", 1)[0] or ".").expanduser().absolute()
        problem = unwritable_dir(path)
        if problem:
            raise RetargetError("hydra.run.dir", f"cannot create {value}: {problem}")


def summary(metrics: dict, session: CaptureSession) -> str:
    """A table a reader can check at a glance: the model's MSE beside the mean predictor's."""
    splits = [s for s in ("train", "val", "test") if s in metrics["mse"]]
    regions = [*metrics["regions"], "overall"] if len(metrics["regions"]) > 1 else metrics["regions"]
    head = (
        f"{'region':<10}"
        + "".join(f"{s:>11}" for s in splits)
        + "".join(f"{'mean ' + s:>13}" for s in splits if s != "train")
    )
    lines = [
        f"{metrics['model']} on {session.name!r}: "
        + ", ".join(f"{metrics['n_frames'][s]} {s}" for s in splits)
        + " frames (MSE in weight units)",
        head,
    ]
    for r in regions:
        key = r if r in metrics["mse"][splits[0]] else "overall"
        lines.append(
            f"{r:<10}"
            + "".join(f"{metrics['mse'][s][key]:>11.5f}" for s in splits)
            + "".join(f"{metrics['baseline_mse'][s][key]:>13.5f}" for s in splits if s != "train")
        )
    if "shape" in metrics:
        eps = ", ".join(f"{r} {v['epsilon']:.3g}" for r, v in metrics["shape"].items() if v["epsilon"] is not None)
        if eps:
            on = next(iter(metrics["shape"].values()))["selected_on"]
            lines.append(f"shape parameter (selected on {on}{', optimistic' if on == 'test' else ''}): {eps}")
    if "ann" in metrics:
        lines.append("hidden layers: " + ", ".join(f"{r} {v['hidden_layers']}" for r, v in metrics["ann"].items()))
    lines.append("PCA components: " + ", ".join(f"{r} {n}" for r, n in metrics["pca_components"].items()))
    lines.append(f"objective ({metrics['objective_split']} MSE): {metrics['objective']:.5f}")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
