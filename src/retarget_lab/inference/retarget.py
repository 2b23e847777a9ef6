"""Retargeting a whole take: markers of every frame -> blendshape weight curves, with occlusion flags.

    take (T, M_take, 3) --match labels--> (T, M, 3) in the model's marker order --fill short gaps-->
        --stabilise on the visible rigid markers--> per-region transforms and models --> (T, B) weights
        --optional low-pass--> --clip to [0, 1]--> CSV / JSON / Blender script

Nothing is invented: a frame with fewer than 3 visible rigid markers that agree with each other (after gap
filling; pipeline.stabilise leaves out a rigid marker that disagrees with the others) is flagged `unstable` and
all its weights are NaN; a frame where a region misses a marker is flagged `missing_<region>`
and that region's weights are NaN. A weight is NaN exactly where its frame is `unstable` or its region is
flagged missing in that frame. Marker samples unlike anything in the training frames (inference.plausibility:
far from the stabilised training distribution) are made missing first, so a short run of them is gap-filled;
a region left without them is flagged `implausible_<region>` (and `missing_<region>`). A take in other units
than declared, or with swapped labels, is refused with one line. Every frame's rigid fit is reported: the
columns `rigid_residual_mm` and `rigid_dropped`, and per take `TakeResult.rigid` (inference.rigid_report).

Advisory flags (inference.extrapolation) keep their weights, so the rule above holds: `extrapolated_<region>`
where the region's model input is far from every labelled training pose, `pinned_<region>` where many of the
region's raw outputs are beyond [0, 1] at once. Only `strict=True` (`retarget-lab-retarget --strict`) makes
the flagged region's weights NaN in those frames too (before the filter, so it never smears them into their
neighbours); the flags are kept.

Temporal filter (off by default, as in the paper): a zero-phase Butterworth low-pass (order 2, run forwards
and backwards with `scipy.signal.sosfiltfilt`, so order 4 in effect and no delay) with the cutoff in Hz,
applied to each contiguous run of valid frames of a region on its own, never across a NaN gap.

Postprocess (a saved model's `postprocess.*`, retarget_lab.pipeline.postprocess; `postprocess=None`: none):
the experiment's filter (savgol, one_euro) at the take's rate, per region and contiguous run of valid frames
as the low-pass, after the low-pass's place in the chain; its clip is the clipping step below.

Clipping (on by default for the curves written out): weights are clipped to [0, 1], the range a blendshape
slider accepts, after filtering. `clip=False` keeps the raw model outputs (the model may overshoot a little).
"""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.signal import butter, sosfiltfilt

from retarget_lab.errors import RetargetError
from retarget_lab.inference.gaps import DEFAULT_MAX_GAP_S, fill_gaps, max_gap_frames
from retarget_lab.inference.rigid_report import rigid_summary
from retarget_lab.io.run_files import atomic_write
from retarget_lab.pipeline import extrapolation
from retarget_lab.pipeline.plausibility import (
    DEFAULT_THRESHOLD,
    check_labels,
    check_units,
    far_samples,
    implausible_samples,
    zero_samples,
)
from retarget_lab.pipeline.postprocess import Postprocess
from retarget_lab.pipeline.retargeter import Retargeter
from retarget_lab.pipeline.session import rate_problem

WEIGHTS_FORMAT = "retarget_lab.weights"
BLENDER_SCRIPT = "apply_weights.py"
FILTER_ORDER = 2


