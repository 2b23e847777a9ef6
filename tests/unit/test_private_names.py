"""Private code stays private: no module of src/ imports a `_` name from another of our modules, and only the
Retargeter writes its fitted parts (others call adopt_preprocessing / adopt_models). Read from the source."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = next(p for p in Path(__file__).resolve().parents if (p / "pyproject.toml").is_file()) / "src"  # any test folder
RETARGETER_STATE = {"models_", "transforms_", "stabiliser_", "marker_mean_", "marker_spread_"}


def _modules():
    for path in sorted(SRC.rglob("*.py")):
        yield path.relative_to(SRC).as_posix(), ast.parse(path.read_text())


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def test_no_module_imports_another_ones_private_names() -> None:
    found = []
    for path, tree in _modules():
        for node in ast.walk(tree):
            ours = isinstance(node, ast.ImportFrom) and (node.module or "").startswith(
                ("retarget_lab", "hydra_plugins")
            )
            if ours:
                found += [f"{path}:{node.lineno} {node.module}.{a.name}" for a in node.names if _private(a.name)]
    assert found == []
    assert any(path.endswith("experiments/sweep_jobs.py") for path, _ in _modules())  # the scan sees the code


def test_only_the_retargeter_writes_its_fitted_parts() -> None:
    found = []
    for path, tree in _modules():
        if path.endswith("pipeline/retargeter.py"):
            continue
        for node in ast.walk(tree):
            targets = node.targets if isinstance(node, ast.Assign) else []
            for target in targets:
                for t in target.elts if isinstance(target, ast.Tuple) else [target]:
                    if isinstance(t, ast.Attribute) and t.attr in RETARGETER_STATE:
                        found.append(f"{path}:{node.lineno} {ast.unparse(t)}")
    assert found == []
