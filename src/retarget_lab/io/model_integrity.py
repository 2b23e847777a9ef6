"""What a model folder must be before its arrays are trusted: the layout's invariants, every declared array used
and no larger than the layout and the archive allow, and the content hash written at save time.

The hash (`content_sha256`) is SHA-256 over model.json's canonical content (sorted keys, no whitespace) without
the hash itself; model.json's "arrays" table holds each array's own SHA-256 (over its name, dtype, shape and
bytes), so the one hash covers every byte a model is rebuilt from. It detects a damaged, truncated or edited
model; it is no signature: whoever edits a model on purpose can recompute it.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections import Counter

import numpy as np

from retarget_lab.errors import RetargetError, few
from retarget_lab.pipeline.reserved import RIGID
from retarget_lab.pipeline.session import Layout

HASH_KEY = "content_sha256"
MIN_RIGID = 3  # a rigid-body fit needs three non-collinear points
# np.savez stores members uncompressed; float data deflates to no less than about half. A member that inflates
# by more than this from the archive is built to (a few MB of zeros declared as gigabytes), not saved.
MAX_INFLATION = 16
INFLATION_SLACK = 1 << 20  # small arrays (a bool mask of zeros) may deflate far better than large ones
HEX64 = re.compile(r"[0-9a-f]{64}")


# ---------------------------------------------------------------------------------------------- the hash
def array_sha256(name: str, a: np.ndarray) -> str:
    h = hashlib.sha256(json.dumps([name, a.dtype.str, list(a.shape)]).encode())
    h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def manifest_sha256(manifest: dict) -> str:
    body = {k: v for k, v in manifest.items() if k != HASH_KEY}
    # allow_nan: save never writes a NaN literal (model_files encodes them), but a hand-edited file may hold one
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=True, ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()


def seal(manifest: dict, arrays: dict[str, np.ndarray]) -> dict:
    """The manifest with each array's hash in its "arrays" entry and the content hash over all of it."""
    for name, spec in manifest["arrays"].items():
        spec["sha256"] = array_sha256(name, arrays[name])
    manifest[HASH_KEY] = manifest_sha256(manifest)
    return manifest


def is_sealed(manifest: dict) -> bool:
    """Saved with a hash: the content hash, or (when it was removed) the arrays' own hashes say so."""
    table = manifest.get("arrays")
    return HASH_KEY in manifest or (
        isinstance(table, dict) and any(isinstance(s, dict) and "sha256" in s for s in table.values())
    )


def verify_manifest(manifest: dict, json_path: str) -> None:
    """model.json's content against its hash (a model saved before hashes: see `is_sealed`)."""
    found = manifest.get(HASH_KEY)
    if found is None:
        raise RetargetError(json_path, f"{HASH_KEY} is missing but its arrays carry hashes: the hash was removed")
    if not (isinstance(found, str) and HEX64.fullmatch(found)) or found != manifest_sha256(manifest):
        raise RetargetError(
            json_path, f"{HASH_KEY} does not match its content: model.json was edited or damaged after it was saved"
        )


def verify_arrays(arrays: dict[str, np.ndarray], declared: dict, npz_path: str) -> None:
    for name, spec in declared.items():
        if spec.get("sha256") != array_sha256(name, arrays[name]):
            raise RetargetError(
                npz_path, f"array {name!r} does not match its sha256 in model.json: changed or damaged after saving"
            )


# ---------------------------------------------------------------------------------------------- the layout
def check_layout(layout: Layout, regions: object) -> None:
    """What the pipeline needs of a layout, as `CaptureSession.validate` asks of a session: a loaded model that
    misses one would flag every frame (2 rigid markers) or have nothing to fit a region from, yet write weights."""
    if not layout.marker_names or not layout.shape_names:
        raise RetargetError("layout", "the marker set and the blendshape set must not be empty")
    _same_names("layout.marker_regions", layout.marker_regions, layout.marker_names, "layout.marker_names")
    _same_names("layout.shape_regions", layout.shape_regions, layout.shape_names, "layout.shape_names")
    if len(layout.rigid_markers) < MIN_RIGID:
        n = len(layout.rigid_markers)
        raise RetargetError("layout.rigid_markers", f"needs at least {MIN_RIGID} rigid markers to stabilise, has {n}")
    in_rigid = [m for m in layout.marker_names if layout.marker_regions[m] == RIGID]
    if set(in_rigid) != set(layout.rigid_markers):
        odd = sorted(set(in_rigid) ^ set(layout.rigid_markers))
        raise RetargetError("layout.rigid_markers", f"must be exactly the markers of region {RIGID!r}: {few(odd)}")
    for region in layout.regions:
        if region == RIGID:
            raise RetargetError("layout.shape_regions", f"region {RIGID!r} holds the rigid markers, not blendshapes")
        if not layout.markers_in(region):
            raise RetargetError("layout.marker_regions", f"region {region!r} has blendshapes but no markers")
    if regions != layout.regions:
        raise RetargetError("regions", f"must be the layout's regions {layout.regions}, found {regions!r}")