@dataclass
class TakeResult:
    """Weight curves of one take. `flags` maps "unstable", "missing_<region>", "implausible_<region>" and the
    advisory "extrapolated_<region>", "pinned_<region>" to (T,) bool arrays."""

    name: str
    rate: float
    shape_names: list[str]
    weights: np.ndarray  # (T, B), NaN where flagged (advisory flags: only with options["strict"])
    time: np.ndarray  # (T,) seconds from the first frame
    flags: dict[str, np.ndarray]
    filled: np.ndarray  # (T, M) bool: marker samples filled by gap filling (model marker order)
    options: dict = field(default_factory=dict)  # max_gap_s, fill_method, smooth_hz, clip, strict
    seconds: float = 0.0  # wall time retarget_take took
    std: np.ndarray | None = None  # (T, B) predictive std in weight units (model=gp), NaN where weights are
    uncertain: np.ndarray | None = None  # (T,) bool: a shape's std above the `uncertainty` threshold
    rigid_residual: np.ndarray | None = None  # (T,) the largest residual of the rigid markers each fit used
    rigid_dropped: np.ndarray | None = None  # (T,) int: rigid markers left out of the frame's fit
    rigid: dict | None = None  # the take's rigid residual report (inference.rigid_report.rigid_summary)

    @property
    def n_frames(self) -> int:
        return len(self.weights)

    @property
    def flagged(self) -> np.ndarray:
        """(T,) bool: frames with some or all weights NaN: any flag but the advisory ones (extrapolated_,
        pinned_), which keep their weights unless options["strict"]."""
        strict = bool(self.options.get("strict"))
        masks = [m for f, m in self.flags.items() if strict or not f.startswith(extrapolation.ADVISORY)]
        return np.any(masks, axis=0) if masks else np.zeros(self.n_frames, bool)

    @property
    def advised(self) -> np.ndarray:
        """(T,) bool: frames with an advisory flag (extrapolated_<region> or pinned_<region>)."""
        masks = [m for f, m in self.flags.items() if f.startswith(extrapolation.ADVISORY)]
        return np.any(masks, axis=0) if masks else np.zeros(self.n_frames, bool)


def retarget_take(
    rt: Retargeter,
    positions: np.ndarray,
    labels: list[str],
    rate: float,
    fill_max_gap_s: float = DEFAULT_MAX_GAP_S,
    smooth: float | None = None,
    clip: bool = True,
    fill_method: str = "cubic",
    name: str = "take",
    plausibility: float | None = DEFAULT_THRESHOLD,
    units: str = "mm",
    uncertainty: float | None = None,
    strict: bool = False,
    postprocess: Postprocess | None = None,
) -> TakeResult:
    """Weight curves for a take: positions (T, M_take, 3) with NaN gaps, `labels` its M_take marker names.

    Markers are matched to the model by label (any order; extra markers are ignored). `name` (the take file)
    is what errors name. smooth: low-pass cutoff in Hz, or None for no filter. plausibility: the threshold of
    retarget_lab.pipeline.plausibility (None: no check of the marker data against the training frames); `units` is
    what the take declares, for the message when its size is not the model's. uncertainty: a threshold on
    the predictive std (weight units) of a model that has one (model=gp): frames where any shape's std
    exceeds it are `uncertain` (their weights are kept; the flag says how far to trust them). strict: NaN
    for a region's weights where it is flagged extrapolated_ or pinned_ too (see the module docstring).
    postprocess: the saved model's filter (retarget_lab.pipeline.postprocess), after `smooth`, before `clip`.
    """
    started = time.perf_counter()
    positions = np.asarray(positions, dtype=float)
    labels = [str(s) for s in labels]
    if positions.ndim != 3 or positions.shape[1:] != (len(labels), 3):
        raise RetargetError(name, f"positions must be (frames, {len(labels)}, 3), got {positions.shape}")
    if rate_problem(float(rate)):
        raise RetargetError(name, rate_problem(float(rate)))
    if smooth is not None and not 0 < smooth < rate / 2:
        raise RetargetError("smooth", f"cutoff must be between 0 and {rate / 2:g} Hz (half the rate), got {smooth}")

    if uncertainty is not None and not (np.isfinite(uncertainty) and uncertainty > 0):
        raise RetargetError("uncertainty", f"must be a standard deviation > 0 in weight units, got {uncertainty}")
    if uncertainty is not None and not rt.has_std:
        raise RetargetError("uncertainty", "the model gives no predictive std (only model=gp does)")
    if plausibility is not None and not (np.isfinite(plausibility) and plausibility > 0):
        raise RetargetError("plausibility", f"must be a number > 0 (or None: no check), got {plausibility}")

    frames = positions[:, match_markers(labels, rt.layout.marker_names, name)]
    max_gap = max_gap_frames(fill_max_gap_s, rate)
    frames, implausible, filled_pair = screen_take(rt, frames, max_gap, fill_method, plausibility, name, units)
    frames, filled = filled_pair if filled_pair is not None else fill_gaps(frames, max_gap, fill_method)

    n = len(frames)
    frames, rigid = solve_rigid(rt, frames)
    encoded = rt.encode(frames)
    outputs = rt.predict_encoded({r: encoded[r] for r in rt.regions if r in rt.models_}, sequence=True)
    for r in rt.regions:  # a region without a fitted model (a one-region experiment) stays NaN, flagged
        outputs.setdefault(r, np.full((n, len(rt.region_shapes_[r])), np.nan))
    weights = rt.decode_weights(outputs, n)

    unstable = np.zeros(n, dtype=bool) if rigid is None else rigid["fit"].unstable
    flags = {"unstable": unstable}
    for r in rt.regions:
        lost = ~np.isfinite(frames[:, rt.region_markers_[r]]).all(axis=(1, 2))
        no_output = np.isnan(weights[:, rt.region_shapes_[r]]).any(axis=1)
        flags[f"missing_{r}"] = lost | (no_output & ~unstable)
    for r in rt.regions:  # a subset of missing_<region>: the marker was there but implausible, and not filled
        flags[f"implausible_{r}"] = implausible[:, rt.region_markers_[r]].any(axis=1) & flags[f"missing_{r}"]

    flags |= advisory_flags(rt, encoded, weights)  # on the raw outputs, before filter and clip
    if strict:
        weights = strict_weights(rt, weights, flags)
    std = rt.predict_std(frames) if rt.has_std else None  # of the model's own output, before filter and clip
    if std is not None:
        std[np.isnan(weights)] = np.nan
    uncertain = None if uncertainty is None else np.nan_to_num(std, nan=0.0).max(axis=1) > uncertainty
    if smooth is not None:
        weights = lowpass(weights, rate, smooth, [rt.region_shapes_[r] for r in rt.regions])
    if postprocess is not None and postprocess.name != "none":
        weights = postprocess.apply(weights, rate, [rt.region_shapes_[r] for r in rt.regions], clip=False)
    if clip:
        weights = np.clip(weights, 0.0, 1.0)  # NaN stays NaN
    options = {"max_gap_s": fill_max_gap_s, "fill_method": fill_method, "smooth_hz": smooth, "clip": clip}
    options["strict"] = bool(strict)
    if postprocess is not None and postprocess.name != "none":
        options["postprocess"] = postprocess.as_dict()
    return TakeResult(
        name=name,
        rate=float(rate),
        shape_names=list(rt.layout.shape_names),
        weights=weights,
        time=np.arange(n) / rate,
        flags=flags,
        filled=filled,
        options=options | ({} if uncertainty is None else {"uncertainty": uncertainty}),
        seconds=time.perf_counter() - started,
        std=std,
        uncertain=uncertain,
        **({} if rigid is None else {k: v for k, v in rigid.items() if k != "fit"}),
    )


