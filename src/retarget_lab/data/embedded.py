"""The embedded capture session: a virtual actor, captured and labelled, generated in about a second.

`make_session()` builds the default data of the project, shaped like the paper's (Costigan et al. 2014):
59 facial markers (7 rigid) at 120 Hz, 33 labelled FACS training poses, 6 dialogue clips of the paper's
lengths with 9 labelled test frames, plus validation frames for hyper-parameter selection.

How a frame is made, top to bottom:
1. A FACS action-unit (AU) timeline: intensities in [0, 1] per frame (poses ramp in and out; clips mix an
   emotion, speech-like jaw and lip motion at 3-6 syllables per second, brow emphasis and blinks).
2. The face model turns AU intensities into marker positions in the head frame, non-linearly:
   - muscles (Waters-style linear muscles): each pulls the skin towards its bony attachment with a compact
     fall-off around its centre, with saturating activation tanh(k a) / tanh(k);
   - the skin cannot stretch without limit: the summed displacement of a marker is softly capped;
   - the jaw is a rotation about the hinge (plus thrust / sideways shift), blended into the markers by a
     per-marker jaw weight (lower lip and chin follow fully, mouth corners by half) and applied after the
     muscles, so a smile is carried along by an opening jaw rather than added to it;
   - eyelid markers slide on a sphere around the eyeball: the AUs set lid angles; closures combine as
     1 - prod(1 - c_i) and the upper lid stops at the lower one, so a blink is partly hidden by a squint.
3. The "artist" labels: blendshape weights from the AUs through shapes.FACS_TO_ARKIT (linear, clipped), plus
   labelling noise on the shapes in use. Markers -> weights is therefore a non-linear inverse problem.
4. Capture (the steps of `retarget_lab.data.capture`, shared with the rig session): smooth rigid head motion,
   a new stance per take, marker noise, occlusion gaps (NaN runs) in non-rigid and rigid markers (at least 3
   of the 7 rigid stay visible). Labelled frames stay gap-free.

Coordinates of the head frame, in mm: x towards the actor's left, y up, z out of the face; the world has y up
and the head about 1.6 m above the floor.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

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
    is_int,
    is_num,
    keyword_signature,
    knob,
    label_table,
    labelled_frames,
    occlude,
)
from retarget_lab.pipeline.session import RIGID, CaptureSession
from retarget_lab.pipeline.shapes import ARKIT_SHAPES, FACS_TO_ARKIT, SHAPE_REGIONS

# ------------------------------------------------------------------------------------------- the actor
# name, region, rest position (x > 0 is the actor's left; mirrored to the right side), jaw weight.
# Eyelid markers have no fixed position: they sit on the lid sphere (see LIDS).
_MARKERS: list[tuple[str, str, tuple[float, float, float] | None, float]] = [
    ("HeadFrontLeft", RIGID, (35, 85, 70), 0), ("HeadBackLeft", RIGID, (50, 90, -40), 0),
    ("LTemple", RIGID, (66, 15, 35), 0), ("NoseBridge", RIGID, (0, 5, 82), 0),
    ("MidForehead", "upper", (0, 55, 85), 0), ("LForehead", "upper", (22, 52, 83), 0),
    ("LForeheadOuter", "upper", (45, 48, 72), 0), ("LForeheadLow", "upper", (18, 36, 86), 0),
    ("Glabella", "upper", (0, 22, 88), 0), ("LBrowInner", "upper", (13, 20, 87), 0),
    ("LBrowMid", "upper", (30, 24, 84), 0), ("LBrowOuter", "upper", (47, 20, 74), 0),
    ("LUpperLid", "eyes", None, 0), ("LUpperLidOuter", "eyes", None, 0), ("LLowerLid", "eyes", None, 0),
    ("LEyeInner", "eyes", (18, 0, 69), 0), ("LEyeOuter", "eyes", (48, 1, 62), 0),
    ("LUnderEye", "eyes", (32, -15, 70), 0),
    ("NoseTip", "lower", (0, -22, 102), 0), ("LNostril", "lower", (13, -30, 88), 0),
    ("LCheekUpper", "lower", (44, -20, 67), 0.05), ("LCheek", "lower", (40, -36, 72), 0.12),
    ("LNasolabial", "lower", (22, -42, 86), 0.08), ("LCheekLower", "lower", (40, -58, 64), 0.4),
    ("LJaw", "lower", (55, -68, 30), 0.9), ("LJawFront", "lower", (32, -84, 66), 1),
    ("UpperLipCentre", "lower", (0, -49, 95), 0.05), ("LUpperLip", "lower", (11, -50, 92), 0.05),
    ("MouthCornerL", "lower", (25, -57, 84), 0.45),
    ("LowerLipCentre", "lower", (0, -64, 93), 0.95), ("LLowerLip", "lower", (11, -63, 90), 0.95),
    ("Chin", "lower", (0, -86, 86), 1), ("LChin", "lower", (15, -82, 81), 1),
]  # fmt: skip

EYE_CENTRE = (32.0, 0.0, 60.0)  # left eyeball centre
LID_RADIUS = 13.0  # eyeball radius plus lid thickness
# eyelid marker -> (which lid, azimuth in degrees towards the outer corner)
LIDS = {"LUpperLid": ("upper", 0.0), "LUpperLidOuter": ("upper", 35.0), "LLowerLid": ("lower", 0.0)}
UPPER_LID_DEG, LOWER_LID_DEG, LIDS_MEET_DEG = 32.0, -28.0, -24.0  # elevations: open, open, closed

JAW_HINGE = (0.0, -12.0, 5.0)  # the jaw rotates about the x axis through this point
JAW_MAX_DEG = 20.0  # about 35 mm at the chin
SKIN_LIMIT_MM = 18.0  # soft cap on the summed muscle displacement of one marker
SATURATION = 1.5  # k in tanh(k a) / tanh(k)
SKIN_SIGMA_MM, SKIN_COUPLING = 20.0, 0.4  # skin is one sheet: markers drag their neighbours along

# Muscles: AU, centre of influence, bony attachment it pulls towards, radius of influence, gain in mm
# (negative pushes away: the cheek puff inflates). Rows with x > 0 are mirrored to the right side.
_MUSCLES: list[tuple[int, tuple[float, float, float], tuple[float, float, float], float, float]] = [
    (1, (14, 34, 86), (15, 120, 60), 34, 10),  # frontalis, medial: inner brow and forehead up
    (2, (42, 34, 76), (45, 120, 40), 32, 10),  # frontalis, lateral: outer brow and forehead up
    (4, (17, 22, 86), (4, 6, 80), 26, 7),  # corrugator: brows down and together
    (6, (40, -14, 67), (40, 25, 60), 26, 7),  # orbicularis oculi, orbital: cheek up, crow's feet
    (7, (32, -10, 69), (20, -2, 68), 14, 2),  # orbicularis oculi, palpebral: under-eye tightens
    (8, (0, -50, 95), (0, -58, 84), 16, 4), (8, (0, -63, 93), (0, -56, 84), 16, 5),  # lips together, in
    (9, (12, -28, 88), (10, 8, 82), 22, 6), (9, (0, 20, 88), (0, 0, 82), 20, 4),  # nose wrinkler, procerus
    (10, (12, -48, 91), (20, -15, 78), 20, 6),  # levator labii superioris: upper lip up
    (11, (22, -42, 86), (38, -15, 72), 18, 4),  # zygomaticus minor: nasolabial fold deepens
    (12, (25, -56, 84), (58, -10, 48), 26, 13),  # zygomaticus major: lip corner up and back
    (13, (40, -48, 70), (20, -50, 50), 28, -6),  # cheek puffer: cheeks out
    (33, (40, -48, 70), (20, -50, 50), 28, -9),  # cheek blow: more so
    (14, (25, -57, 84), (42, -55, 55), 16, 5),  # buccinator: corner in and back, dimple
    (15, (26, -60, 83), (36, -98, 64), 18, 8),  # depressor anguli oris: corner down
    (16, (10, -64, 90), (20, -92, 78), 18, 6),  # depressor labii inferioris: lower lip down
    (17, (0, -82, 86), (0, -58, 96), 22, 5),  # mentalis: chin and lower lip up
    (18, (0, -56, 92), (0, -56, 115), 24, 9),  # orbicularis oris: pucker forward and in
    (20, (25, -58, 84), (68, -62, 40), 18, 8),  # risorius: lips stretched sideways
    (22, (0, -49, 94), (0, -34, 116), 16, 6), (22, (0, -64, 92), (0, -80, 116), 16, 6),  # funnel
    (23, (25, -57, 84), (0, -57, 90), 14, 4), (23, (0, -56, 94), (0, -57, 88), 16, 2),  # lip tightener
    (24, (0, -49, 95), (0, -57, 88), 18, 3), (24, (0, -64, 93), (0, -57, 88), 18, 4),  # lip pressor
    (25, (0, -49, 95), (0, -20, 95), 18, 3), (25, (0, -64, 93), (0, -95, 90), 18, 4),  # lips part
    (27, (25, -58, 84), (40, -92, 60), 18, 4),  # mouth stretch: corners down when wide open
    (28, (0, -49, 95), (0, -55, 78), 16, 5), (28, (0, -64, 93), (0, -58, 78), 16, 5),  # lip suck
]  # fmt: skip

AUS: list[int] = sorted(FACS_TO_ARKIT)
_AU = {au: i for i, au in enumerate(AUS)}
# (AUs, shapes): weights of each AU at full intensity
AU_TO_SHAPES = np.array([[FACS_TO_ARKIT[au].get(s, 0.0) for s in ARKIT_SHAPES] for au in AUS])


def arkit_weights(au: np.ndarray) -> np.ndarray:
    """Blendshape weights (..., 51) of AU intensities (..., len(AUS)): the artist's linear rule, clipped."""
    return np.clip(au @ AU_TO_SHAPES, 0.0, 1.0)


