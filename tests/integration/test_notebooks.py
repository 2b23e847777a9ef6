"""The notebooks in notebooks/ run top to bottom in a real Jupyter kernel (nbclient), in quick mode.

Each runs in a temporary working directory with RETARGET_LAB_QUICK=1 (small sweeps, few epochs) and
RETARGET_LAB_ROOT set to this checkout (the Hydra app finds sweeps/ through it). The kernel is the "python3" spec,
which jupyter_client starts with the Python running the tests (the project's virtualenv); the first cell prints
sys.executable, and the test checks it.
"""

from __future__ import annotations

import base64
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


@pytest.mark.slow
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
    PRODUCED[name](code, tmp_path)


def _text(cell) -> str:
    """What a cell printed and displayed, as text."""
    return "".join(out.get("text", "") + out.get("data", {}).get("text/plain", "") for out in cell.outputs)


def _rbfn_vs_ann(code: list, tmp_path: Path) -> None:
    """The two sweeps it ran are in its folder, in their quick size (RETARGET_LAB_QUICK reached the kernel):
    3 ANN trials of 200 epochs, one RBFN trial per quick kernel, every trial complete."""
    from retarget_lab.reports import load_sweep

    ann = load_sweep(tmp_path / "sweeps_nb" / "ann_epochs_200").trials
    rbf = load_sweep(tmp_path / "sweeps_nb" / "rbf_kernels_3").trials
    assert len(ann) == 3 and set(ann["state"]) == {"COMPLETE"} and set(ann["config/model.epochs"]) == {200}
    assert set(rbf["state"]) == {"COMPLETE"}
    assert sorted(rbf["config/model.kernel"]) == ["gaussian", "linear", "multiquadric"]
    assert "'RBFN'" in _text(code[-2]) and "'ANN'" in _text(code[-2])  # the two models' test MSEs


def _preprocessing(code: list, tmp_path: Path) -> None:
    """Its test-MSE table has a row per model and preprocessing variant."""
    from retarget_lab.cli.notebook import PREPROCESSING_VARIANTS

    table = _text(code[2])
    assert "RBFN" in table and "ANN" in table
    assert all(variant in table for variant in PREPROCESSING_VARIANTS), table


def _your_data(code: list, tmp_path: Path) -> None:
    """It saved the embedded session as a folder, loaded it back and says so with the session's own counts, and
    retargeted the take with the most test frames, frame by frame."""
    from retarget_lab.cli.notebook import test_take
    from retarget_lab.data.embedded import make_session

    session = make_session(seed=0)
    summary = (
        f"{session.name}: {len(session.takes)} takes, {len(session.marker_names)} markers, "
        f"{len(session.shape_names)} blendshapes, labelled frames per split:"
    )
    assert _text(code[1]).startswith(summary), _text(code[1])
    take = test_take(session)
    retargeted = [c for c in code if _text(c).startswith(f"{take}: ")]
    assert retargeted and _text(retargeted[0]).startswith(
        f"{take}: {len(session.takes[take])} frames at {session.rate:g} Hz"
    ), [_text(c) for c in code]


PRODUCED = {"rbfn_vs_ann.ipynb": _rbfn_vs_ann, "preprocessing.ipynb": _preprocessing, "your_data.ipynb": _your_data}