def solve_rigid(rt: Retargeter, frames: np.ndarray) -> tuple[np.ndarray, dict | None]:
    """The take's frames with every rigid marker that moved (left out of most of its frames' fits) removed
    throughout, so the whole take is solved from the others, and TakeResult's rigid fields (plus "fit", the
    final fits); None for a model that does not stabilise."""
    fit = rt.rigid_fit(frames)
    if fit is None:
        return frames, None
    names = [rt.layout.marker_names[i] for i in rt.rigid_index_]
    summary = rigid_summary(fit, names, getattr(rt.stabiliser_, "residual_tol_", float("inf")))
    dropped = fit.dropped
    if summary["moved"]:
        moved = np.array([names.index(m) for m in summary["moved"]])
        frames = frames.copy()
        frames[:, rt.rigid_index_[moved]] = np.nan
        dropped = np.isfinite(fit.residual[:, moved]).sum(axis=-1)  # the moved markers, where visible
        fit = rt.rigid_fit(frames)
        dropped = dropped + fit.dropped
    return frames, {"fit": fit, "rigid_residual": fit.max_residual, "rigid_dropped": dropped, "rigid": summary}


def screen_take(
    rt: Retargeter, frames: np.ndarray, max_gap: int, fill_method: str, threshold: float | None, name: str, units: str
) -> tuple[np.ndarray, np.ndarray, tuple | None]:
    """The take's marker samples with the implausible ones made missing (retarget_lab.pipeline.plausibility), the
    (T, M) mask of those, and fill_gaps' result for the samples returned when it is already known (None);
    refuses a take whose size or labels are not the model's. Exact (0, 0, 0) samples are missing (the
    lost-marker convention of many exporters), not implausible."""
    frames = frames.copy()
    frames[zero_samples(frames)] = np.nan
    implausible = np.zeros(frames.shape[:2], dtype=bool)
    mean, spread = getattr(rt, "marker_mean_", None), getattr(rt, "marker_spread_", None)
    if threshold is None or mean is None or spread is None:  # a model saved before these checks existed
        return frames, implausible, None
    implausible = far_samples(frames, mean)
    frames[implausible] = np.nan
    check_units(frames, mean, rt.rigid_index_, name, units)
    if not rt.stabilise:  # unstabilised coordinates carry the take's head pose: the training spread says nothing
        return frames, implausible, None
    # Stabilise with short gaps filled (as the retargeting will), then compare every visible sample.
    filled_pair = fill_gaps(frames, max_gap, fill_method)
    aligned = rt.align(filled_pair[0])
    far = implausible_samples(aligned, mean, spread, threshold) & np.isfinite(frames).all(axis=-1)
    check_labels(far, np.isfinite(aligned).all(axis=-1), rt.layout.marker_names, name)
    if not far.any():  # the usual case: the filled frames are final
        return frames, implausible, filled_pair
    implausible |= far
    frames[far] = np.nan
    return frames, implausible, None


