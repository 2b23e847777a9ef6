"""Issue 30, item 2: the import graph has no arrow back up the layers and no circle. The layers are the package
tree of docs/architecture.md, listed from the maths up; every module's imports (each `import` and `from ...
import`, inside functions too) are parsed with `ast`."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src"
PLUGIN = "hydra_plugins.retarget_lab_sweeper"


def layers() -> list[str]:
    """The tree's entries under src/retarget_lab/ (`errors`, ..., `cli`), then the sweeper plugin."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    tree = text[text.index("## The package tree") :]
    tree = tree[tree.index("```text") : tree.index("```\n", tree.index("```text") + 7)]
    names = re.findall(r"^  ([a-z_]+)(?:\.py|/)\s", tree, flags=re.M)
    return [f"retarget_lab.{n}" for n in names] + [PLUGIN]


def modules() -> dict[str, Path]:
    """Every module of the package and the plugin by dotted name (a package by its `__init__`)."""
    found = {}
    for path in sorted(SRC.rglob("*.py")):
        parts = path.with_suffix("").relative_to(SRC).parts
        found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return {m: p for m, p in found.items() if m.startswith(("retarget_lab", PLUGIN))}


def imports(path: Path, known: dict[str, Path]) -> set[str]:
    """The project modules `path` imports (`from a.b import c` counts a.b, and a.b.c when c is a module)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in out if m in known}


def layer_of(module: str, order: list[str]) -> int | None:
    """The index of the layer holding `module`; None for the package's front, `retarget_lab/__init__.py`."""
    for i, name in enumerate(order):
        if module == name or module.startswith(name + "."):
            return i
    return None if module == "retarget_lab" else -1


def graph() -> dict[str, set[str]]:
    known = modules()
    return {m: imports(p, known) - {m} for m, p in known.items()}


def test_every_module_sits_in_a_layer() -> None:
    order = layers()
    assert order[:3] == ["retarget_lab.errors", "retarget_lab.defaults", "retarget_lab.checks"]
    assert [m for m in modules() if layer_of(m, order) == -1] == []


def test_no_import_runs_up_the_layers() -> None:
    order = layers()
    upward = [
        f"{m} -> {t}"
        for m, targets in graph().items()
        for t in sorted(targets)
        if None not in (layer_of(m, order), layer_of(t, order)) and layer_of(t, order) > layer_of(m, order)
    ]
    assert upward == []


def test_no_circle_of_imports() -> None:
    edges, state, path, circles = graph(), {}, [], []

    def visit(m: str) -> None:
        state[m] = "open"
        path.append(m)
        for t in sorted(edges[m]):
            if state.get(t) == "open":
                circles.append(" -> ".join([*path[path.index(t) :], t]))
            elif t not in state:
                visit(t)
        path.pop()
        state[m] = "done"

    for m in sorted(edges):
        if m not in state:
            visit(m)
    assert circles == []


def test_the_checks_find_an_arrow_and_a_circle(tmp_path: Path) -> None:
    """The helpers see an upward import and a lazy one inside a function (so the tests above can fail)."""
    order = layers()
    assert layer_of("retarget_lab.pipeline.session", order) < layer_of("retarget_lab.data.embedded", order)
    assert layer_of("retarget_lab", order) is None and layer_of(PLUGIN + "._sweep", order) == len(order) - 1
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from retarget_lab.cli import app\n    import retarget_lab.io.safefile\n")
    assert imports(module, modules()) == {"retarget_lab.cli", "retarget_lab.cli.app", "retarget_lab.io.safefile"}
