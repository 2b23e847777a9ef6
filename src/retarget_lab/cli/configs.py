"""Where the Hydra configs live and what they offer: the `retarget-lab --help` text. No Hydra import.

The configs ship inside the package: pyproject.toml maps the checkout's top-level conf/ to the data package
retarget_lab.conf and its sweeps/ to retarget_lab.conf.sweeps, so a wheel and an editable install find them the
same way (Hydra reads them as pkg://retarget_lab.conf).
"""

from __future__ import annotations

import ast
import importlib.util
import os
from importlib import metadata, resources
from pathlib import Path

import yaml

from retarget_lab import __version__
from retarget_lab.errors import RetargetError
from retarget_lab.io.safefile import read_text

CONF_PACKAGE = "retarget_lab.conf"
CONF_DIR = str(resources.files(CONF_PACKAGE))  # the config folder itself (initialize_config_dir, --help)


def sweeps_root() -> Path:
    """The folder that holds the shipped sweeps/ group: the checkout in an editable install (where sweeps/ is a
    top-level folder beside conf/), retarget_lab/conf in a wheel (where it already is a group of the configs)."""
    return Path(str(resources.files(f"{CONF_PACKAGE}.sweeps"))).parent


def help_text(argv: list[str]) -> str:
    """`retarget-lab --help`: what to run, the config groups, the sweep files (with their first comment line)
    and the project's other commands."""
    defaults = {
        k: v
        for d in yaml.safe_load(Path(CONF_DIR, "config.yaml").read_text())["defaults"]
        if isinstance(d, dict)
        for k, v in d.items()
    }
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
            try:  # a user's --config-dir may hold anything: a FIFO would hang --help (io/safefile.py)
                text = read_text(path, limit=16 << 20)
            except (RetargetError, UnicodeDecodeError):
                text = ""  # listed without its comment
            comments = [line[1:].strip() for line in text.splitlines() if line.startswith("#")]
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