def _mirror(name: str) -> str:
    if "Left" in name:
        return name.replace("Left", "Right")
    if name.endswith("L"):
        return name[:-1] + "R"
    return "R" + name[1:]  # LBrowInner -> RBrowInner


@dataclass
class Actor:
    """One actor's face, ready to be driven: everything the face model needs, in the head frame."""

    names: list[str]
    regions: list[str]
    rest: np.ndarray  # (M, 3) neutral marker positions
    jaw: np.ndarray  # (M,) how much each marker follows the jaw
    fields: np.ndarray  # (K, M, 3) displacement of every marker by every muscle at full activation
    muscle_au: np.ndarray  # (K,) column in the AU matrix of each muscle
    lid_index: np.ndarray  # markers that ride on an eyelid
    lid_upper: np.ndarray  # per lid marker: upper lid?
    lid_azimuth: np.ndarray  # per lid marker: azimuth in radians, positive towards the actor's left
    lid_centre: np.ndarray  # per lid marker: its eyeball centre
    lid_radius: float
    hinge: np.ndarray
    jaw_deviation: float  # mm sideways at full opening: jaws rarely open straight
    temples: np.ndarray  # the rigid temple markers, which bulge a little when the jaw works
    placement: np.ndarray  # (M, 3) where this actor's markers were stuck, relative to the nominal layout


