"""A virtual capture session built from a real rig and real weight curves: the second benchmark.

`make_rig_session(rig, curves)` plays weight curves (a Live Link Face CSV of a real performance, or any
(T, B) weights) on two faces:
- the TARGET is the rig itself: its labels are the curves' weights (what an artist would key);
- the ACTOR is a different person: the rig's neutral moved by a random identity mix
  (neutral + sum_k a_k (identity_k - neutral)) and the deltas scaled per region by a random "expressiveness".
Markers sit on chosen vertices of the actor's face (by default about 50 spread over the moving skin by
farthest-point sampling within each region, plus rigid markers on vertices that no blendshape moves) and are
then captured as in the embedded session (`retarget_lab.data.capture`): rigid head motion, marker noise,
occlusion gaps, resampled to the capture rate, in mm.

Splits: each take is cut into blocks of `block_seconds`, each group of five blocks gives three to train, one
to validation and one to test (in random order), and labelled frames keep `guard_seconds` away from a
block of another split, so a test frame is never the neighbour of a training frame (with FACS training
poses the blocks alternate between validation and test). Training poses are
picked from the training blocks (farthest-point in weight space, or the peak frame of every shape), or come
from a separate "facs" take of FACS action-unit poses (shapes.FACS_TO_ARKIT) the actor performs.

Geometry as in the embedded session: head frame x towards the actor's left, y up, z out of the face.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from retarget_lab.data.capture import (
    HEAD_DEGREES,
    LABEL_NOISE,
    MAX_GAP_FRAMES,
    NON_NEGATIVE,
    SEED,
    Knobs,
    Rule,
    add_noise,
    frame_rate,
    head_path,
    integer_at_least,
    is_num,
    keyword_signature,
    knob,
    label_table,
    labelled_frames,
    occlude,
)
from retarget_lab.data.rig import BlendshapeRig, load_obj_rig, procedural_face_rig
from retarget_lab.errors import RetargetError
from retarget_lab.io.live_link import read_livelinkface
from retarget_lab.pipeline.naming import to_camel
from retarget_lab.pipeline.session import RIGID, SPLITS, CaptureSession
from retarget_lab.pipeline.shapes import ARKIT_SHAPES, FACS_TO_ARKIT, SHAPE_REGIONS

MM_PER_UNIT = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
REGIONS = ("upper", "eyes", "lower")
MARKERS_PER_REGION = {"upper": 12, "eyes": 12, "lower": 28}
PATTERN = ("train", "train", "train", "val", "test")  # one group of blocks; shuffled per group

Curves = str | Path | pd.DataFrame | tuple[np.ndarray, pd.DataFrame]


def shape_region(name: str) -> str:
    """upper (brows), eyes (lids, gaze, cheekSquint) or lower (the rest), by name, in any naming."""
    name = to_camel(name)
    if name in SHAPE_REGIONS:
        return SHAPE_REGIONS[name]
    if name.startswith("brow"):
        return "upper"
    return "eyes" if name.startswith(("eye", "cheekSquint")) else "lower"


# ------------------------------------------------------------------------------------------- curves
def _takes(curves, curves_rate: float) -> dict[str, tuple[np.ndarray, pd.DataFrame]]:
    """take -> (times, weights DataFrame) from a path, a DataFrame, (times, DataFrame) or a dict of those."""
    if isinstance(curves, dict):
        return {str(k): _take(v, curves_rate) for k, v in curves.items()}
    name = Path(curves).stem if isinstance(curves, (str, Path)) else "take"
    return {name: _take(curves, curves_rate)}


def _take(curve, curves_rate: float) -> tuple[np.ndarray, pd.DataFrame]:
    if isinstance(curve, (str, Path)):
        return read_livelinkface(curve)
    times, frame = curve if isinstance(curve, tuple) else (None, curve)
    frame = pd.DataFrame(frame).astype(float).clip(0.0, 1.0)
    times = np.arange(len(frame)) / curves_rate if times is None else np.asarray(times, dtype=float)
    return times - times[0], frame.reset_index(drop=True)


# ------------------------------------------------------------------------------------------- markers
def farthest_points(points: np.ndarray, k: int, start: int = 0) -> np.ndarray:
    """Indices of k points spread by greedy farthest-point sampling, starting from `start`."""
    chosen = [start]
    dist = np.linalg.norm(points - points[start], axis=-1)
    for _ in range(min(k, len(points)) - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(points - points[chosen[-1]], axis=-1))
    return np.array(chosen, dtype=int)


def _visible(vertices: np.ndarray, cell: float) -> np.ndarray:
    """(V,) bool: vertices on the front surface (within one cell of the frontmost z in their x-y cell)."""
    key = np.floor(vertices[:, :2] / cell).astype(int)
    _, inverse = np.unique(key, axis=0, return_inverse=True)
    front = np.full(inverse.max() + 1, -np.inf)
    np.maximum.at(front, inverse.ravel(), vertices[:, 2])
    return vertices[:, 2] >= front[inverse.ravel()] - cell


def choose_markers(
    rig: BlendshapeRig,
    per_region: dict[str, int] | None = None,
    n_rigid: int = 6,
    move_mm: float = 1.0,
    still_mm: float = 0.01,
    spread: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(face marker vertices, rigid marker vertices, region of each face marker), chosen automatically.

    Face markers: visible vertices of the face (`rig.face_mask()`) that some blendshape moves by more than
    `move_mm`, in the region of the shapes that move them most, `per_region` of them per region spread by
    farthest-point sampling over position and, scaled by `spread`, over the vertices' deltas (denser where
    the motion varies, as on the lips). Rigid markers: `n_rigid` vertices above the eyes that no blendshape
    moves by more than `still_mm` (a headband round the crown), spread the same way.
    """
    per_region = MARKERS_PER_REGION if per_region is None else per_region
    scale = MM_PER_UNIT.get(rig.units, 1.0)
    motion = np.linalg.norm(rig.deltas, axis=-1) * scale  # (B, V) in mm
    shape_regions = np.array([shape_region(s) for s in rig.shape_names])
    cell = 3.0 / scale  # 3 mm
    visible = _visible(rig.neutral, cell)
    # a vertex belongs to the region whose shapes move it most (root sum of squares over the shapes)
    by_region = np.stack([np.sqrt((motion[shape_regions == r] ** 2).sum(0)) for r in REGIONS])
    owner = np.array(REGIONS)[by_region.argmax(0)]
    moving = visible & (motion.max(0) > move_mm) & rig.face_mask()

    face, regions = [], []
    for region, k in per_region.items():
        pool = np.flatnonzero(moving & (owner == region))
        if k and len(pool):
            start = int(np.argmax(by_region[REGIONS.index(region), pool]))
            # spread over the face and over how the vertices move: denser where motion varies (the lips)
            where = np.concatenate(
                [rig.neutral[pool], spread * rig.deltas[:, pool].transpose(1, 0, 2).reshape(len(pool), -1)], 1
            )
            face += pool[farthest_points(where, k, start)].tolist()
            regions += [region] * min(k, len(pool))
    eyes_y = (
        rig.neutral[moving & (owner == "eyes"), 1].max()
        if (moving & (owner == "eyes")).any()
        else (np.median(rig.neutral[:, 1]))
    )
    still = np.flatnonzero((motion.max(0) <= still_mm) & (rig.neutral[:, 1] > eyes_y))
    if len(still) < 3:
        raise RetargetError(
            f"rig {rig.name!r}",
            f"only {len(still)} vertices above the eyes that no shape moves"
            " (need 3 for rigid markers; pass rigid_vertices)",
        )
    top = int(np.argmax(rig.neutral[still, 2]))  # the front of the headband
    rigid = still[farthest_points(rig.neutral[still], n_rigid, top)]
    return np.array(face, dtype=int), rigid, regions


