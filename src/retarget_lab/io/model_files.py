"""Saving and loading a fitted `Retargeter` without pickle: `model.json` + `arrays.npz` in one folder.

    model/
      model.json   format name and version, library version, layout, preprocessing options, and for the
                   stabiliser, every region's transform steps and every region's model: the class name (from
                   an allow-list), its hyper-parameters (get_params) and its fitted state
      arrays.npz   every fitted numpy array, named after its owner: "models/upper/coefs_.0", ...

Loading never executes code from the files: JSON is parsed as data, the npz is read with
`np.load(allow_pickle=False)`, and only the classes in `CLASSES` can be rebuilt, with keyword arguments their
constructor declares and state attributes whose names end with "_". See docs/model_format.md.

The fitted state is saved generically: every instance attribute whose name ends with "_" (sklearn's fitted
convention, including `n_features_in_`) that is a numpy array, a number, a string, a bool, None, or a
list / tuple / str-keyed dict of those. A numpy array goes to arrays.npz and model.json holds a reference
`{"array": NAME}`; numpy scalars keep their dtype; so a reloaded pipeline predicts bit for bit the same.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import sys
import tempfile
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
from sklearn.pipeline import Pipeline

import retarget_lab
from retarget_lab.checks import check_params, memory_budget, nullable, scale_range
from retarget_lab.errors import RetargetError, few
from retarget_lab.io.model_integrity import (
    check_inflation,
    check_layout,
    check_references,
    check_shape,
    dimension_caps,
    is_sealed,
    max_training_poses,
    seal,
    verify_arrays,
    verify_manifest,
)
from retarget_lab.io.run_files import shared_mode
from retarget_lab.io.safefile import read_text, regular_file
from retarget_lab.models import ANNRegressor, GPRegressor, KRRRegressor, RBFIRegressor, RBFNRegressor
from retarget_lab.models.kernel_spec import MODEL_OF_CLASS
from retarget_lab.pipeline.blendfit import BlendfitRegressor
from retarget_lab.pipeline.extrapolation import EXTRAPOLATION_MULTIPLE, ExtrapolationWarning
from retarget_lab.pipeline.params import check_preprocess, postprocess_options
from retarget_lab.pipeline.preprocess import PCAReducer, RangeScaler, Standardizer
from retarget_lab.pipeline.reserved import check_names
from retarget_lab.pipeline.retargeter import Retargeter
from retarget_lab.pipeline.session import Layout
from retarget_lab.pipeline.stabilise import Stabiliser

FORMAT = "retarget_lab.model"
FORMAT_VERSION = 1
MODEL_JSON = "model.json"
ARRAYS = "arrays.npz"
MAX_MANIFEST_BYTES = 64 << 20
POSTPROCESS_META = "postprocess"  # meta key: the run's postprocess.* options (retarget_lab.pipeline.postprocess)
NPY_HEADER_BYTES = 64 * 1024  # an .npy member's header (numpy pads it to 64 bytes; large shapes write more)

# The only classes a model file can name. Adding one here is a deliberate code change, never a file's choice.
CLASSES: dict[str, type] = {
    cls.__name__: cls
    for cls in (Standardizer, PCAReducer, RangeScaler, Stabiliser, RBFNRegressor, ANNRegressor)
    + (KRRRegressor, GPRegressor, RBFIRegressor, BlendfitRegressor)
}
# Private fitted attributes that are part of the state (get_feature_names_out of the PCA step needs it).
PRIVATE_STATE: dict[str, tuple[str, ...]] = {"PCAReducer": ("_n_features_out",)}
STATE_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*_")


# ---------------------------------------------------------------------------------------------- saving
def save_retargeter(rt: Retargeter, folder: str | Path, meta: dict | None = None) -> Path:
    """Write a fitted retargeter to `folder` (model.json + arrays.npz) and return the folder.

    `meta` is free-form JSON-able provenance (e.g. {"units": "mm", "rate": 120.0, "session": "..."});
    `retarget-lab-retarget` converts takes in other length units when meta names the model's units.
    The folder is written under a temporary name beside the destination and renamed into place, so a crash
    never leaves a half-written model where a loader would look. An existing model folder is replaced; any
    other existing path is refused.
    """
    folder = Path(folder)
    if not (hasattr(rt, "transforms_") and hasattr(rt, "models_")):
        raise RetargetError(str(folder), "cannot save an unfitted retargeter (call fit first)")
    arrays: dict[str, np.ndarray] = {}
    manifest = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "library_version": retarget_lab.__version__,
        "layout": _layout_json(rt.layout),
        "regions": list(rt.regions),
        "preprocess": _preprocess_json(rt),
        "stabiliser": None if rt.stabiliser_ is None else _estimator_json(rt.stabiliser_, "stabiliser", arrays),
        "transforms": {
            region: [
                {"step": step, **_estimator_json(est, f"transforms/{region}/{step}", arrays)}
                for step, est in pipe.steps
            ]
            for region, pipe in rt.transforms_.items()
        },
        "models": {region: _estimator_json(m, f"models/{region}", arrays) for region, m in rt.models_.items()},
        "plausibility": _plausibility_json(rt, arrays),
        "extrapolation": _extrapolation_json(rt, arrays),
        "arrays": {name: {"shape": list(a.shape), "dtype": a.dtype.str} for name, a in arrays.items()},
        "meta": {k: _encode(v, f"meta/{k}", arrays) for k, v in dict(meta or {}).items()},
    }
    text = json.dumps(seal(manifest, arrays), indent=1, allow_nan=False) + "\n"
    _write_folder(folder, text, arrays)
    return folder


def _layout_json(layout: Layout) -> dict:
    return {
        "marker_names": list(layout.marker_names),
        "rigid_markers": list(layout.rigid_markers),
        "marker_regions": dict(layout.marker_regions),
        "shape_names": list(layout.shape_names),
        "shape_regions": dict(layout.shape_regions),
    }


def _preprocess_json(rt: Retargeter) -> dict:
    options = dict(rt.transform_options)
    options["scale"] = None if options["scale"] is None else [float(v) for v in options["scale"]]
    return {"stabilise": bool(rt.stabilise), "refine_iterations": int(rt.refine_iterations), **options}


def _plausibility_json(rt: Retargeter, arrays: dict) -> dict | None:
    """The training distribution retarget_lab.pipeline.plausibility checks takes against (absent in older models)."""
    if getattr(rt, "marker_mean_", None) is None:
        return None
    return {k: _encode(getattr(rt, k), f"plausibility/{k}", arrays) for k in ("marker_mean_", "marker_spread_")}


def _extrapolation_json(rt: Retargeter, arrays: dict) -> dict | None:
    """The extrapolation flags' calibration (retarget_lab.pipeline.extrapolation): each region's limit on a
    frame's nearest distance to a labelled pose, and the labelled poses of a model that keeps none (the ANN)."""
    limits = getattr(rt, "extrapolation_limit_", None)
    if limits is None:
        return None
    poses = getattr(rt, "extrapolation_poses_", {})
    return {
        "multiple": EXTRAPOLATION_MULTIPLE,
        "limits": {r: float(v) for r, v in limits.items()},
        "poses": {r: _encode(np.asarray(a, dtype=float), f"extrapolation/poses/{r}", arrays) for r, a in poses.items()},
    }