def make_actor(rng: np.random.Generator, identity_jitter: float = 0.03) -> Actor:
    """The marker layout on a face whose size varies by `identity_jitter` (relative std per axis)."""
    rows = []
    for name, region, pos, jaw in _MARKERS:
        rows.append((name, region, pos, jaw, 1.0))
        if (pos is not None and pos[0] > 0) or name in LIDS:
            rows.append((_mirror(name), region, None if pos is None else (-pos[0], *pos[1:]), jaw, -1.0))
    order = [RIGID, "upper", "eyes", "lower"]
    rows.sort(key=lambda r: order.index(r[1]))  # stable: left before right within a region
    names = [r[0] for r in rows]
    scale = 1.0 + identity_jitter * rng.standard_normal(3)  # wider, taller, deeper faces
    placement = rng.normal(0.0, 40.0 * identity_jitter, (len(rows), 3))  # markers never go on twice alike

    lid_index = np.array([i for i, r in enumerate(rows) if r[2] is None])
    lid_side = np.array([rows[i][4] for i in lid_index])
    lid_key = [names[i] if lid_side[k] > 0 else "L" + names[i][1:] for k, i in enumerate(lid_index)]
    lid_upper = np.array([LIDS[n][0] == "upper" for n in lid_key])
    lid_azimuth = np.radians([LIDS[n][1] for n in lid_key]) * lid_side
    lid_centre = np.array(EYE_CENTRE) * np.c_[lid_side, np.ones((len(lid_side), 2))] * scale
    lid_radius = LID_RADIUS * scale.mean()

    rest = np.array([r[2] if r[2] is not None else (0, 0, 0) for r in rows], dtype=float) * scale
    rest[lid_index] = _lids(
        np.radians([UPPER_LID_DEG]),
        np.radians([LOWER_LID_DEG]),
        np.zeros(1),
        lid_upper,
        lid_azimuth,
        lid_centre,
        lid_radius,
    )[0]

    # muscle fields at the rest pose: pull towards the attachment, compact fall-off (1 - d^2/r^2)^2.
    # No face is symmetric: each muscle's strength differs a little between the sides (4 x identity_jitter).
    muscles = list(_MUSCLES)
    muscles += [(au, (-c[0], *c[1:]), (-p[0], *p[1:]), r, g) for au, c, p, r, g in _MUSCLES if c[0] > 0]
    strength = 1.0 + 4.0 * identity_jitter * rng.standard_normal(len(muscles))
    skin = np.array([r[1] != RIGID and r[2] is not None for r in rows])
    fields = np.zeros((len(muscles), len(rows), 3))
    for k, (_, c, p, r, g) in enumerate(muscles):
        c, p = np.array(c) * scale, np.array(p) * scale
        towards = p - rest
        towards /= np.linalg.norm(towards, axis=1, keepdims=True)
        falloff = np.clip(1.0 - np.sum((rest - c) ** 2, axis=1) / r**2, 0.0, None) ** 2
        fields[k] = g * strength[k] * (falloff * skin)[:, None] * towards
    # the skin is one sheet: each marker also moves with its neighbours (Gaussian-weighted mean of theirs)
    near = np.exp(-np.sum((rest[:, None] - rest[None]) ** 2, axis=-1) / (2 * SKIN_SIGMA_MM**2))
    near *= np.outer(skin, skin) * (1.0 - np.eye(len(rows)))
    near /= np.maximum(near.sum(axis=1, keepdims=True), 1e-12)
    dragged = np.einsum("mn,knd->kmd", near, fields)
    fields = (1.0 - SKIN_COUPLING * skin[:, None]) * fields + SKIN_COUPLING * dragged
    return Actor(
        names=names,
        regions=[r[1] for r in rows],
        rest=rest,
        jaw=np.array([r[3] for r in rows], dtype=float),
        fields=fields,
        muscle_au=np.array([_AU[m[0]] for m in muscles]),
        lid_index=lid_index,
        lid_upper=lid_upper,
        lid_azimuth=lid_azimuth,
        lid_centre=lid_centre,
        lid_radius=lid_radius,
        hinge=np.array(JAW_HINGE) * scale,
        jaw_deviation=float(rng.normal(0.0, 50.0 * identity_jitter)),
        temples=np.array([names.index("LTemple"), names.index("RTemple")]),
        placement=placement,
    )


