"""The model loader validates values, not only class names: names of kernels and activations, array shapes
against the manifest, scale ranges, unique names, real dtypes. Each bad model is one line naming model.json
(before, these gave tracebacks, or garbage weights with exit 0)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from retarget_lab.errors import RetargetError
from retarget_lab.experiments.run import run_experiment
from retarget_lab.io.model_files import ARRAYS, MODEL_JSON, load_retargeter, save_retargeter


@pytest.fixture(scope="module")
def models(embedded_session, tmp_path_factory):
    root = tmp_path_factory.mktemp("models")
    rbfn = run_experiment(embedded_session, model={"name": "rbfn", "shape_search": False}).retargeter
    ann = run_experiment(embedded_session, model={"name": "ann", "hidden": [4], "epochs": 3}).retargeter
    return {"rbfn": save_retargeter(rbfn, root / "rbfn"), "ann": save_retargeter(ann, root / "ann")}


def tampered(models, tmp_path, kind: str, change, name: str = "m") -> str:
    import shutil

    folder = shutil.copytree(models[kind], tmp_path / name)
    manifest = json.loads((folder / MODEL_JSON).read_text())
    change(manifest, folder)
    (folder / MODEL_JSON).write_text(json.dumps(manifest))
    with pytest.raises(RetargetError) as err:
        load_retargeter(folder)
    message = str(err.value)
    prefix = f"{folder / MODEL_JSON}: invalid model: "
    assert "\n" not in message and message.startswith(prefix), message
    return message[len(prefix) :]


def _set_array(folder, name, value) -> None:
    with np.load(folder / ARRAYS) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays[name] = value
    np.savez(folder / ARRAYS, **arrays)


def test_unknown_kernel(models, tmp_path) -> None:
    problem = tampered(models, tmp_path, "rbfn", lambda m, f: m["models"]["upper"]["params"].update(kernel="sinc"))
    assert problem.startswith("models.upper.params.kernel: unknown kernel 'sinc' (choose from multiquadric")


def test_unknown_activation(models, tmp_path) -> None:
    problem = tampered(models, tmp_path, "ann", lambda m, f: m["models"]["eyes"]["params"].update(activation="relu"))
    assert problem == "models.eyes.params.activation: unknown value 'relu' (choose from sigmoid, tanh)"


def test_a_complex_epsilon(models, tmp_path) -> None:
    def change(m, f):
        m["models"]["upper"]["params"]["epsilon"] = {"scalar": 0.5, "dtype": "<c16"}

    assert tampered(models, tmp_path, "rbfn", change) == "ValueError scalar dtype '<c16' is not a real number type"


def test_a_complex_array(models, tmp_path) -> None:
    def change(m, f):
        name = m["transforms"]["upper"][0]["state"]["mean_"]["array"]
        with np.load(f / ARRAYS) as npz:
            value = npz[name].astype(complex)
        _set_array(f, name, value)
        m["arrays"][name]["dtype"] = value.dtype.str

    import shutil

    folder = shutil.copytree(models["rbfn"], tmp_path / "c")
    manifest = json.loads((folder / MODEL_JSON).read_text())
    change(manifest, folder)
    (folder / MODEL_JSON).write_text(json.dumps(manifest))
    with pytest.raises(RetargetError) as err:
        load_retargeter(folder)
    assert str(err.value) == (
        f"{folder / MODEL_JSON}: array 'transforms/upper/standardise/mean_': <c16 [42] is not an array of real numbers"
    )


def test_a_zero_scale_range(models, tmp_path) -> None:
    problem = tampered(models, tmp_path, "rbfn", lambda m, f: m["preprocess"].update(scale=[0, 0]))
    assert problem == "preprocess.scale: must be [low, high] with low < high, or null; got [0, 0]"

    def step(m, f):
        m["transforms"]["eyes"][-1]["params"]["feature_range"] = {"tuple": [1.0, 1.0]}

    assert tampered(models, tmp_path, "rbfn", step, "m2").startswith(
        "transforms.eyes.scale.feature_range: must be [low"
    )


def test_a_duplicate_marker_name(models, tmp_path) -> None:
    def change(m, f):
        m["layout"]["marker_names"][9] = m["layout"]["marker_names"][8]

    assert tampered(models, tmp_path, "rbfn", change).startswith("layout.marker_names: duplicate names: ")


def test_wrong_array_shapes_for_the_chain(models, tmp_path) -> None:
    """Arrays whose shapes match model.json but not each other: found by predicting the mean training pose."""

    def change(m, f):
        name = m["models"]["lower"]["state"]["coefs_"][0]["array"]
        with np.load(f / ARRAYS) as npz:
            value = npz[name][:-1]
        _set_array(f, name, value)
        m["arrays"][name]["shape"] = list(value.shape)

    assert tampered(models, tmp_path, "ann", change).startswith(
        "RuntimeError mat1 and mat2 shapes cannot be multiplied"
    )


def test_a_zero_standardiser_scale_is_refused_at_load(models, tmp_path) -> None:
    def change(m, f):
        name = m["transforms"]["lower"][0]["state"]["scale_"]["array"]
        with np.load(f / ARRAYS) as npz:
            _set_array(f, name, np.zeros_like(npz[name]))

    problem = tampered(models, tmp_path, "rbfn", change)
    assert (
        problem
        == "transforms.lower.standardise.scale_: must be positive (the transform divides by it), found 0 or less"
    )


def test_a_nan_in_a_fitted_transform_is_refused_at_load(models, tmp_path) -> None:
    def change(m, f):
        name = m["transforms"]["eyes"][1]["state"]["components_"]["array"]
        with np.load(f / ARRAYS) as npz:
            bad = npz[name].copy()
        bad[0, 0] = np.nan
        _set_array(f, name, bad)

    problem = tampered(models, tmp_path, "rbfn", change)
    assert problem == "transforms.eyes.pca.components_: must hold finite numbers, found NaN or inf"
