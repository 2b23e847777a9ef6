"""The notebooks in notebooks/ run top to bottom through papermill in a real Jupyter kernel, on the user's data:
the rig session (`DATA=rig`) and a capture-session folder made with `retarget-lab-export-session` (seed 3, not
the embedded session's 0), in quick mode (tiny sweeps, few epochs).

Papermill injects the parameters after each notebook's `parameters` cell, as a user's `-p DATA ...` does. Each
run has its own temporary working directory, with RETARGET_LAB_ROOT set to this checkout (the Hydra app finds
sweeps/ through it). The kernel is the "python3" spec, which jupyter_client starts with the Python running the
tests (the project's virtualenv); the setup cell prints sys.executable, and the test checks it.
"""

from __future__ import annotations

import base64
import json
import sys
from pathlib import Path

import nbformat
import pytest
from helpers import ROOT, run_cli

NOTEBOOKS = ROOT / "notebooks"
PNG = b"\x89PNG\r\n\x1a\n"
# notebook -> how many cells must show a PNG (plots)
EXPECTED_IMAGES = {"rbfn_vs_ann.ipynb": 3, "preprocessing.ipynb": 2, "your_data.ipynb": 3}


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export") / "my_session"
    result = run_cli("retarget-lab-export-session", str(out), "--seed", "3")
    assert result.returncode == 0, result.stderr
    return out


def test_notebooks_have_parameters_and_no_outputs() -> None:
    """Every notebook: one `parameters` cell (papermill's tag) whose DATA and QUICK papermill reads (what
    `papermill --help-notebook` lists), and no committed outputs."""
    import papermill

    for path in sorted(NOTEBOOKS.glob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        tagged = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
        assert len(tagged) == 1, path.name
        assert {"DATA", "QUICK"} <= set(papermill.inspect_notebook(str(path))), path.name
        assert all(not c.get("outputs") and not c.get("execution_count") for c in nb.cells if c.cell_type == "code")
    assert {p.name for p in NOTEBOOKS.glob("*.ipynb")} == set(EXPECTED_IMAGES)


def _images(cell) -> list[bytes]:
    return [
        base64.b64decode(out["data"]["image/png"])
        for out in cell.get("outputs", [])
        if "image/png" in out.get("data", {})
    ]


def _text(cell) -> str:
    """What a cell printed and displayed, as text."""
    return "".join(out.get("text", "") + out.get("data", {}).get("text/plain", "") for out in cell.outputs)


@pytest.mark.slow
@pytest.mark.parametrize("data", ["rig", "folder"])
@pytest.mark.parametrize("name", sorted(EXPECTED_IMAGES))
def test_notebook_runs_on_your_data(
    name: str, data: str, folder: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import papermill

    monkeypatch.setenv("RETARGET_LAB_ROOT", str(ROOT))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    monkeypatch.delenv("RETARGET_LAB_QUICK", raising=False)  # the QUICK parameter must do it
    given = "rig" if data == "rig" else str(folder)
    out = tmp_path / name
    papermill.execute_notebook(
        str(NOTEBOOKS / name), str(out), parameters={"DATA": given, "QUICK": True}, kernel_name="python3",
        cwd=str(tmp_path), progress_bar=False, execution_timeout=300,
    )  # fmt: skip
    nb = nbformat.read(out, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert "injected-parameters" in code[1].metadata.get("tags", []), "papermill did not inject after `parameters`"
    assert not [o for c in code for o in c.outputs if o.get("output_type") == "error"]
    assert all(c.get("execution_count") for c in code), "a cell did not run"
    printed = _text(code[2]).strip().splitlines()
    assert Path(printed[-1]).resolve() == Path(sys.executable).resolve(), printed
    images = [img for c in code for img in _images(c)]
    assert len(images) >= EXPECTED_IMAGES[name], f"{name}: {len(images)} images"
    assert all(img.startswith(PNG) and len(img) > 2000 for img in images)
    session = _session(given)
    PRODUCED[name](code, tmp_path, session, given)


def _session(given: str):
    from retarget_lab.cli.notebook import open_data

    return open_data(given)[0]


def _table_rows(cell, models: tuple[str, ...], regions: list[str]) -> None:
    """An interval table (`interval_table`): a row per model and region, with lo and hi columns, no raw dict."""
    text = _text(cell)
    assert "lo" in text and "hi" in text and "{" not in text, text
    for model in models:
        for region in regions:
            assert any(line.split()[1:3] == [model, region] for line in text.splitlines()[1:]), (model, region, text)


def _rbfn_vs_ann(code: list, tmp_path: Path, session, given: str) -> None:
    """Its two sweeps ran on DATA (each job's config names it), in quick size, every trial complete; it drew
    the curves with intervals of both models for the session's regions."""
    from retarget_lab.cli.notebook import open_data, sweep_dirs
    from retarget_lab.reports import load_sweep

    here = tmp_path / "sweeps_nb" / sweep_dirs(open_data(given)[1])
    ann, rbf = load_sweep(here / "ann_epochs").trials, load_sweep(here / "rbf_kernels").trials
    assert len(ann) == 6 and set(ann["state"]) == {"COMPLETE"} and set(ann["config/model.epochs"]) == {10, 20}
    assert sorted(rbf["config/model.kernel"]) == ["linear", "multiquadric"] and set(rbf["state"]) == {"COMPLETE"}
    for job in (*ann["job_dir"], *rbf["job_dir"]):
        data = json.loads((Path(job) / "config.json").read_text())["data"]
        assert data.get("path") == (None if given == "rig" else given), data
    regions = list(session.regions)
    tables = [c for c in code if "interval_table" in c.source]
    for cell in tables:
        _table_rows(cell, ("ANN", "RBFN"), regions)
    assert len(tables) == 2


def _preprocessing(code: list, tmp_path: Path, session, given: str) -> None:
    """Its test-MSE table has a row per model and preprocessing variant."""
    from retarget_lab.cli.notebook import PREPROCESSING_VARIANTS

    table = _text(next(c for c in code if "pivot_table" in c.source and "mse" in c.source))
    assert "RBFN" in table and "ANN" in table
    assert all(variant in table for variant in PREPROCESSING_VARIANTS), table


def _your_data(code: list, tmp_path: Path, session, given: str) -> None:
    """It read the session (the folder itself, or the rig written as one) and says so with its own counts, shows
    both models' MSE with intervals per region, and retargeted the take with the most test frames from its file."""
    from retarget_lab.cli.notebook import test_take

    summary = (
        f"{session.name}: {len(session.takes)} takes, {len(session.marker_names)} markers, "
        f"{len(session.shape_names)} blendshapes, labelled frames per split:"
    )
    assert any(summary in _text(c) for c in code), [_text(c)[:200] for c in code]
    _table_rows(next(c for c in code if "interval_table" in c.source), ("ANN", "RBFN"), list(session.regions))
    take = test_take(session)
    retargeted = [c for c in code if _text(c).startswith(f"{take}: ")]
    assert retargeted and _text(retargeted[0]).startswith(
        f"{take}: {len(session.takes[take])} frames at {session.rate:g} Hz"
    ), [_text(c) for c in code]


PRODUCED = {"rbfn_vs_ann.ipynb": _rbfn_vs_ann, "preprocessing.ipynb": _preprocessing, "your_data.ipynb": _your_data}