# ------------------------------------------------------------------------------------------- the face model
def saturate(a: np.ndarray) -> np.ndarray:
    """Muscle response to activation: 0 -> 0, 1 -> 1, steep at first (0.5 gives 0.70, not 0.5)."""
    return np.tanh(SATURATION * a) / np.tanh(SATURATION)


def _union(*parts: np.ndarray) -> np.ndarray:
    """Combine partial closures like probabilities: two half closures close 75%, never more than 100%."""
    return 1.0 - np.prod([1.0 - np.clip(p, 0.0, 1.0) for p in parts], axis=0)


def _lids(up, low, gaze_x, upper, azimuth, centre, radius) -> np.ndarray:
    """Lid marker positions (T, L, 3) from lid elevations up, low (T,) and horizontal gaze (T,), radians."""
    elevation = np.where(upper, up[:, None], low[:, None])
    az = azimuth + gaze_x[:, None]
    ring = np.stack([np.sin(az) * np.cos(elevation), np.sin(elevation), np.cos(az) * np.cos(elevation)], -1)
    return centre + radius * ring


def _rot_x(angle: np.ndarray) -> np.ndarray:
    c, s, o, z = np.cos(angle), np.sin(angle), np.ones_like(angle), np.zeros_like(angle)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _rot_y(angle: np.ndarray) -> np.ndarray:
    c, s, o, z = np.cos(angle), np.sin(angle), np.ones_like(angle), np.zeros_like(angle)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _rot_z(angle: np.ndarray) -> np.ndarray:
    c, s, o, z = np.cos(angle), np.sin(angle), np.ones_like(angle), np.zeros_like(angle)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def face(actor: Actor, au: np.ndarray) -> np.ndarray:
    """Marker positions (T, M, 3) in the head frame for AU intensities (T, len(AUS)). Noise-free."""
    a = {n: au[:, i] for n, i in _AU.items()}

    # 1. muscles: saturating activations times the precomputed fields, then the skin's soft stretch limit
    u = np.einsum("tk,kmd->tmd", saturate(au[:, actor.muscle_au]), actor.fields)
    u /= np.sqrt(1.0 + np.sum(u**2, axis=-1, keepdims=True) / SKIN_LIMIT_MM**2)
    x = actor.rest + u

    # 2. jaw: rotate the muscle-displaced points about the hinge, shift for thrust / sideways, blend by weight
    drive = 0.55 * a[26] + a[27] + 0.12 * a[25]
    theta = np.radians(JAW_MAX_DEG) * saturate(np.clip(drive, 0.0, 1.0))
    side = 6.0 * saturate(a[30]) + actor.jaw_deviation * theta / np.radians(JAW_MAX_DEG)
    shift = np.stack([side, np.zeros_like(theta), 5.0 * saturate(a[29])], -1)
    jawed = np.einsum("tij,tmj->tmi", _rot_x(theta), x - actor.hinge) + actor.hinge + shift[:, None]
    x = x + actor.jaw[:, None] * (jawed - x)
    bulge = 0.5 * saturate(np.clip(drive, 0.0, 1.0))  # temporalis: the "rigid" temples are not quite rigid
    x[:, actor.temples, 0] += np.sign(actor.rest[actor.temples, 0]) * bulge[:, None]

    # 3. eyelids on the eyeball sphere. Upper lid: raised by AU5, lowered a little by the brows, follows gaze;
    # partial closures combine; the lower lid is raised by squints; the upper lid cannot pass the lower one.
    gaze_y, gaze_x = np.radians(10.0) * (a[63] - a[64]), np.radians(5.0) * (a[61] - a[62])
    up_open = np.radians(UPPER_LID_DEG) + np.radians(14.0) * saturate(a[5]) - np.radians(5.0) * a[4] + gaze_y
    close = _union(0.3 * a[41], 0.6 * a[42], a[43], a[45], 0.15 * a[7], 0.35 * a[44], 0.1 * a[6])
    meet = np.radians(LIDS_MEET_DEG)
    up = meet + (up_open - meet) * (1.0 - close)
    raise_low = _union(0.45 * a[7], 0.55 * a[44], 0.3 * a[6], 0.2 * a[42])
    low = np.radians(LOWER_LID_DEG) + (meet + np.radians(6.0) - np.radians(LOWER_LID_DEG)) * raise_low
    low = low + 0.4 * gaze_y
    up = 0.5 * (up + low + np.sqrt((up - low) ** 2 + np.radians(2.0) ** 2))  # smooth max(up, low)
    x[:, actor.lid_index] = _lids(
        up, low, gaze_x, actor.lid_upper, actor.lid_azimuth, actor.lid_centre, actor.lid_radius
    )
    return x + actor.placement