def _marker_names(vertices: np.ndarray, regions: list[str], x: np.ndarray) -> list[str]:
    counts: dict[str, int] = {}
    names = []
    for v, r in zip(vertices, regions, strict=True):
        counts[r] = counts.get(r, 0) + 1
        side = "C" if abs(x[v]) < 1e-6 * (np.abs(x).max() + 1) else ("L" if x[v] > 0 else "R")
        names.append(f"{'head' if r == RIGID else r}{counts[r]:02d}{side}")
    return names


# ------------------------------------------------------------------------------------------- capture
def _resample(times: np.ndarray, weights: np.ndarray, rate: float) -> np.ndarray:
    t = np.arange(int(np.floor(times[-1] * rate)) + 1) / rate
    return np.column_stack([np.interp(t, times, w) for w in weights.T]) if weights.shape[1] else np.empty((len(t), 0))


def _head_motion(rng: np.random.Generator, n: int, rate: float, degrees: float, mm: float):
    """Smooth rotations (T, 3, 3) and translations (T, 3) in mm: low-passed noise peaking at degrees / mm."""

    def wander(amplitude: float) -> np.ndarray:
        x = gaussian_filter1d(rng.standard_normal((n + 1, 3)), sigma=0.6 * rate, axis=0, mode="reflect")[:n]
        return amplitude * x / max(np.abs(x).max(), 1e-12)

    angles, stance, translation = head_path(rng, wander, degrees, mm)
    rotation = Rotation.from_euler("YXZ", angles + [stance, 0, 0], degrees=True).as_matrix()  # yaw, pitch, roll
    return rotation, translation


