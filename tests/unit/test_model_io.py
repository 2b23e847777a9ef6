"""Saved models: model.json + arrays.npz reload to bit-identical predictions; tampered files are refused."""

import json
import zipfile

import numpy as np
import pytest

from retarget_lab.errors import RetargetError
from retarget_lab.io.model_files import ARRAYS, MODEL_JSON, load_retargeter, read_manifest, save_retargeter
from retarget_lab.models import ANNRegressor, RBFNRegressor
from retarget_lab.pipeline.retargeter import Retargeter

VARIANTS = {
    "rbfn": (lambda: RBFNRegressor(), {}),
    "ann": (lambda: ANNRegressor(hidden=(8,), epochs=20), {}),
    "ann-huang-tanh": (lambda: ANNRegressor(activation="tanh", epochs=10, seed=3), {}),
    "rbfn-no-regions": (lambda: RBFNRegressor(kernel="gaussian", epsilon=2.0), {"regions": False}),
    "ann-no-regions": (lambda: ANNRegressor(hidden=(6, 4), epochs=10), {"regions": False}),
    "rbfn-no-pca": (lambda: RBFNRegressor(kernel="thin_plate"), {"pca_variance": None}),
    "rbfn-scale-none": (lambda: RBFNRegressor(), {"scale": None, "whiten": False}),
    "rbfn-no-stabilise": (lambda: RBFNRegressor(), {"stabilise": False, "standardise": False}),
    "rbfn-refined-pca-k": (lambda: RBFNRegressor(smooth=0.01), {"refine_iterations": 2, "pca_components": 5}),
}


def fit(session, make_model, **preprocess) -> Retargeter:
    frames, weights = session.labelled("train")
    return Retargeter(session.layout, make_model(), **preprocess).fit(frames, weights)


@pytest.fixture(scope="module")
def rbfn(embedded_session):
    return fit(embedded_session, RBFNRegressor)


@pytest.fixture
def saved(rbfn, tmp_path):
    return save_retargeter(rbfn, tmp_path / "model")


@pytest.mark.parametrize("variant", VARIANTS)
def test_round_trip_predicts_identically(embedded_session, tmp_path, variant):
    make_model, preprocess = VARIANTS[variant]
    rt = fit(embedded_session, make_model, **preprocess)
    folder = save_retargeter(rt, tmp_path / "model")
    assert sorted(p.name for p in folder.iterdir()) == [ARRAYS, MODEL_JSON]
    loaded = load_retargeter(folder)

    take = embedded_session.takes["monologue"]  # NaN gaps included: NaN rows must match too
    expected = rt.predict(take)
    assert np.isfinite(expected).mean() > 0.8
    assert np.array_equal(loaded.predict(take), expected, equal_nan=True)
    assert loaded.regions == rt.regions and loaded.transform_options == rt.transform_options
    assert loaded.models_.keys() == rt.models_.keys()
    for region, model in rt.models_.items():
        assert type(loaded.models_[region]) is type(model)
        assert loaded.models_[region].get_params() == model.get_params()


def test_experiment_retargeter_round_trip(embedded_session, tmp_path):
    from retarget_lab.experiments.run import run_experiment

    rt = run_experiment(embedded_session, model={"name": "rbfn"}, preprocess={}).retargeter
    loaded = load_retargeter(save_retargeter(rt, tmp_path / "model", meta={"units": "mm", "rate": 120.0}))
    take = embedded_session.takes["happy"]
    assert np.array_equal(loaded.predict(take), rt.predict(take), equal_nan=True)
    assert read_manifest(tmp_path / "model")["meta"] == {"units": "mm", "rate": 120.0}


def test_manifest_is_plain_versioned_json(saved):
    manifest = json.loads((saved / MODEL_JSON).read_text())
    assert manifest["format"] == "retarget_lab.model" and manifest["format_version"] == 1
    assert manifest["library_version"]
    assert manifest["models"]["upper"]["class"] == "RBFNRegressor"
    assert manifest["models"]["upper"]["state"]["coef_"] == {"array": "models/upper/coef_"}
    assert [s["class"] for s in manifest["transforms"]["upper"]] == ["Standardizer", "PCAReducer", "RangeScaler"]
    with np.load(saved / ARRAYS, allow_pickle=False) as npz:
        assert set(npz.files) == set(manifest["arrays"])
        assert "stabiliser/reference_" in npz.files


def test_resave_gives_the_same_files(saved, tmp_path):
    again = save_retargeter(load_retargeter(saved), tmp_path / "again")
    assert (again / MODEL_JSON).read_text() == (saved / MODEL_JSON).read_text()


def test_save_replaces_a_model_folder_and_leaves_no_temporaries(rbfn, saved):
    save_retargeter(rbfn, saved)
    assert sorted(p.name for p in saved.parent.iterdir()) == ["model"]
    load_retargeter(saved)


def test_save_refuses_to_replace_another_folder(rbfn, tmp_path):
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "todo.txt").write_text("keep me")
    with pytest.raises(RetargetError, match="not a retarget_lab model folder"):
        save_retargeter(rbfn, tmp_path / "notes")
    assert (tmp_path / "notes" / "todo.txt").read_text() == "keep me"