# ------------------------------------------------------------------------------------------ what is performed
# The training poses in order: the paper's AUs (0-9, 12-15, 18-27, 41-44) and combinations, 33 in all.
# FACS has no AU3; AU19 (tongue show) and AU21 (neck tightener) have neither markers nor blendshapes here;
# that leaves 25 AUs + 8 combinations = the paper's 33. n_poses > 33 goes on with the extras (more AUs and
# emotions), then random combinations of 2-3 of the paper's AUs.
PAPER_POSES: list[tuple[int, ...]] = [
    (0,), (1,), (2,), (4,), (5,), (6,), (7,), (8,), (9,), (12,), (13,), (14,), (15,),
    (18,), (20,), (22,), (23,), (24,), (25,), (26,), (27,), (41,), (42,), (43,), (44,),
    (1, 2), (1, 4), (1, 6), (4, 5), (6, 7), (9, 7), (9, 25), (12, 26),
]  # fmt: skip
EXTRA_POSES: list[tuple[int, ...]] = [
    (10,), (11,), (16,), (17,), (28,), (29,), (30,), (33,), (45,), (61,), (62,), (63,), (64,),
    (6, 12), (1, 2, 5, 26), (4, 5, 7, 23), (1, 4, 15), (1, 2, 4, 5, 20, 26), (9, 10, 17), (12, 25, 26),
    (18, 26),
]  # fmt: skip
POSE_SECONDS = (0.2, 0.4, 0.2)  # neutral, rise (and fall), apex hold

# The test clips (table 1 of the paper): take name, seconds, sentences, emotion AUs at full expression
CLIPS: list[tuple[str, float, int, dict[int, float]]] = [
    ("neutral", 8, 3, {}),
    ("anger", 9, 3, {4: 0.7, 5: 0.25, 7: 0.5, 9: 0.2, 23: 0.4}),
    ("fear", 8, 3, {1: 0.6, 2: 0.45, 4: 0.35, 5: 0.6, 20: 0.45}),
    ("sad", 10, 3, {1: 0.6, 4: 0.45, 15: 0.55, 41: 0.3}),
    ("happy", 10, 3, {6: 0.6, 12: 0.75, 25: 0.15}),
    ("monologue", 11, 5, {1: 0.3, 2: 0.25, 6: 0.3, 12: 0.4, 14: 0.25}),
]
SPEECH_AUS = (18, 20, 22, 24, 25, 26)


def _bump(t: np.ndarray, centre: float, half_width: float) -> np.ndarray:
    """Raised cosine: 1 at centre, 0 beyond half_width, smooth."""
    inside = np.abs(t - centre) < half_width
    return np.where(inside, 0.5 + 0.5 * np.cos(np.pi * (t - centre) / half_width), 0.0)


def _pose_list(rng: np.random.Generator, n: int) -> list[tuple[int, ...]]:
    poses = (PAPER_POSES + EXTRA_POSES)[:n]
    singles = [p[0] for p in PAPER_POSES if len(p) == 1 and p[0] != 0]
    while len(poses) < n:
        k = int(rng.integers(2, 4))
        poses.append(tuple(sorted(int(au) for au in rng.choice(singles, k, replace=False))))
    return poses