def _estimator_json(est, owner: str, arrays: dict) -> dict:
    name = type(est).__name__
    if CLASSES.get(name) is not type(est):
        raise RetargetError(owner, f"cannot save a {name} (savable classes: {', '.join(CLASSES)})")
    state_names = [k for k in vars(est) if STATE_NAME.fullmatch(k)] + [
        k for k in PRIVATE_STATE.get(name, ()) if hasattr(est, k)
    ]
    return {
        "class": name,
        "params": {k: _encode(v, f"{owner}/params/{k}", arrays) for k, v in est.get_params(deep=False).items()},
        "state": {k: _encode(getattr(est, k), f"{owner}/{k}", arrays) for k in state_names},
    }


def _encode(value, name: str, arrays: dict):
    """A JSON value for `value`; numpy arrays are stored in `arrays` under `name` and referenced."""
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            if not all(isinstance(v, str) for v in value.flat):
                raise RetargetError(name, "cannot save an object array that is not all strings")
            arrays[name] = value.astype(str)
            return {"array": name, "object": True}
        arrays[name] = value
        return {"array": name}
    if isinstance(value, np.generic):
        return {"scalar": _encode(value.item(), name, arrays), "dtype": value.dtype.str}
    if isinstance(value, float) and not math.isfinite(value):
        return {"float": repr(value)}  # "nan", "inf", "-inf": model.json stays strict JSON
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, list):
        return [_encode(v, f"{name}.{i}", arrays) for i, v in enumerate(value)]
    if isinstance(value, tuple):
        return {"tuple": [_encode(v, f"{name}.{i}", arrays) for i, v in enumerate(value)]}
    if isinstance(value, dict) and all(isinstance(k, str) for k in value):
        return {"dict": {k: _encode(v, f"{name}/{k}", arrays) for k, v in value.items()}}
    raise RetargetError(name, f"cannot save a value of type {type(value).__name__}")


