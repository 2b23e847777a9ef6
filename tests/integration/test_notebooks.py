"""The notebooks in notebooks/ run top to bottom in a real Jupyter kernel (nbclient), in quick mode.

Each runs in a temporary working directory with RETARGET_LAB_QUICK=1 (small sweeps, few epochs) and
RETARGET_LAB_ROOT set to this checkout (the Hydra app finds sweeps/ through it). The kernel is the "python3" spec,
which jupyter_client starts with the Python running the tests (the project's virtualenv); the first cell prints
sys.executable, and the test checks it.
"""

from __future__ import annotations

import base64
import os
import sys
from pathlib import Path

import nbformat
import pytest
from helpers import ROOT
from nbclient import NotebookClient

NOTEBOOKS = ROOT / "notebooks"
PNG = b"\x89PNG\r\n\x1a\n"
# notebook -> how many cells must show a PNG (plots)
EXPECTED_IMAGES = {"rbfn_vs_ann.ipynb": 3, "preprocessing.ipynb": 2, "your_data.ipynb": 2}


def _images(cell) -> list[bytes]:
    return [
        base64.b64decode(out["data"]["image/png"])
        for out in cell.get("outputs", [])
        if "image/png" in out.get("data", {})
    ]


@pytest.mark.parametrize("name", sorted(EXPECTED_IMAGES))
def test_notebook_runs(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = NOTEBOOKS / name
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code"), f"{name} is committed with outputs"
    monkeypatch.setenv("RETARGET_LAB_QUICK", "1")
    monkeypatch.setenv("RETARGET_LAB_ROOT", str(ROOT))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    monkeypatch.delenv("RETARGET_LAB_SESSION", raising=False)
    monkeypatch.delenv("RETARGET_LAB_SWEEPS", raising=False)
    client = NotebookClient(
        nb, kernel_name="python3", timeout=300, resources={"metadata": {"path": str(tmp_path)}}, allow_errors=False
    )
    client.execute(cwd=str(tmp_path))

    code = [c for c in nb.cells if c.cell_type == "code"]
    errors = [o for c in code for o in c.outputs if o.get("output_type") == "error"]
    assert not errors, errors
    first = "".join(o.get("text", "") for o in code[0].outputs if o.get("output_type") == "stream")
    assert Path(first.strip().splitlines()[-1]).resolve() == Path(sys.executable).resolve(), first
    images = [img for c in code for img in _images(c)]
    assert len(images) >= EXPECTED_IMAGES[name], f"{name}: {len(images)} images"
    assert all(img.startswith(PNG) and len(img) > 2000 for img in images)
    assert all(c.get("execution_count") for c in code), "a cell did not run"
    if name == "rbfn_vs_ann.ipynb":
        assert (tmp_path / "sweeps_nb").is_dir() and any((tmp_path / "sweeps_nb").glob("*/optuna.db"))
    assert os.environ["RETARGET_LAB_QUICK"] == "1"
