"""Model integrity (issue 25): the content hash written at save and checked at load, models saved before it, and
arrays bounded by the layout and the archive before anything is decompressed. The corpus (cases.yaml, model-*)
holds the one-line cases; these are the ones that need more than one recipe or a capped process."""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from helpers import as_saved_before_hashes, run_cli
from test_bounded_inputs import capped_load

from retarget_lab.errors import RetargetError
from retarget_lab.io.model_files import ARRAYS, MODEL_JSON, load_retargeter, save_retargeter
from retarget_lab.io.model_integrity import HASH_KEY, manifest_sha256


@pytest.fixture(scope="module")
def saved(tmp_path_factory, embedded_session) -> Path:
    from retarget_lab.experiments.run import run_experiment

    rt = run_experiment(embedded_session, model={"name": "rbfn", "shape_search": False}).retargeter
    return save_retargeter(rt, tmp_path_factory.mktemp("integrity") / "model")


def copy(saved: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(saved, tmp_path / "model"))


def edit(folder: Path, change) -> None:
    manifest = json.loads((folder / MODEL_JSON).read_text())
    change(manifest)
    (folder / MODEL_JSON).write_text(json.dumps(manifest))


def test_the_hash_covers_the_content_not_the_formatting(saved, tmp_path, capsys) -> None:
    folder = copy(saved, tmp_path)
    manifest = json.loads((folder / MODEL_JSON).read_text())
    assert manifest[HASH_KEY] == manifest_sha256(manifest)
    assert all(len(spec["sha256"]) == 64 for spec in manifest["arrays"].values())
    (folder / MODEL_JSON).write_text(json.dumps(manifest, indent=4, sort_keys=True))  # reformatted, same content
    load_retargeter(folder)
    assert capsys.readouterr().err == ""  # a current model loads without a word


@pytest.mark.parametrize(
    "change",
    [
        lambda m: m["meta"].update(units="cm"),  # provenance the retarget command acts on
        lambda m: m["meta"].update(rate=float("nan")),  # a NaN literal (json reads it), which save never writes
        lambda m: m["transforms"]["upper"][0]["state"].update(n_features_in_=42.0),
        lambda m: m["preprocess"].update(refine_iterations=m["preprocess"]["refine_iterations"] + 1),
    ],
)
def test_an_edit_that_passes_every_other_check_is_refused_by_the_hash(saved, tmp_path, change) -> None:
    folder = copy(saved, tmp_path)
    edit(folder, change)
    with pytest.raises(RetargetError) as err:
        load_retargeter(folder)
    expected = f"{HASH_KEY} does not match its content: model.json was edited or damaged after it was saved"
    assert str(err.value) == f"{folder / MODEL_JSON}: {expected}"


@pytest.mark.parametrize(
    "name, change",
    [
        ("models/upper/coef_", lambda a: a * 1.001),
        ("transforms/lower/pca/components_", lambda a: a[::-1].copy()),  # the same values, reordered
        ("plausibility/marker_spread_", lambda a: a * 3),
    ],
)
def test_arrays_changed_with_their_declaration_are_refused(saved, tmp_path, name, change) -> None:
    folder = copy(saved, tmp_path)
    with np.load(folder / ARRAYS) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays[name] = change(arrays[name])
    np.savez(folder / ARRAYS, **arrays)
    with pytest.raises(RetargetError) as err:
        load_retargeter(folder)
    assert str(err.value) == (
        f"{folder / ARRAYS}: array {name!r} does not match its sha256 in model.json: changed or damaged after saving"
    )


def test_a_model_saved_before_hashes_loads_with_one_line(saved, tmp_path) -> None:
    """Through the command: one warning line on stderr saying its integrity cannot be checked, then the take."""
    folder = copy(saved, tmp_path)
    edit(folder, as_saved_before_hashes)
    from retarget_lab.data.embedded import make_session
    from retarget_lab.io import write_trc

    session = make_session(seed=0)
    take = tmp_path / "neutral.trc"
    write_trc(take, list(session.marker_names), session.takes["neutral"][:40], session.rate, units="mm")
    proc = run_cli("retarget-lab-retarget", str(folder), str(take), "--out", str(tmp_path / "w.csv"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stderr.splitlines() == [
        f"warning: {folder / MODEL_JSON}: saved without a content hash: its integrity cannot be checked "
        "(save it again to add one)"
    ]


@pytest.mark.parametrize("shape", [(8192, 8192), (4096, 2, 8192)])
def test_a_used_member_that_inflates_is_refused_before_decompressing(saved, tmp_path, shape) -> None:
    """A member every check of the layout allows (each dimension within the pose bound), declared and used, but
    deflated from zeros: 512 MiB from a few hundred KB. Refused from the zip's listing, under a 0.5 GiB cap."""
    folder = copy(saved, tmp_path)
    name = "models/upper/big_"
    size = int(np.prod(shape)) * 8
    with zipfile.ZipFile(folder / ARRAYS, "a", compression=zipfile.ZIP_DEFLATED) as z:
        with z.open(f"{name}.npy", "w", force_zip64=True) as f:
            np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False, "shape": shape})
            block = bytes(1 << 24)
            for _ in range(size // len(block)):
                f.write(block)
    assert (folder / ARRAYS).stat().st_size < 4 << 20

    def declare(m: dict) -> None:
        m["arrays"][name] = {"shape": list(shape), "dtype": "<f8"}
        m["models"]["upper"]["state"]["big_"] = {"array": name}

    edit(folder, declare)
    message = capped_load(f"load_retargeter({str(folder)!r})", memory_gb=0.5, seconds=30)
    assert message.startswith(f"{folder / ARRAYS}: array {name!r} inflates from ")
    assert message.endswith(f" to {size + 128} bytes: not a saved model's array (refused before decompressing)")


@pytest.mark.parametrize(
    "name, shape",
    [
        ("transforms/upper/standardise/mean_", [43]),  # the region's input width is 42 (14 markers)
        ("plausibility/marker_spread_", [60]),  # one per marker (59)
        ("meta/extra", [1000]),
    ],
)
def test_a_dimension_beyond_what_the_layout_implies_is_refused(saved, tmp_path, name, shape) -> None:
    folder = copy(saved, tmp_path)

    def declare(m: dict) -> None:
        m["arrays"].setdefault(name, {"dtype": "<f8"})["shape"] = shape
        if name.startswith("meta/"):
            m["meta"]["extra"] = {"array": name}

    edit(folder, declare)
    with pytest.raises(RetargetError) as err:
        load_retargeter(folder)
    assert str(err.value).startswith(f"{folder / MODEL_JSON}: array {name!r}: shape {shape} has a dimension larger")