def _facs_take(rng: np.random.Generator, poses: list[tuple[int, ...]], rate: float):
    """AU timeline (T, A) of the pose take, apex frames, apex intensities (n, A)."""
    n0, n1, n2 = (max(1, round(s * rate)) for s in POSE_SECONDS)
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, n1 + 1) / n1)  # smooth neutral -> apex
    envelope = np.concatenate([np.zeros(n0), ramp, np.ones(n2), 1.0 - ramp])
    apex = np.zeros((len(poses), len(AUS)))
    for i, pose in enumerate(poses):
        low = 0.85 if i < len(PAPER_POSES) + len(EXTRA_POSES) else 0.4  # the actor's apex; random combos vary
        for au in pose:
            apex[i, _AU[au]] = rng.uniform(low, 1.0)
    au = np.concatenate([envelope[:, None] * apex[i] for i in range(len(poses))])
    frames = np.arange(len(poses)) * len(envelope) + n0 + n1 + n2 // 2
    return au, frames, apex


def _clip_take(
    rng: np.random.Generator, seconds: float, sentences: int, emotion: dict[int, float], rate: float
) -> np.ndarray:
    """AU timeline (T, A) of a dialogue clip: emotion + speech + brow emphasis + blinks."""
    t = np.arange(round(seconds * rate)) / rate
    au = np.zeros((len(t), len(AUS)))
    onset = np.clip(t / 0.6, 0.0, 1.0)
    for n, level in emotion.items():  # each emotion AU waxes and wanes slowly around its level
        f, phase = rng.uniform(0.1, 0.3), rng.uniform(0, 2 * np.pi)
        au[:, _AU[n]] += level * onset * (0.8 + 0.2 * np.sin(2 * np.pi * f * t + phase))

    edges = np.linspace(0.4, seconds - 0.3, sentences + 1)
    ends = edges[1:] - rng.uniform(0.3, 0.6, sentences)  # each sentence, then a pause
    for s0, s1 in zip(edges[:-1], ends, strict=True):
        tc = s0
        while tc < s1:  # syllables at 3-6 per second: jaw and lips open, some rounded, spread or bilabial
            dt = 1.0 / rng.uniform(3.0, 6.0)
            syllable = _bump(t, tc, 0.6 * dt)
            au[:, _AU[26]] += rng.uniform(0.15, 0.7) * syllable
            au[:, _AU[25]] += rng.uniform(0.3, 0.9) * syllable
            kind = rng.integers(4)
            if kind == 1:
                au[:, _AU[int(rng.choice([18, 22]))]] += rng.uniform(0.3, 0.8) * syllable
            elif kind == 2:
                au[:, _AU[20]] += rng.uniform(0.2, 0.6) * syllable
            elif kind == 3:
                au[:, _AU[24]] += rng.uniform(0.3, 0.7) * _bump(t, tc - 0.45 * dt, 0.3 * dt)
            tc += dt
        for _ in range(rng.integers(1, 3)):  # emphasis: brows up (or down in anger)
            brows = (4,) if 4 in emotion and 1 not in emotion else (1, 2)
            bump = rng.uniform(0.3, 0.7) * _bump(t, rng.uniform(s0, s1), rng.uniform(0.25, 0.45))
            for n in brows:
                au[:, _AU[n]] += bump

    blink, tb = np.zeros_like(t), rng.uniform(0.5, 2.0)
    while tb < seconds:  # blinks every 2-6 s, ~150 ms: 50 ms closing, 100 ms opening
        shape = np.where(t < tb, _bump(t, tb, 0.05), _bump(t, tb, 0.10))
        blink = np.maximum(blink, rng.uniform(0.85, 1.0) * shape)
        tb += rng.uniform(2.0, 6.0)
    au[:, _AU[45]] = np.maximum(au[:, _AU[45]], blink)
    return np.clip(au, 0.0, 1.0)


# ------------------------------------------------------------------------------------------- capture
def _head_motion(rng: np.random.Generator, n: int, rate: float, degrees: float, mm: float):
    """Rotations (T, 3, 3) and translations (T, 3): sums of slow sinusoids, peaks <= degrees / mm."""
    t = np.arange(n) / rate

    def wander(amplitude: float) -> np.ndarray:  # (T, 3): per axis, three sinusoids summing to <= amplitude
        axes = []
        for _ in range(3):
            c = rng.dirichlet(np.ones(3)) * amplitude
            f, phase = rng.uniform(0.05, 0.5, 3), rng.uniform(0, 2 * np.pi, 3)
            axes.append(np.sin(2 * np.pi * f * t[:, None] + phase) @ c)
        return np.stack(axes, -1)

    angles, stance, translation = head_path(rng, wander, degrees, mm)
    yaw, pitch, roll = np.ascontiguousarray(np.radians(angles).T)  # contiguous rows: the same ufunc loops
    rotation = _rot_y(yaw + np.radians(stance)) @ _rot_x(pitch) @ _rot_z(roll)
    return rotation, translation