# ------------------------------------------------------------------------------------------- frames
def _blocks(rng: np.random.Generator, n: int, rate: float, block_seconds: float, pattern) -> np.ndarray:
    """(T,) split name of every frame: blocks of block_seconds, each group of len(pattern) shuffled."""
    n_blocks = max(1, int(np.ceil(n / (block_seconds * rate))))
    labels = np.concatenate([rng.permutation(pattern) for _ in range(-(-n_blocks // len(pattern)))])[:n_blocks]
    return labels[np.minimum((np.arange(n) / (block_seconds * rate)).astype(int), n_blocks - 1)]


def _eligible(split: np.ndarray, name: str, guard: int) -> np.ndarray:
    """Frames of one split at least `guard` frames from any frame of another split."""
    other = np.flatnonzero(split != name)
    mine = np.flatnonzero(split == name)
    if not len(other):
        return mine
    pos = np.searchsorted(other, mine)
    gap = np.minimum(
        np.abs(mine - other[np.clip(pos - 1, 0, len(other) - 1)]),
        np.abs(other[np.clip(pos, 0, len(other) - 1)] - mine),
    )
    return mine[gap >= guard]


def _spread(frames: np.ndarray, k: int) -> np.ndarray:
    """k frames evenly spread over `frames` (all of them if there are fewer)."""
    if k >= len(frames):
        return frames
    return frames[np.unique(np.linspace(0, len(frames) - 1, k).round().astype(int))]


def _train_frames(weights: np.ndarray, pool: np.ndarray, k: int, method: str) -> np.ndarray:
    if method == "peaks":  # each shape's strongest frame (shapes that never move give none)
        peaks = [pool[np.argmax(weights[pool, j])] for j in range(weights.shape[1]) if weights[pool, j].max() > 0.05]
        return np.unique([pool[np.argmin(weights[pool].sum(1))], *peaks])
    start = int(np.argmin(weights[pool].sum(1)))  # the most neutral frame first
    return np.sort(pool[farthest_points(weights[pool], k, start)])


def _facs_curves(names: list[str], rate: float, poses: list[tuple[int, ...]] | None) -> tuple[np.ndarray, list[int]]:
    """Weights (T, S) of a FACS pose take (neutral -> apex -> neutral per pose) and the apex frames."""
    poses = poses if poses is not None else [(au,) for au in sorted(FACS_TO_ARKIT)]
    column = {s: j for j, s in enumerate(names)}
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, round(0.4 * rate) + 1) / round(0.4 * rate))
    envelope = np.concatenate([np.zeros(round(0.3 * rate)), ramp, np.ones(round(0.3 * rate)), ramp[::-1]])
    apex = np.zeros((len(poses), len(names)))
    for i, pose in enumerate(poses):
        for au in pose:
            if au not in FACS_TO_ARKIT:
                raise RetargetError("data.facs_poses", f"unknown FACS action unit {au}")
            for s, w in FACS_TO_ARKIT[au].items():
                if s in column:
                    apex[i, column[s]] += w
    apex = np.clip(apex, 0.0, 1.0)
    curves = np.concatenate([envelope[:, None] * a for a in apex])
    frames = [i * len(envelope) + round(0.3 * rate) + len(ramp) + round(0.15 * rate) for i in range(len(poses))]
    return curves, frames


# ------------------------------------------------------------------------------------------- the session
TRAIN_POSES = ("farthest", "peaks", "facs")


@dataclass(frozen=True)
class RigKnobs(Knobs):
    """The rig session's knobs (conf/data/rig.yaml), each typed once and checked on creation; the recorded ones
    (meta["knobs"]) first, in the order a session records them.

    marker_vertices / rigid_vertices: vertex indices of the face and rigid markers (default: `choose_markers`
    with markers_per_region and n_rigid). identity_scale: std of the actor's identity coefficients.
    expressiveness: the actor's deltas are scaled per region by a factor in 1 +- expressiveness.
    head_rotation_deg, head_translation_mm: peak head motion about the stance of a take. noise_mm: marker
    noise std. gap_rate: occlusion gaps per second, each 3..max_gap_frames long. rate: capture rate (the
    curves are resampled to it); curves_rate: the rate of curves given without times. train_poses:
    "farthest" (n_train frames farthest apart in weight space), "peaks" (each shape's strongest frame) or
    "facs" (a separate take of `facs_poses`, default every single AU of shapes.FACS_TO_ARKIT). n_val_frames,
    n_test_frames: labelled frames spread over those blocks. block_seconds, guard_seconds: the split into
    blocks (see the module docstring). label_noise: std of the artist's error added to the labels of the
    shapes in use. actor_perturbation: how far the actor's deltas are from the character's beyond the region
    gains (an actor is not the character): each shape's delta at each marker is scaled by 1 + p a_shape and
    gets p |delta| e_vertex added, a and the three components of e standard normal (their own random stream:
    0 leaves the session as it was). `meta["forward"]` is the character's forward model at the markers
    (blendfit's model.source=rig): its neutral (M, 3) and the deltas (S, M, 3) of the session's shapes, mm,
    in the head frame.
    """

    seed: int = knob(0, SEED)
    identity_scale: float = knob(1.0)
    expressiveness: float = knob(0.2, Rule(lambda v: is_num(v) and 0 <= v < 1, "must be a number in [0, 1)"))
    head_rotation_deg: float = knob(5.0, HEAD_DEGREES)
    head_translation_mm: float = knob(20.0, NON_NEGATIVE)
    noise_mm: float = knob(0.2, NON_NEGATIVE)
    gap_rate: float = knob(1.0, NON_NEGATIVE)
    max_gap_frames: int = knob(20, MAX_GAP_FRAMES)
    rate: float = knob(120.0, frame_rate())
    train_poses: str = knob("farthest", Rule(lambda v: v in TRAIN_POSES, "must be farthest, peaks or facs"))
    n_train: int = knob(40, integer_at_least(2))
    n_val_frames: int = knob(40)
    n_test_frames: int = knob(80)
    block_seconds: float = knob(8.0, Rule(lambda v: is_num(v) and v > 0, "must be a positive number of seconds"))
    guard_seconds: float = knob(0.5)
    label_noise: float = knob(0.0, LABEL_NOISE)
    actor_perturbation: float = knob(0.0, Rule(lambda v: is_num(v) and 0 <= v <= 1, "must be a number in [0, 1]"))
    # not recorded: the marker layout and the curves' own rate
    marker_vertices: list[int] | None = knob(None, recorded=False)
    rigid_vertices: list[int] | None = knob(None, recorded=False)
    markers_per_region: dict[str, int] | None = knob(None, recorded=False)
    n_rigid: int = knob(6, integer_at_least(3, " (stabilisation needs 3 rigid markers)"), recorded=False)
    curves_rate: float = knob(60.0, recorded=False)
    facs_poses: list[tuple[int, ...]] | None = knob(None, recorded=False)


def make_rig_session(rig: BlendshapeRig, curves: Curves | dict[str, Curves], **knobs: Any) -> CaptureSession:
    """A capture session of an actor performing `curves`, retargeted onto `rig`. Deterministic for `seed`.

    curves: a Live Link Face CSV path, a DataFrame of weights (columns = shape names, at `curves_rate` Hz),
    (times, DataFrame), or a dict take name -> any of these. Names are ARKit lowerCamel (or the rig's own);
    the session's shapes are those of the curves that the rig has (ARKit's browInnerUp and cheekPuff drive
    both ICT halves); tongueOut, which no marker sees, is left out. The knobs are `RigKnobs`'.
    """
    return rig_session(rig, curves, RigKnobs(**knobs))


make_rig_session.__signature__ = keyword_signature(make_rig_session, RigKnobs)  # type: ignore[attr-defined]


def rig_session(rig: BlendshapeRig, curves: Curves | dict[str, Curves], knobs: RigKnobs) -> CaptureSession:
    """The rig session for checked knobs (`make_rig_session` with keyword arguments)."""
    started = time.perf_counter()
    rng = np.random.default_rng(knobs.seed)
    raw = _takes(curves, knobs.curves_rate)
    columns = list(dict.fromkeys(c for _, frame in raw.values() for c in frame.columns))
    known = [c for c in columns if c != "tongueOut" and rig.driver([c]).any()]
    names = [s for s in ARKIT_SHAPES if s in known] + [c for c in known if c not in ARKIT_SHAPES]
    if not names:
        raise RetargetError("data.curves", f"no curve names a blendshape of rig {rig.name!r} ({columns[:3]}...)")
    truth = {
        take: _resample(t, frame.reindex(columns=names, fill_value=0.0).to_numpy(float), knobs.rate)
        for take, (t, frame) in raw.items()
    }
    facs_frames: list[int] = []
    if knobs.train_poses == "facs":
        truth["facs"], facs_frames = _facs_curves(names, knobs.rate, knobs.facs_poses)

    # the actor: another identity, its own expressiveness per region
    n_id = 0 if rig.identities is None else len(rig.identities)
    coefficients = rng.normal(0.0, knobs.identity_scale, n_id)
    gain = {r: rng.uniform(1 - knobs.expressiveness, 1 + knobs.expressiveness) for r in REGIONS}
    actor_deltas = rig.deltas * np.array([gain[shape_region(s)] for s in rig.shape_names])[:, None, None]

    face, rigid, regions = choose_markers(
        rig, knobs.markers_per_region if knobs.marker_vertices is None else {}, knobs.n_rigid
    )
    if knobs.marker_vertices is not None:  # given vertices: region of the shape that moves each most
        face = np.asarray(knobs.marker_vertices, dtype=int)
        regions = [shape_region(rig.shape_names[b]) for b in np.linalg.norm(rig.deltas[:, face], axis=-1).argmax(0)]
    if knobs.rigid_vertices is not None:
        rigid = np.asarray(knobs.rigid_vertices, dtype=int)
    vertices = np.concatenate([rigid, face])
    regions = [RIGID] * len(rigid) + list(regions)
    marker_names = _marker_names(vertices, regions, rig.neutral[:, 0])

    # capture every take: actor's markers in the head frame (mm), head motion, noise
    scale = MM_PER_UNIT.get(rig.units, 1.0)
    G = rig.driver(names)
    base = rig.identity(coefficients)[vertices] * scale
    d = perturb_deltas(actor_deltas[:, vertices] * scale, knobs.actor_perturbation, knobs.seed)
    pivot = np.array([0.0, np.percentile(rig.neutral[:, 1], 10), np.median(rig.neutral[:, 2])]) * scale
    takes = {}
    for take, w in truth.items():
        head = base + np.einsum("tb,bmi->tmi", w @ G, d)
        R, t = _head_motion(rng, len(w), knobs.rate, knobs.head_rotation_deg, knobs.head_translation_mm)
        takes[take] = add_noise(rng, np.einsum("tij,tmj->tmi", R, head - pivot) + t[:, None], knobs.noise_mm)

    # labelled frames: blocks per take, train poses from the train blocks (or the facs take)
    rows: list[tuple[str, int, str]] = [("facs", f, "train") for f in facs_frames]
    guard = round(knobs.guard_seconds * knobs.rate)
    pattern = ("val", "test") if knobs.train_poses == "facs" else PATTERN
    clips = [t for t in truth if t != "facs"]
    split = {take: _blocks(rng, len(truth[take]), knobs.rate, knobs.block_seconds, pattern) for take in clips}
    pools = {s: [(take, f) for take in clips for f in _eligible(split[take], s, guard)] for s in SPLITS}
    if knobs.train_poses != "facs":
        stacked = np.concatenate([truth[take] for take in clips])
        offset = np.cumsum([0] + [len(truth[take]) for take in clips])
        flat = np.array([offset[clips.index(take)] + f for take, f in pools["train"]], dtype=int)
        if not len(flat):
            raise RetargetError(
                "data.block_seconds", f"no training frames: takes too short for blocks of {knobs.block_seconds} s"
            )
        for g in _train_frames(stacked, flat, knobs.n_train, knobs.train_poses):
            k = int(np.searchsorted(offset, g, side="right") - 1)
            rows.append((clips[k], int(g - offset[k]), "train"))
    for s, k in (("val", knobs.n_val_frames), ("test", knobs.n_test_frames)):
        picks = pools[s]
        rows += [(*picks[i], s) for i in _spread(np.arange(len(picks)), k)]

    weights = np.array([truth[take][f] for take, f, _ in rows])
    labels = label_table(rng, rows, weights, names, knobs.label_noise)
    occlude(
        rng, takes, labelled_frames(labels), list(range(len(rigid))), knobs.gap_rate, knobs.rate, knobs.max_gap_frames
    )

    character = (G @ rig.deltas[:, vertices].reshape(len(rig.deltas), -1)).reshape(len(names), len(vertices), 3)
    session = CaptureSession(
        marker_names=marker_names,
        rigid_markers=marker_names[: len(rigid)],
        marker_regions=dict(zip(marker_names, regions, strict=True)),
        shape_names=names,
        shape_regions={s: shape_region(s) for s in names},
        takes=takes,
        labels=labels,
        rate=float(knobs.rate),
        units="mm",
        name=f"rig-{rig.name}-{knobs.seed}",
        meta={
            "generator": "retarget_lab.data.rig_session.make_rig_session",
            "knobs": knobs.recorded(),
            "truth": truth,  # take -> (T, S) weights of every frame (the target's animation)
            "forward": {"neutral": rig.neutral[vertices] * scale, "deltas": character * scale},
            "rig": rig.name,
            "marker_vertices": vertices.tolist(),  # rig vertex of every marker, in marker order
            "identity": coefficients.tolist(),
            "expressiveness": gain,
            "splits": {take: s.tolist() for take, s in split.items()},  # split of every frame's block
            "seconds": time.perf_counter() - started,
        },
    )
    return session.validate()


def perturb_deltas(deltas: np.ndarray, amount: float, seed: int) -> np.ndarray:
    """The actor's own deltas (B, M, 3): per shape a gain 1 + amount a_b, per vertex amount |delta| e_bv added
    (a, e standard normal, from a stream of their own so that amount 0 draws nothing and changes nothing)."""
    if amount == 0:
        return deltas
    rng = np.random.default_rng([seed, 28])
    gain = 1.0 + amount * rng.standard_normal(len(deltas))
    size = np.linalg.norm(deltas, axis=-1, keepdims=True)
    return deltas * gain[:, None, None] + amount * size * rng.standard_normal(deltas.shape)


def load_rig_session(rig: str | Path, curves: str | Path | list, seed: int = 0, **knobs) -> CaptureSession:
    """make_rig_session from names or files: `rig` the packed "ict" rig (retarget_lab.data.rig_asset), an OBJ rig
    folder or "procedural"; `curves` the packed take "alex_rom_3" or Live Link Face CSVs, one or a list (one
    take each, named by the file stem). Relative paths are relative to the working directory (the project root
    for `retarget-lab`, which does not change directory)."""
    from retarget_lab.data.rig_asset import PACKED_RIGS, PACKED_TAKES, load_packed_rig, load_packed_take

    if str(rig) == "procedural":
        target = procedural_face_rig(ARKIT_SHAPES)
    elif str(rig) in PACKED_RIGS:
        target = load_packed_rig(str(rig))
    else:
        folder = Path(rig)
        if not folder.is_dir():
            raise RetargetError("data.rig", f"rig folder not found: {folder} (relative to {Path.cwd()})")
        target = load_obj_rig(folder)
    takes: dict = {}
    for p in [curves] if isinstance(curves, (str, Path)) else list(curves):
        if str(p) in PACKED_TAKES:
            takes[str(p)] = load_packed_take(str(p))
        elif Path(p).is_file():
            takes[Path(p).stem] = Path(p)
        else:
            raise RetargetError("data.curves", f"curves file not found: {p} (relative to {Path.cwd()})")
    return make_rig_session(target, takes, seed=seed, **knobs)


load_rig_session.forwards_to = make_rig_session  # its **knobs: the app names an unknown data.* key