def _write_folder(folder: Path, text: str, arrays: dict[str, np.ndarray]) -> None:
    if folder.exists() and not _is_model_folder(folder):
        raise RetargetError(str(folder), "exists and is not a retarget_lab model folder; not replacing it")
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".tmp", dir=folder.parent))
    except OSError as err:
        raise RetargetError(str(folder.parent), f"cannot write here: {err.strerror}") from None
    old = tmp.with_name(tmp.name[: -len(".tmp")] + ".old")
    try:
        os.chmod(tmp, shared_mode(directory=True))  # mkdtemp makes it private; a model folder is an ordinary output
        np.savez(tmp / ARRAYS, **arrays)
        (tmp / MODEL_JSON).write_text(text)
        if folder.exists():  # a directory cannot be renamed onto a non-empty one: move the old model aside
            os.rename(folder, old)
        os.rename(tmp, folder)
    except OSError as err:
        raise RetargetError(str(folder), f"cannot write: {err.strerror}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)


def _is_model_folder(folder: Path) -> bool:
    return folder.is_dir() and {p.name for p in folder.iterdir()} <= {MODEL_JSON, ARRAYS}


# ---------------------------------------------------------------------------------------------- loading
def load_retargeter(folder: str | Path) -> Retargeter:
    """Rebuild a retargeter saved by `save_retargeter`; any problem is a one-line RetargetError naming the file.

    In order: model.json's layout and its invariants, every array's size against the layout and the archive
    (before anything is decompressed), the values, a probe prediction, and last the content hash (so a
    hand-edited model gets the specific message where one applies)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RetargetError(str(folder), "no such model folder")
    manifest = read_manifest(folder)
    json_path = str(folder / MODEL_JSON)
    layout = _guarded(json_path, lambda: _layout(manifest))
    arrays = _read_arrays(folder / ARRAYS, manifest, layout)

    def build() -> tuple[Retargeter, list[str]]:
        rt = _build(manifest, arrays, layout)
        notes = _old_model_warnings(rt)
        _probe(rt)
        return rt, notes

    rt, notes = _guarded(json_path, build)
    if is_sealed(manifest):
        verify_manifest(manifest, json_path)
        verify_arrays(arrays, manifest["arrays"], str(folder / ARRAYS))
    else:
        notes.append("saved without a content hash: its integrity cannot be checked (save it again to add one)")
    if manifest.get("extrapolation") is None:  # saved before the calibration existed: adopt_models rebuilt it
        warnings.warn(f"{json_path}: {_rebuilt(rt)}", ExtrapolationWarning, stacklevel=2)
    for note in notes:
        print(f"warning: {json_path}: {note}", file=sys.stderr)
    return rt


def _guarded(json_path: str, step):
    """`step()`, any error in it one line naming model.json ("invalid model: <key>: <problem>")."""
    try:
        return step()
    except RetargetError as err:
        raise RetargetError(json_path, f"invalid model: {err}") from None
    except RecursionError:
        raise RetargetError(json_path, "invalid model: nested too deeply") from None
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, RuntimeError) as err:  # torch: RuntimeError
        raise RetargetError(json_path, f"invalid model: {type(err).__name__} {_short(err)}") from None


def _rebuilt(rt: Retargeter) -> str:
    """What became of the extrapolation calibration of a model saved without it."""
    said = "saved without the extrapolation calibration"
    if not rt.extrapolation_limit_:
        kinds = ", ".join(sorted({type(m).__name__ for m in rt.models_.values()}))
        return f"{said}, which cannot be rebuilt: the {kinds} keeps no training inputs"
    return f"{said}; rebuilt from the models' training inputs ({', '.join(rt.extrapolation_limit_)})"


def _short(err: Exception) -> str:
    text = " ".join(str(err).split())
    return text if len(text) <= 160 else text[:157] + "..."


def _probe(rt: Retargeter) -> None:
    """The rebuilt model must turn its own mean training pose into finite weights, one per blendshape: wrong
    array shapes, a zero scale or NaN weights anywhere in the chain show up here, not in a user's take."""
    mean = getattr(rt, "marker_mean_", None)
    if mean is None:
        return  # saved before the plausibility statistics: nothing to probe with
    weights = rt.predict(mean[None])
    if weights.shape != (1, len(rt.layout.shape_names)):
        raise RetargetError(
            "models", f"predicts {weights.shape[1:]} weights, the layout has {len(rt.layout.shape_names)}"
        )
    fitted = [r for r in rt.regions if r in rt.models_]
    cols = np.concatenate([rt.region_shapes_[r] for r in fitted]) if fitted else np.array([], dtype=int)
    if not np.isfinite(weights[0, cols]).all():
        raise RetargetError("models", "the model does not give finite weights for its own mean training pose")


def read_manifest(folder: str | Path) -> dict:
    """The parsed, version-checked model.json of a model folder (no arrays are read)."""
    path = Path(folder) / MODEL_JSON
    if not path.exists():
        raise RetargetError(str(path), "not found (not a retarget_lab model folder)")
    try:
        manifest = json.loads(read_text(path, limit=MAX_MANIFEST_BYTES))
    except UnicodeDecodeError:
        raise RetargetError(str(path), "not a model file (not UTF-8 text)") from None
    except json.JSONDecodeError as err:
        raise RetargetError(str(path), f"not valid JSON (line {err.lineno}: {err.msg})") from None
    except RecursionError:
        raise RetargetError(str(path), "not a model file (JSON nested too deeply)") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        found = manifest.get("format") if isinstance(manifest, dict) else None
        raise RetargetError(str(path), f"not a {FORMAT} file (format is {found!r})")
    version = manifest.get("format_version")
    if version != FORMAT_VERSION:
        raise RetargetError(
            str(path), f"format_version {version!r} is not supported (this library reads {FORMAT_VERSION})"
        )
    return manifest


def read_postprocess(folder: str | Path) -> dict | None:
    """The `postprocess.*` options the model's run recorded in model.json's meta (POSTPROCESS_META), checked as
    the app checks them (a hand-edited window of 8 is one line naming the file), or None when it has none."""
    path = Path(folder) / MODEL_JSON
    meta = read_manifest(folder).get("meta")
    raw = meta.get(POSTPROCESS_META) if isinstance(meta, dict) else None
    if raw is None:
        return None
    try:
        value = _decode(raw, {})  # plain values only: no array references
    except (KeyError, ValueError, TypeError, AttributeError):
        value = None
    if not isinstance(value, dict):
        raise RetargetError(f"{path} meta.{POSTPROCESS_META}", "must be a mapping of postprocess options")
    try:
        return postprocess_options(value)
    except RetargetError as err:
        raise RetargetError(f"{path} meta", f"{err.where}: {err.problem}") from None


def _read_arrays(path: Path, manifest: dict, layout: Layout) -> dict[str, np.ndarray]:
    if not path.exists():
        raise RetargetError(str(path), "not found (the model's fitted arrays)")
    regular_file(path)
    declared = manifest.get("arrays")
    if not (isinstance(declared, dict) and all(isinstance(s, dict) for s in declared.values())):
        raise RetargetError(str(path.parent / MODEL_JSON), "the 'arrays' table is missing")
    check_references(manifest, declared, str(path.parent / MODEL_JSON))
    caps = dimension_caps(layout, manifest, max_training_poses(memory_budget()))
    for name, spec in declared.items():  # from model.json alone, before the archive is opened
        shape = spec.get("shape")
        if isinstance(shape, list) and all(isinstance(n, int) for n in shape):
            check_shape(name, shape, caps, str(path.parent / MODEL_JSON))
    try:
        with np.load(path, allow_pickle=False) as npz:
            _check_members(npz, declared, path)
            arrays = {k: npz[k] for k in declared}  # only the declared members, each of its declared size
    except RetargetError:
        raise
    except ValueError as err:
        if "allow_pickle" in str(err):
            raise RetargetError(str(path), "contains pickled objects; refused") from None
        raise RetargetError(str(path), f"not a readable .npz archive ({err})") from None
    except Exception as err:  # zipfile.BadZipFile, EOFError, zlib.error, OSError: truncated or not a zip
        raise RetargetError(str(path), f"not a readable .npz archive ({type(err).__name__}: {err})") from None
    for name, spec in declared.items():
        a = arrays[name]
        if list(a.shape) != spec.get("shape") or a.dtype.str != spec.get("dtype"):
            raise RetargetError(
                str(path),
                f"array {name!r} is {a.dtype.str} {list(a.shape)}, model.json says "
                f"{spec.get('dtype')} {spec.get('shape')}",
            )
    return arrays


def _check_members(npz, declared: dict, path: Path) -> None:
    """Before anything is decompressed: the archive holds exactly the declared arrays, each no larger (in the
    zip's own record of its uncompressed size) than its declared shape and dtype make it, and all of them
    within the memory budget. A small archive cannot expand into gigabytes."""
    members = set(npz.files)
    missing = [n for n in declared if n not in members]
    if missing:
        raise RetargetError(str(path), f"array {missing[0]!r} named in model.json is missing")
    extra = sorted(members - set(declared))
    if extra:
        raise RetargetError(str(path), f"holds arrays model.json does not declare: {few(extra)}")
    total = 0
    for name, spec in declared.items():
        try:
            shape, dtype = [int(n) for n in spec["shape"]], np.dtype(spec["dtype"])
        except (TypeError, KeyError, ValueError):
            raise RetargetError(str(path.parent / MODEL_JSON), f"array {name!r}: shape or dtype invalid") from None
        if dtype.kind == "O":
            raise RetargetError(str(path), "contains pickled objects; refused")
        if min(shape, default=1) < 0 or dtype.kind not in "biufU":
            raise RetargetError(
                str(path.parent / MODEL_JSON), f"array {name!r}: {dtype.str} {shape} is not an array of real numbers"
            )
        expected = math.prod(shape) * dtype.itemsize
        total += expected
        info = npz.zip.getinfo(f"{name}.npy")
        if info.file_size > expected + NPY_HEADER_BYTES:
            raise RetargetError(str(path), f"array {name!r} is {info.file_size} bytes, more than its declared size")
        check_inflation(name, info.file_size, info.compress_size, str(path))
        with npz.zip.open(f"{name}.npy") as member:  # the .npy header: what np.load would allocate
            version = np.lib.format.read_magic(member)
            read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            header = read(member)  # (shape, fortran_order, dtype)
        if list(header[0]) != shape or header[2] != dtype:
            raise RetargetError(
                str(path), f"array {name!r} is {header[2].str} {list(header[0])}, model.json says {dtype.str} {shape}"
            )
    budget = memory_budget()
    if total > budget:
        raise RetargetError(str(path), f"the arrays need {total / 2**30:.3g} GiB, more than the memory budget")


def _layout(manifest: dict) -> Layout:
    """model.json's layout, its names checked and its invariants (`model_integrity.check_layout`)."""
    lay = manifest["layout"]
    layout = Layout(
        _names(lay["marker_names"], "layout.marker_names"),
        _names(lay["rigid_markers"], "layout.rigid_markers"),
        _regions(lay["marker_regions"], "layout.marker_regions"),
        _names(lay["shape_names"], "layout.shape_names"),
        _regions(lay["shape_regions"], "layout.shape_regions"),
    )
    unknown = [m for m in layout.rigid_markers if m not in set(layout.marker_names)]
    if unknown:
        raise RetargetError("layout.rigid_markers", f"not in marker_names: {few(unknown)}")
    regions = dict.fromkeys(layout.shape_regions.get(s) for s in layout.shape_names if s in layout.shape_regions)
    check_names("layout.shape_names", layout.shape_names, regions, regions_where="layout.shape_regions")
    check_layout(layout, manifest.get("regions"))
    return layout


def _build(manifest: dict, arrays: dict[str, np.ndarray], layout: Layout) -> Retargeter:
    pre = _checked("preprocess", lambda: check_preprocess(dict(manifest["preprocess"])))
    models_ = {r: _rebuild(spec, arrays, f"models.{r}") for r, spec in manifest["models"].items()}
    for r, m in models_.items():
        name = {"RBFNRegressor": "rbfn", "ANNRegressor": "ann", "BlendfitRegressor": "blendfit", **MODEL_OF_CLASS}.get(
            type(m).__name__
        )
        if name is None:
            raise RetargetError(f"models.{r}", f"a {type(m).__name__} is not a model")
        _checked(f"models.{r}.params", lambda m=m: check_params(m))  # its estimator's one declaration
    unknown = sorted(set(models_) - set(layout.regions))
    if unknown:
        raise RetargetError("models", f"region {unknown[0]!r} is not in the layout")
    # The saved layout is already the one the models were fitted on (one "face" region without regions).
    rt = Retargeter(layout, {r: _unfitted(m) for r, m in models_.items()}, regions=True, **pre)
    stab = manifest["stabiliser"]
    if rt.stabilise != (stab is not None):
        raise RetargetError("stabiliser", "must be present exactly when preprocess.stabilise is true")
    stabiliser = None if stab is None else _rebuild(stab, arrays, "stabiliser")
    transforms = manifest["transforms"]
    if set(transforms) != set(layout.regions):
        raise RetargetError("transforms", f"regions {sorted(transforms)} do not match the layout's {layout.regions}")
    transforms = {
        region: Pipeline([(s["step"], _rebuild(s, arrays, f"transforms.{region}")) for s in steps])
        for region, steps in transforms.items()
    }
    for region, pipe in transforms.items():
        for step, est in pipe.steps:
            _check_fitted_numbers(est, f"transforms.{region}.{step}")
            if isinstance(est, RangeScaler):
                _checked(
                    f"transforms.{region}.{step}",
                    lambda e=est: nullable(scale_range)("x.feature_range", e.feature_range),
                )
            if isinstance(est, PCAReducer):
                pca = {"pca_variance": est.variance, "pca_components": est.n_components}
                _checked(f"transforms.{region}.{step}", lambda pca=pca: check_preprocess(pca))
    rt.adopt_preprocessing(stabiliser, transforms, *_plausibility(rt, manifest.get("plausibility"), arrays))
    rt.adopt_models(models_)  # calibrates extrapolation from the models' own training inputs ...
    spec = manifest.get("extrapolation")
    if spec is not None:  # ... which the saved calibration replaces (load_retargeter warns when there is none)
        rt.extrapolation_limit_, rt.extrapolation_poses_ = _extrapolation(rt, spec, arrays)
    return rt


def _old_model_warnings(rt: Retargeter) -> list[str]:
    """What a model saved before a check lacks, said once at load; the plausibility ranges are rebuilt from
    the training poses its models keep where they can be (`Retargeter.rebuild_plausibility`)."""
    notes = []
    if rt.stabiliser_ is not None and not hasattr(rt.stabiliser_, "residual_tol_"):
        notes.append(
            "saved before the rigid residual check: its rigid markers are not checked against each other "
            "(refit the model to check them)"
        )
    if getattr(rt, "marker_mean_", None) is None:
        n = rt.rebuild_plausibility()
        if n is None:
            notes.append(
                "saved without plausibility ranges and its models keep no training poses: takes are "
                "retargeted without the marker plausibility checks (refit the model to have them)"
            )
        else:
            notes.append(
                f"saved without plausibility ranges: rebuilt from its {n} training poses (as the PCA keeps "
                "them: close to the originals, not equal)"
            )
    return notes


def _check_fitted_numbers(est, where: str) -> None:
    """A transform's fitted arrays must be finite, and the scale it divides by positive: a zero or NaN there
    would reach the probe only as NumPy's divide warning and scikit-learn's 'Input X contains infinity'."""
    for key, value in vars(est).items():
        if key.endswith("_") and isinstance(value, np.ndarray) and value.dtype.kind == "f":
            if not np.isfinite(value).all():
                raise RetargetError(f"{where}.{key}", "must hold finite numbers, found NaN or inf")
    if isinstance(est, (Standardizer, PCAReducer)) and not (np.asarray(est.scale_) > 0).all():
        raise RetargetError(f"{where}.scale_", "must be positive (the transform divides by it), found 0 or less")


def _plausibility(rt: Retargeter, spec, arrays: dict) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The saved (marker_mean_, marker_spread_), checked; (None, None) for a model saved before the checks
    existed (its takes are retargeted unchecked)."""
    if spec is None:
        return None, None
    mean, spread = (_decode(spec[k], arrays) for k in ("marker_mean_", "marker_spread_"))
    m = len(rt.layout.marker_names)
    for key, a, shape in (("marker_mean_", mean, (m, 3)), ("marker_spread_", spread, (m,))):
        if not isinstance(a, np.ndarray) or a.shape != shape or a.dtype.kind != "f" or not np.isfinite(a).all():
            raise RetargetError(f"plausibility.{key}", f"must be a finite float array of shape {list(shape)}")
    if (spread < 0).any():
        raise RetargetError("plausibility.marker_spread_", "must be >= 0")
    return mean, spread


def _extrapolation(rt: Retargeter, spec, arrays: dict) -> tuple[dict, dict]:
    """The saved (extrapolation_limit_, extrapolation_poses_), checked: a positive limit per fitted region, and
    finite (n >= 2, region input width) poses for a model that keeps no training inputs."""
    if not (isinstance(spec, dict) and isinstance(spec.get("limits"), dict) and isinstance(spec.get("poses"), dict)):
        raise RetargetError("extrapolation", "must hold 'limits' and 'poses' tables")
    limits, poses = {}, {}
    for region, value in spec["limits"].items():
        if region not in rt.models_:
            raise RetargetError(f"extrapolation.limits.{region}", "names no fitted region")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
            raise RetargetError(f"extrapolation.limits.{region}", f"must be a distance > 0, got {value!r}")
        limits[region] = float(value)
    for region, value in spec["poses"].items():
        a = _decode(value, arrays)
        width = getattr(rt.models_.get(region), "n_features_in_", None)  # the region's model-input width
        ok = isinstance(a, np.ndarray) and a.ndim == 2 and a.dtype.kind == "f" and len(a) >= 2
        if width is None or not ok or a.shape[1] != width or not np.isfinite(a).all():
            raise RetargetError(
                f"extrapolation.poses.{region}", "must be finite floats (poses, the region's model inputs), 2+ poses"
            )
        poses[region] = a
    return limits, poses


def _names(value, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise RetargetError(where, "must be a list of non-empty names")
    dup = sorted(v for v, n in Counter(value).items() if n > 1)
    if dup:
        raise RetargetError(where, f"duplicate names: {few(dup)}")
    return tuple(value)


def _regions(value, where: str) -> dict[str, str]:
    if not isinstance(value, dict) or not all(isinstance(v, str) and v for v in value.values()):
        raise RetargetError(where, "must map names to region names")
    return dict(value)


def _checked(where: str, check):
    """An option check (an estimator's or the preprocessing's declaration), its message re-anchored at the model
    file's key."""
    try:
        return check()
    except RetargetError as err:
        key = err.where.split(".", 1)[-1]
        raise RetargetError(f"{where}.{key}", err.problem) from None


def _rebuild(spec: dict, arrays: dict, where: str):
    """An instance of an allow-listed class with its saved hyper-parameters and fitted state."""
    name = spec["class"]
    cls = CLASSES.get(name)
    if cls is None:
        raise RetargetError(where, f"class {name!r} is not allowed (allowed: {', '.join(CLASSES)})")
    params = {k: _decode(v, arrays) for k, v in spec["params"].items()}
    unknown = sorted(set(params) - set(cls._get_param_names()))
    if unknown:
        raise RetargetError(where, f"{name} has no parameter {unknown[0]!r}")
    est = cls(**params)
    for key, value in spec["state"].items():
        private = key in PRIVATE_STATE.get(name, ())
        if not (private or STATE_NAME.fullmatch(key)) or hasattr(cls, key):
            raise RetargetError(where, f"{key!r} is not a fitted-state attribute name")
        setattr(est, key, _decode(value, arrays))
    return est


def _unfitted(est):
    return type(est)(**est.get_params(deep=False))


def _decode(value, arrays: dict):
    if isinstance(value, list):
        return [_decode(v, arrays) for v in value]
    if not isinstance(value, dict):
        return value
    if "array" in value:
        a = arrays[value["array"]]
        if a.dtype.kind not in ("U" if value.get("object") else "biuf"):  # no complex, no bytes, no objects
            raise ValueError(f"array {value['array']!r} has dtype {a.dtype.str}, not a real number type")
        return a.astype(object) if value.get("object") else a
    if "scalar" in value:
        dtype = np.dtype(value["dtype"])
        if dtype.kind not in "biuf":
            raise ValueError(f"scalar dtype {value['dtype']!r} is not a real number type")
        return dtype.type(_decode(value["scalar"], arrays))
    if "float" in value:
        return float(value["float"])
    if "tuple" in value:
        return tuple(_decode(v, arrays) for v in value["tuple"])
    if "dict" in value:
        return {k: _decode(v, arrays) for k, v in value["dict"].items()}
    raise ValueError(f"unknown value tag {sorted(value)}")