NECK = np.array([0.0, -100.0, -30.0])  # the head turns about the top of the neck


def _capture(
    rng: np.random.Generator, head: np.ndarray, rate: float, degrees: float, mm: float, noise: float
) -> np.ndarray:
    rotation, translation = _head_motion(rng, len(head), rate, degrees, mm)
    world = np.einsum("tij,tmj->tmi", rotation, head - NECK) + NECK + translation[:, None]
    return add_noise(rng, world, noise)


def _pick_frames(rng, truth, regions, clips, n, avoid, spacing, strict):
    """n labelled moments of the clips, round robin over them, `spacing` frames apart and from `avoid`."""
    picked, order = [], [clips[i] for i in rng.permutation(len(clips))]
    thresholds = {"upper": 0.2, "eyes": 0.25, "lower": 0.3}
    for k in range(n * 50):
        if len(picked) == n:
            break
        take = order[k % len(order)]
        w = truth[take]
        moving = np.stack([w[:, regions == r].max(axis=1) / thresholds[r] for r in thresholds], -1).clip(0, 1)
        score = moving.mean(axis=1) if strict else moving.max(axis=1)  # 1: every (any) region moves enough
        taken = [f for c, f in picked + avoid if c == take]
        free = np.array([f for f in range(10, len(w) - 10) if all(abs(f - g) >= spacing for g in taken)])
        if len(free):
            good = free[score[free] >= 1.0]
            picked.append((take, int(rng.choice(good)) if len(good) else int(free[np.argmax(score[free])])))
    return picked


# ------------------------------------------------------------------------------------------- the session
LABELLED_FRAMES = Rule(lambda v: is_int(v) and 0 <= v <= 60, "must be an integer in [0, 60]")


@dataclass(frozen=True)
class EmbeddedKnobs(Knobs):
    """The embedded session's knobs (conf/data/embedded.yaml), each typed once and checked on creation.

    seed: different seeds give a slightly different actor and a different performance.
    n_poses: training poses (take "facs"); the first 33 are the paper's, more adds extras then random combos.
    noise_mm: std of the per-coordinate marker noise. head_rotation_deg, head_translation_mm: peak rigid head
    motion within a take. gap_rate: occlusion gaps per second of capture, each 3..max_gap_frames long.
    label_noise: std of the artist's error on the blendshapes in use. n_val_frames, n_test_frames: labelled
    frames of the clips. rate: capture rate in Hz. identity_jitter: how much faces differ between seeds
    (relative size std per axis; markers are also placed 40 * identity_jitter mm differently).
    """

    seed: int = knob(0, SEED)
    n_poses: int = knob(33, integer_at_least(2))
    noise_mm: float = knob(0.2, NON_NEGATIVE)
    head_rotation_deg: float = knob(4.0, HEAD_DEGREES)
    head_translation_mm: float = knob(20.0, NON_NEGATIVE)
    gap_rate: float = knob(1.0, NON_NEGATIVE)
    max_gap_frames: int = knob(20, MAX_GAP_FRAMES)
    label_noise: float = knob(0.05, LABEL_NOISE)
    n_val_frames: int = knob(9, LABELLED_FRAMES)
    n_test_frames: int = knob(9, LABELLED_FRAMES)
    rate: float = knob(120.0, frame_rate(" (blinks last ~150 ms)"))
    identity_jitter: float = knob(0.03, Rule(lambda v: is_num(v) and 0 <= v <= 0.2, "must be a number in [0, 0.2]"))


def make_session(**knobs: Any) -> CaptureSession:
    """The embedded virtual capture session, deterministic for `seed`; the knobs are `EmbeddedKnobs`'."""
    return embedded_session(EmbeddedKnobs(**knobs))


make_session.__signature__ = keyword_signature(make_session, EmbeddedKnobs)  # type: ignore[attr-defined]