# ---------------------------------------------------------------------------------------------- advisory flags
def advisory_flags(rt: Retargeter, encoded: dict[str, np.ndarray], weights: np.ndarray) -> dict[str, np.ndarray]:
    """extrapolated_<region> and pinned_<region> (inference.extrapolation) from the encoded frames and the raw
    (T, B) weights; a region without an extrapolation calibration has no extrapolated_ flag, with a warning."""
    fitted = [r for r in rt.regions if r in rt.models_]
    far = extrapolation.extrapolated(rt, encoded)
    missing = extrapolation.unavailable(rt)
    if missing:
        warnings.warn(extrapolation.unavailable_message(rt, missing), extrapolation.ExtrapolationWarning, stacklevel=3)
    pinned = extrapolation.pinned(weights, {r: rt.region_shapes_[r] for r in fitted})
    return {f"extrapolated_{r}": far[r] for r in fitted if r in far} | {f"pinned_{r}": pinned[r] for r in fitted}


def strict_weights(rt: Retargeter, weights: np.ndarray, flags: dict[str, np.ndarray]) -> np.ndarray:
    """The weights with NaN for each region's shapes in the frames where it is flagged extrapolated or pinned."""
    out = weights.copy()
    for r in rt.regions:
        rows = np.zeros(len(weights), dtype=bool)
        for prefix in extrapolation.ADVISORY:
            rows |= flags.get(f"{prefix}{r}", rows)
        out[np.ix_(np.flatnonzero(rows), rt.region_shapes_[r])] = np.nan
    return out


def match_markers(labels: list[str], needed: tuple[str, ...] | list[str], name: str) -> np.ndarray:
    """Index into the take's markers of every marker the model needs, in the model's order."""
    lookup: dict[str, int] = {}
    for i, label in enumerate(labels):
        if label in lookup:
            raise RetargetError(name, f"duplicate marker label {label!r}")
        lookup[label] = i
    absent = [m for m in needed if m not in lookup]
    if absent:
        more = f" (and {len(absent) - 1} more: {', '.join(absent[1:6])})" if len(absent) > 1 else ""
        raise RetargetError(name, f"the take has no marker {absent[0]!r}, which the model needs{more}")
    return np.array([lookup[m] for m in needed], dtype=int)


def lowpass(weights: np.ndarray, rate: float, cutoff: float, groups: list[np.ndarray]) -> np.ndarray:
    """Zero-phase Butterworth low-pass of every column, per contiguous finite run of each column group.

    Columns of a group (a region's shapes) are NaN in the same frames. A run of a single frame is left as is;
    short runs are padded less (sosfiltfilt's padding is capped at the run length - 1).
    """
    sos = butter(FILTER_ORDER, cutoff, btype="low", fs=rate, output="sos")
    padlen = 3 * (2 * len(sos) + 1)  # sosfiltfilt's default
    out = weights.copy()
    for cols in groups:
        block = weights[:, cols]
        valid = np.isfinite(block).all(axis=1)
        for start, stop in runs(valid):
            if stop - start >= 2:
                pad = min(padlen, stop - start - 1)
                out[start:stop, cols] = sosfiltfilt(sos, block[start:stop], axis=0, padlen=pad)
    return out


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of every run of True in a 1-d bool array."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