def test_interrupted_save_leaves_the_old_model(rbfn, saved, monkeypatch):
    before = (saved / MODEL_JSON).read_text()

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez", broken)
    with pytest.raises(RetargetError, match="No space left"):
        save_retargeter(rbfn, saved)
    assert (saved / MODEL_JSON).read_text() == before
    assert sorted(p.name for p in saved.parent.iterdir()) == ["model"]


def test_unfitted_retargeter_cannot_be_saved(embedded_session, tmp_path):
    with pytest.raises(RetargetError, match="unfitted"):
        save_retargeter(Retargeter(embedded_session.layout, RBFNRegressor()), tmp_path / "model")


# ---------------------------------------------------------------------------------------------- tampering
def edit_manifest(folder, change) -> None:
    manifest = json.loads((folder / MODEL_JSON).read_text())
    change(manifest)
    (folder / MODEL_JSON).write_text(json.dumps(manifest))


def refused(folder, file: str, match: str) -> str:
    with pytest.raises(RetargetError, match=match) as err:
        load_retargeter(folder)
    message = str(err.value)
    assert "\n" not in message and str(folder / file) in message
    return message


def test_unknown_class_is_refused(saved):
    edit_manifest(saved, lambda m: m["models"]["upper"].update({"class": "os.system"}))
    refused(saved, MODEL_JSON, "class 'os.system' is not allowed")


def test_unknown_transform_class_is_refused(saved):
    edit_manifest(saved, lambda m: m["transforms"]["eyes"][0].update({"class": "Pipeline"}))
    refused(saved, MODEL_JSON, "class 'Pipeline' is not allowed")


@pytest.mark.parametrize("version", [2, 0, "1", None])
def test_wrong_format_version_is_refused(saved, version):
    edit_manifest(saved, lambda m: m.update({"format_version": version}))
    refused(saved, MODEL_JSON, "format_version .* is not supported")


def test_wrong_format_name_is_refused(saved):
    edit_manifest(saved, lambda m: m.update({"format": "something.else"}))
    refused(saved, MODEL_JSON, "not a retarget_lab.model file")


def test_invalid_json_is_refused(saved):
    (saved / MODEL_JSON).write_text('{"format": "retarget_lab.model",')
    refused(saved, MODEL_JSON, "not valid JSON")


def test_dunder_state_attribute_is_refused(saved):
    edit_manifest(saved, lambda m: m["models"]["lower"]["state"].update({"__class__": "x"}))
    refused(saved, MODEL_JSON, "not a fitted-state attribute name")


def test_method_name_as_state_is_refused(saved):
    edit_manifest(saved, lambda m: m["models"]["lower"]["state"].update({"predict": 1}))
    refused(saved, MODEL_JSON, "not a fitted-state attribute name")


def test_unknown_parameter_is_refused(saved):
    edit_manifest(saved, lambda m: m["models"]["lower"]["params"].update({"evil": 1}))
    refused(saved, MODEL_JSON, "RBFNRegressor has no parameter 'evil'")


def test_missing_model_json(saved):
    (saved / MODEL_JSON).unlink()
    refused(saved, MODEL_JSON, "not found")


def test_missing_arrays_file(saved):
    (saved / ARRAYS).unlink()
    refused(saved, ARRAYS, "not found")


def test_truncated_arrays_file(saved):
    data = (saved / ARRAYS).read_bytes()
    (saved / ARRAYS).write_bytes(data[: len(data) // 2])
    refused(saved, ARRAYS, "not a readable .npz archive")


def test_array_missing_from_npz(saved):
    with np.load(saved / ARRAYS) as npz:
        arrays = {k: npz[k] for k in npz.files if k != "models/eyes/coef_"}
    np.savez(saved / ARRAYS, **arrays)
    refused(saved, ARRAYS, "array 'models/eyes/coef_' named in model.json is missing")


def test_array_with_wrong_shape(saved):
    with np.load(saved / ARRAYS) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["models/eyes/coef_"] = arrays["models/eyes/coef_"][:3]
    np.savez(saved / ARRAYS, **arrays)
    refused(saved, ARRAYS, "array 'models/eyes/coef_' is <f8")


def test_pickled_array_is_refused(saved):
    with zipfile.ZipFile(saved / ARRAYS, "a") as zf, zf.open("models/eyes/evil_.npy", "w") as f:
        np.lib.format.write_array(f, np.array([{"a": 1}], dtype=object), allow_pickle=True)

    def use_evil(m: dict) -> None:  # declared and used, so only its dtype is at fault
        m["arrays"]["models/eyes/evil_"] = {"shape": [1], "dtype": "|O"}
        m["models"]["eyes"]["state"]["evil_"] = {"array": "models/eyes/evil_"}

    edit_manifest(saved, use_evil)
    refused(saved, ARRAYS, "pickled objects")


def test_not_a_folder(tmp_path):
    with pytest.raises(RetargetError, match="no such model folder"):
        load_retargeter(tmp_path / "absent")