def embedded_session(knobs: EmbeddedKnobs) -> CaptureSession:
    """The embedded virtual capture session for checked knobs (`make_session` with keyword arguments)."""
    k = knobs
    started = time.perf_counter()
    rng = np.random.default_rng(k.seed)
    actor = make_actor(rng, k.identity_jitter)

    poses = _pose_list(rng, k.n_poses)
    au_facs, apex_frames, apex = _facs_take(rng, poses, k.rate)
    aus = {"facs": au_facs} | {name: _clip_take(rng, sec, n, emo, k.rate) for name, sec, n, emo in CLIPS}
    truth = {take: arkit_weights(a) for take, a in aus.items()}
    takes = {
        take: _capture(rng, face(actor, a), k.rate, k.head_rotation_deg, k.head_translation_mm, k.noise_mm)
        for take, a in aus.items()
    }

    clips = [c[0] for c in CLIPS]
    regions = np.array([SHAPE_REGIONS[s] for s in ARKIT_SHAPES])
    spacing = round(0.5 * k.rate)
    test = _pick_frames(rng, truth, regions, clips, k.n_test_frames, [], spacing, strict=True)
    val = _pick_frames(rng, truth, regions, clips, k.n_val_frames, test, round(0.3 * k.rate), strict=False)

    rows = [("facs", int(f), "train") for f in apex_frames]
    weights = [arkit_weights(a) for a in apex]
    for split, picks in (("val", val), ("test", test)):
        rows += [(take, f, split) for take, f in picks]
        weights += [truth[take][f] for take, f in picks]
    labels = label_table(rng, rows, np.array(weights), list(ARKIT_SHAPES), k.label_noise)

    rigid = [i for i, r in enumerate(actor.regions) if r == RIGID]
    occlude(rng, takes, labelled_frames(labels), rigid, k.gap_rate, k.rate, k.max_gap_frames)

    session = CaptureSession(
        marker_names=actor.names,
        rigid_markers=[n for n, r in zip(actor.names, actor.regions, strict=True) if r == RIGID],
        marker_regions=dict(zip(actor.names, actor.regions, strict=True)),
        shape_names=list(ARKIT_SHAPES),
        shape_regions=dict(SHAPE_REGIONS),
        takes=takes,
        labels=labels,
        rate=float(k.rate),
        units="mm",
        name=f"synthetic-{k.seed}",
        meta={
            "generator": "retarget_lab.data.embedded.make_session",
            "knobs": k.recorded(),
            "truth": truth,  # take -> (T, 51) noise-free weights of every frame
            "au": aus,  # take -> (T, len(aus)) FACS intensities of every frame
            "aus": list(AUS),
            "poses": ["+".join(map(str, p)) for p in poses],
            "seconds": time.perf_counter() - started,
        },
    )
    return session.validate()


def fresh_test_frames(
    seed: int,
    performance_seed: int,
    n_frames: int = 24,
    noise_mm: float = 0.2,
    head_rotation_deg: float = 4.0,
    head_translation_mm: float = 20.0,
    label_noise: float = 0.05,
    rate: float = 120.0,
    identity_jitter: float = 0.03,
) -> tuple[np.ndarray, np.ndarray]:
    """(markers (n, M, 3), labels (n, 51)): `n_frames` new test-like frames of `make_session(seed)`'s actor.

    The same actor (make_session draws it first from `seed`), a new performance of the same six clips drawn
    from `performance_seed`: new AU timelines, head motion, marker noise, test frames picked by the same rule
    as the session's (every region moving, 0.5 s apart, round robin over the clips) and the artist's labelling
    noise on them. A model fitted on the session, held fixed, is measured on these to know its expected MSE on
    frames like its labelled test frames (the estimand of the printed test interval: docs/reliability.md)."""
    actor = make_actor(np.random.default_rng(seed), identity_jitter)
    rng = np.random.default_rng([seed, performance_seed, 1])
    aus = {name: _clip_take(rng, sec, n, emo, rate) for name, sec, n, emo in CLIPS}
    truth = {take: arkit_weights(a) for take, a in aus.items()}
    regions = np.array([SHAPE_REGIONS[s] for s in ARKIT_SHAPES])
    picks = _pick_frames(rng, truth, regions, list(aus), n_frames, [], round(0.5 * rate), strict=True)
    markers = np.empty((len(picks), len(actor.names), 3))
    for take, au in aus.items():  # the capture as _capture's, the face model run on the picked frames only
        rows = [i for i, (t, _) in enumerate(picks) if t == take]
        frames = [picks[i][1] for i in rows]
        rotation, translation = _head_motion(rng, len(au), rate, head_rotation_deg, head_translation_mm)
        head = face(actor, au[frames])
        world = np.einsum("tij,tmj->tmi", rotation[frames], head - NECK) + NECK + translation[frames][:, None]
        markers[rows] = add_noise(rng, world, noise_mm)
    rows = [(take, f, "test") for take, f in picks]
    labels = label_table(rng, rows, np.array([truth[t][f] for t, f in picks]), list(ARKIT_SHAPES), label_noise)
    return markers, labels[list(ARKIT_SHAPES)].to_numpy()