# ---------------------------------------------------------------------------------------------- writers
def weights_table(result: TakeResult) -> pd.DataFrame:
    """frame, time, one column per blendshape (empty cell = NaN), then the flags as 0/1."""
    table = pd.DataFrame(result.weights, columns=result.shape_names)
    table.insert(0, "time", result.time)
    table.insert(0, "frame", np.arange(result.n_frames))
    for flag, mask in result.flags.items():
        table[flag] = mask.astype(int)
    if result.uncertain is not None:
        table["uncertain"] = result.uncertain.astype(int)
    if result.rigid_residual is not None:
        table["rigid_residual_mm"] = result.rigid_residual
        table["rigid_dropped"] = result.rigid_dropped.astype(int)
    return table


def std_table(result: TakeResult) -> pd.DataFrame:
    """frame, time, then the predictive std of every blendshape (weight units; empty = no prediction)."""
    table = pd.DataFrame(result.std, columns=result.shape_names)
    table.insert(0, "time", result.time)
    table.insert(0, "frame", np.arange(result.n_frames))
    return table


def weights_json(result: TakeResult) -> dict:
    """The curves as plain JSON: NaN weights are null."""
    rows = np.where(np.isnan(result.weights), None, result.weights.astype(object)).tolist()
    return {
        "format": WEIGHTS_FORMAT,
        "format_version": 1,
        "take": result.name,
        "rate": result.rate,
        "n_frames": result.n_frames,
        "shape_names": list(result.shape_names),
        "frames": list(range(result.n_frames)),
        "time": result.time.tolist(),
        "weights": rows,
        "flags": {flag: mask.astype(bool).tolist() for flag, mask in result.flags.items()},
        "options": result.options,
    } | _std_json(result)


def _std_json(result: TakeResult) -> dict:
    out = {}
    if result.std is not None:
        out["std"] = np.where(np.isnan(result.std), None, result.std.astype(object)).tolist()
    if result.uncertain is not None:
        out["uncertain"] = result.uncertain.astype(bool).tolist()
    if result.rigid is not None:
        residual = np.where(np.isnan(result.rigid_residual), None, result.rigid_residual.astype(object))
        out["rigid"] = {
            **result.rigid,
            "residual": residual.tolist(),
            "dropped": result.rigid_dropped.astype(int).tolist(),
        }
    return out


def write_weights_csv(result: TakeResult, path: str | Path) -> Path:
    path = Path(path)
    table = weights_table(result)
    atomic_write(path, lambda tmp: table.to_csv(tmp, index=False, float_format="%.6f"))
    return path


def write_weights_json(result: TakeResult, path: str | Path) -> Path:
    path = Path(path)
    text = json.dumps(weights_json(result), allow_nan=False) + "\n"
    atomic_write(path, lambda tmp: tmp.write_text(text))
    return path


def write_blender_script(path: str | Path, json_name: str) -> Path:
    """The Blender script that keys the curves of `json_name` (a file beside it) on the active object."""
    path = Path(path)
    text = BLENDER_TEMPLATE.replace("__WEIGHTS_JSON__", repr(json_name))
    atomic_write(path, lambda tmp: tmp.write_text(text))
    return path


def write_take(result: TakeResult, csv_path: str | Path, script: bool = True) -> list[Path]:
    """CSV at `csv_path`, JSON beside it (same stem), and apply_weights.py in the same folder."""
    csv_path = Path(csv_path)
    json_path = csv_path.with_suffix(".json")
    written = [write_weights_csv(result, csv_path), write_weights_json(result, json_path)]
    if result.std is not None:  # <take>_std.csv beside the weights
        std_path = csv_path.with_name(f"{csv_path.stem}_std.csv")
        table = std_table(result)
        atomic_write(std_path, lambda tmp: table.to_csv(tmp, index=False, float_format="%.6f"))
        written.append(std_path)
    if script:
        written.append(write_blender_script(csv_path.parent / BLENDER_SCRIPT, json_path.name))
    return written