def _same_names(where: str, mapping: dict, names: tuple[str, ...], names_where: str) -> None:
    missing = [n for n in names if n not in mapping]
    if missing:
        raise RetargetError(where, f"no region for {few(missing)}")
    extra = sorted(set(mapping) - set(names))
    if extra:
        raise RetargetError(where, f"names not in {names_where}: {few(extra)}")


# ---------------------------------------------------------------------------------------------- the arrays
def referenced_arrays(manifest: dict) -> Counter:
    """How often each array name is referenced ({"array": NAME}) outside the "arrays" table (no recursion:
    model.json may nest as deep as json allows)."""
    refs: Counter = Counter()
    stack = [v for k, v in manifest.items() if k != "arrays"]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            if isinstance(node.get("array"), str):
                refs[node["array"]] += 1
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)
    return refs


def check_references(manifest: dict, declared: dict, json_path: str) -> None:
    """Every declared array is used by the model and every used one declared: a member the model never reads
    would still be decompressed (and cost its declared size) for nothing."""
    refs = referenced_arrays(manifest)
    unused = sorted(set(declared) - set(refs))
    if unused:
        raise RetargetError(json_path, f"declares arrays the model does not use: {few(unused)}")
    undeclared = sorted(set(refs) - set(declared))
    if undeclared:
        raise RetargetError(json_path, f"uses arrays the 'arrays' table does not declare: {few(undeclared)}")


def dimension_caps(layout: Layout, manifest: dict, max_poses: int) -> dict[str, int]:
    """The largest dimension an array of each owner can have, from the layout: a transform's arrays are at most
    its region's input width (3 per marker); a model's at most its width, its blendshape count, its layer
    sizes and epochs, or the training-pose count (`max_poses`); the plausibility arrays one row per marker."""
    m = len(layout.marker_names)
    caps = {"plausibility": max(m, 3), "stabiliser": max(m, 3, max_poses), "meta": max(m, 3)}
    for region in layout.regions:
        width, shapes = 3 * len(layout.markers_in(region)), len(layout.shapes_in(region))
        caps[f"transforms/{region}"] = width
        caps[f"models/{region}"] = max(width, shapes, max_poses, *_model_sizes(manifest, region))
        caps[f"extrapolation/poses/{region}"] = max(width, max_poses)
    return caps


def _model_sizes(manifest: dict, region: str) -> list[int]:
    """The layer sizes and epochs a model's own params declare (its curves have one value per epoch)."""
    spec = manifest.get("models", {}).get(region) if isinstance(manifest.get("models"), dict) else None
    params = spec.get("params") if isinstance(spec, dict) else None
    if not isinstance(params, dict):
        return []
    values = [params.get("epochs"), *(params.get("hidden") if isinstance(params.get("hidden"), list) else [])]
    return [v for v in values if isinstance(v, int) and not isinstance(v, bool)]


def check_shape(name: str, shape: list[int], caps: dict[str, int], json_path: str) -> None:
    owner = next((o for o in sorted(caps, key=len, reverse=True) if name.startswith(o + "/") or name == o), None)
    if owner is None:
        raise RetargetError(json_path, f"array {name!r} belongs to no part of the model")
    if any(d > caps[owner] for d in shape):
        raise RetargetError(
            json_path, f"array {name!r}: shape {shape} has a dimension larger than the layout allows ({caps[owner]})"
        )


def check_inflation(name: str, stored: int, compressed: int, npz_path: str) -> None:
    if stored > MAX_INFLATION * compressed + INFLATION_SLACK:
        raise RetargetError(
            npz_path,
            f"array {name!r} inflates from {compressed} to {stored} bytes: not a saved model's array (refused before "
            "decompressing)",
        )


def max_training_poses(budget: float) -> int:
    """Kernel models solve one (poses x poses) float64 system when fitted: within the memory budget, at most this
    many poses. (An ANN keeps no poses; its labelled poses for the extrapolation flags are as many.)"""
    return max(1, math.isqrt(int(budget // 8)))