BLENDER_TEMPLATE = '''\
"""Key retarget_lab weight curves as shape-key animation on Blender's active object.

    blender scene.blend --python apply_weights.py               # the curves in WEIGHTS_JSON
    blender scene.blend --python apply_weights.py -- other.json # another take's curves

or open it in Blender's Text Editor with the face mesh active and press Run Script. Frame f of the take is
keyed at scene frame FIRST_FRAME + f, and the scene's frame rate is set to the take's. Frames without a
weight (null: the region's markers were missing) get no key. Shape names the mesh lacks are skipped and
printed. Each shape key's F-curve is written whole (keyframe_points.add + foreach_set: about a second for a
minute of 52 shapes at 120 Hz, where one keyframe_insert per key took minutes) and replaces that shape key's
earlier animation. INTERPOLATION between keys: LINEAR (the take's samples joined by straight lines; across a
gap the value goes straight from the last key before it to the first after) or CONSTANT (each value held until
the next key; a gap holds the last value before it). Blender clamps a value to the shape key's slider range
(0..1 unless widened).
"""

import json
import os
import sys

import bpy

WEIGHTS_JSON = __WEIGHTS_JSON__
FIRST_FRAME = 1
INTERPOLATION = "LINEAR"  # or "CONSTANT"


def find_weights():
    args = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
    name = args[0] if args else WEIGHTS_JSON
    script_dir = os.path.dirname(os.path.abspath(bpy.path.abspath(__file__)))
    for folder in (script_dir, bpy.path.abspath("//"), os.getcwd()):
        path = os.path.join(folder, name)
        if os.path.isfile(path):
            return path
    raise SystemExit(f"apply_weights: cannot find {name} beside the script, the .blend file or in {os.getcwd()}")


def key_curve(action, block, frames, values):
    """One shape key's F-curve from (frame, value) pairs, in one pass over Blender's arrays."""
    path = block.path_from_id("value")
    old = action.fcurves.find(path)
    if old is not None:
        action.fcurves.remove(old)
    curve = action.fcurves.new(path, action_group="retarget_lab")
    points = curve.keyframe_points
    points.add(len(frames))
    points.foreach_set("co", [c for pair in zip(frames, values) for c in pair])
    mode = points[0].bl_rna.properties["interpolation"].enum_items[INTERPOLATION].value if len(points) else 0
    points.foreach_set("interpolation", [mode] * len(points))
    curve.update()  # sorts the keys and recomputes their handles


def main():
    with open(find_weights()) as f:
        data = json.load(f)
    obj = bpy.context.active_object
    if obj is None or obj.type != "MESH" or obj.data.shape_keys is None:
        raise SystemExit("apply_weights: make a mesh with shape keys the active object first")
    if INTERPOLATION not in ("LINEAR", "CONSTANT"):
        raise SystemExit(f"apply_weights: INTERPOLATION must be LINEAR or CONSTANT, not {INTERPOLATION!r}")
    shape_keys = obj.data.shape_keys
    key_blocks = shape_keys.key_blocks
    scene = bpy.context.scene
    scene.render.fps = max(1, round(data["rate"]))
    scene.render.fps_base = scene.render.fps / data["rate"]
    scene.frame_start = FIRST_FRAME
    scene.frame_end = FIRST_FRAME + data["frames"][-1]
    if shape_keys.animation_data is None:
        shape_keys.animation_data_create()
    if shape_keys.animation_data.action is None:
        shape_keys.animation_data.action = bpy.data.actions.new(f"{obj.name}_{data.get('take', 'take')}")
    action = shape_keys.animation_data.action

    skipped = []
    for j, name in enumerate(data["shape_names"]):
        if name not in key_blocks:
            skipped.append(name)
            continue
        pairs = [(FIRST_FRAME + f, row[j]) for f, row in zip(data["frames"], data["weights"]) if row[j] is not None]
        key_curve(action, key_blocks[name], [p[0] for p in pairs], [p[1] for p in pairs])
    keyed = len(data["shape_names"]) - len(skipped)
    frames = len(data["frames"])
    print(f"apply_weights: keyed {keyed} shape keys over {frames} frames on {obj.name!r} ({INTERPOLATION})")
    if skipped:
        print(f"apply_weights: skipped {len(skipped)} names the mesh has no shape key for: {', '.join(skipped)}")


main()
'''
