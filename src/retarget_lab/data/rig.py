"""Blendshape rigs: a neutral mesh plus one delta per blendshape, evaluated for many frames at once.

A rig is the *target* character of retargeting: weights in, vertex positions out,
`vertices = neutral + sum_b w_b * delta_b`. Two sources:
- `load_obj_rig(folder)`: a folder of OBJ files in the ICT-FaceKit layout — a neutral mesh plus one OBJ per
  blendshape with the same vertex order (full deformed positions; delta = shape - neutral), optionally
  identity modes `identity000.obj`, ... (neutral + a_k * (identity_k - neutral) is another person's face);
- `procedural_face_rig(names)`: a small analytic face with a plausible delta per ARKit blendshape, so that
  previews of the embedded session work without any external rig.

Names: a rig may call a shape `eyeBlink_L` (ICT) while weight curves say `eyeBlinkLeft` (ARKit lowerCamel);
`BlendshapeRig.driver(names)` builds the matrix that maps one naming onto the other, including ARKit's single
`browInnerUp` / `cheekPuff` driving both ICT halves.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.path import Path as MplPath
from scipy.spatial import ConvexHull

from retarget_lab.errors import RetargetError
from retarget_lab.io.obj import read_obj
from retarget_lab.pipeline.naming import NOT_HALVES, to_camel, to_ict
from retarget_lab.pipeline.reserved import check_names

NEUTRAL = "generic_neutral_mesh.obj"


@dataclass
class BlendshapeRig:
    neutral: np.ndarray  # (V, 3)
    deltas: np.ndarray  # (B, V, 3): shape_b - neutral
    shape_names: list[str]
    faces: list[tuple[int, ...]]  # polygons (0-based vertex indices), triangles and quads alike
    identities: np.ndarray | None = None  # (K, V, 3): identity_k - neutral
    units: str = "cm"
    name: str = "rig"
    face_colors: np.ndarray | None = None  # (F, 3) RGB in [0, 1] per face, for previews; None = skin
    meta: dict = field(default_factory=dict)  # landmarks, rigid vertices, source folder

    @property
    def n_vertices(self) -> int:
        return len(self.neutral)

    def evaluate(
        self, weights: np.ndarray, shape_names: list[str] | None = None, neutral: np.ndarray | None = None
    ) -> np.ndarray:
        """Vertices (n, V, 3) of weights (n, B), or (V, 3) of weights (B,).

        shape_names: what the weight columns are called, when not the rig's own names (see `driver`).
        neutral: another face to add the deltas to (an identity mix), default the rig's neutral.
        """
        w = np.asarray(weights, dtype=float)
        if shape_names is not None:
            w = w @ self.driver(shape_names)
        if w.shape[-1] != len(self.shape_names):
            raise RetargetError(f"rig {self.name!r}", f"expected {len(self.shape_names)} weights, got {w.shape[-1]}")
        base = self.neutral if neutral is None else neutral
        return base + np.einsum("...b,bvi->...vi", w, self.deltas)

    def face_mask(self) -> np.ndarray:
        """(V,) bool: the face proper, where markers go and previews look: inside the outline of the 68
        landmarks (jaw line and brows) raised to cover the forehead. All vertices without landmarks."""
        landmarks = self.meta.get("landmarks")
        if not landmarks or len(landmarks) != 68:
            return np.ones(self.n_vertices, dtype=bool)
        p = self.neutral[landmarks, :2]
        jaw, brows = p[:17], p[17:27]
        forehead = brows + [0.0, 0.3 * (brows[:, 1].mean() - jaw[:, 1].min())]
        hull = ConvexHull(np.concatenate([jaw, brows, forehead]))
        outline = MplPath(hull.points[hull.vertices])
        front = self.neutral[:, 2] > np.median(self.neutral[landmarks, 2]) - 0.5 * np.ptp(p[:, 0])
        return outline.contains_points(self.neutral[:, :2]) & front

    def identity(self, coefficients: np.ndarray) -> np.ndarray:
        """The neutral face of another person: neutral + sum_k a_k (identity_k - neutral)."""
        a = np.asarray(coefficients, dtype=float)
        if self.identities is None or not len(a):
            return self.neutral.copy()
        return self.neutral + np.einsum("k,kvi->vi", a, self.identities[: len(a)])

    def driver(self, names: list[str]) -> np.ndarray:
        """(len(names), B) matrix taking weights named `names` to this rig's weights.

        A name matches a rig shape as is, or through the other naming (`eyeBlinkLeft` <-> `eyeBlink_L`);
        a single shape drives both halves of a rig that splits it (`browInnerUp` -> `browInnerUp_L` and `_R`),
        two halves drive a single shape at half weight each. A row of zeros: the rig has no such shape.
        """
        index = {s: i for i, s in enumerate(self.shape_names)}
        G = np.zeros((len(names), len(self.shape_names)))
        for row, name in enumerate(names):
            for target, factor in _matches(name, index):
                G[row, index[target]] += factor
        return G


def _matches(name: str, index: dict[str, int]) -> list[tuple[str, float]]:
    camel = to_camel(name)
    for candidate in (name, camel, to_ict(camel)):
        if candidate in index:
            return [(candidate, 1.0)]
    if camel in NOT_HALVES:
        return []
    sides = [camel + "Left", camel + "Right"]
    for spelled in (sides, [to_ict(s) for s in sides]):  # a single shape drives both halves
        if all(s in index for s in spelled):
            return [(s, 1.0) for s in spelled]
    for side in ("Left", "Right"):  # a half drives the single shape at half weight
        if camel.endswith(side) and camel[: -len(side)] in index:
            return [(camel[: -len(side)], 0.5)]
    return []


# ------------------------------------------------------------------------------------------- OBJ rigs
def load_obj_rig(
    folder: str | Path, neutral: str = NEUTRAL, shapes: list[str] | None = None, identities: bool = True
) -> BlendshapeRig:
    """A rig from a folder of OBJs: `neutral` plus one `<shape>.obj` per blendshape, same vertex order.

    shapes: the blendshape file stems; default `vertex_indices.json["expressions"]` where that file exists
    (ICT-FaceKit), else every other OBJ in the folder. identities: load `identity*.obj` as identity modes.
    Every OBJ must have exactly as many vertices as the neutral.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise RetargetError(str(folder), "rig folder not found")
    base, polygons = read_obj(folder / neutral, faces=True)
    index_file = folder / "vertex_indices.json"
    info = _read_index(index_file) if index_file.exists() else {}
    id_files = sorted(folder.glob("identity*.obj")) if identities else []
    source = folder if shapes is not None else index_file if info.get("expressions") else None  # None: OBJ stems
    if shapes is None:
        shapes = info.get("expressions") or sorted(
            p.stem for p in folder.glob("*.obj") if p.name != neutral and not p.name.startswith("identity")
        )
    if not shapes:
        raise RetargetError(str(folder), "no blendshape OBJs besides the neutral")
    for s in shapes:  # data.reserved, naming where the name came from: the index file, the OBJ, or the caller
        check_names(str(source or folder / f"{s}.obj"), [s])

    def delta(path: Path) -> np.ndarray:
        v, _ = read_obj(path)
        if len(v) != len(base):
            raise RetargetError(str(path), f"has {len(v)} vertices, the neutral {neutral} has {len(base)}")
        return v - base

    deltas = np.stack([delta(folder / f"{s}.obj") for s in shapes])
    ids = np.stack([delta(p) for p in id_files]) if id_files else None
    n = len(base)
    meta = {"folder": str(folder), "identity_files": [p.name for p in id_files]}
    for key, name in (("idx_to_landmark_verts", "landmarks"), ("idx_to_rigid_verts", "rigid_vertices")):
        if key in info:  # the ICT files index the full head; the cut keeps indices below n valid
            meta[name] = [int(i) for i in info[key] if 0 <= int(i) < n]
    return BlendshapeRig(base, deltas, list(shapes), polygons, ids, units="cm", name=folder.name, meta=meta)


# ------------------------------------------------------------------------------------------- procedural face
# The procedural face, in cm like ICT: x towards the actor's left, y up, z out of the face. A grid on an
# ellipsoid, cut to an oval outline, with grid rows on the lid and lip lines so that a blink or an open mouth
# collapses / opens whole rows of faces.
EYE = (3.2, 2.4)  # left eye centre (x, y)
EYE_HALF = (1.4, 0.55)  # half width, half height of the eye opening
MOUTH_Y, MOUTH_HALF = -5.0, (2.3, 0.15)  # mouth line, half width and half gap between the lips
BROW_Y = 4.3


def _ground_grid() -> tuple[np.ndarray, np.ndarray]:
    xs = np.union1d(np.linspace(-7, 7, 29), [EYE[0] + d for d in (-1.4, -0.7, 0.7, 1.4)])
    xs = np.union1d(xs, -xs)
    ys = np.union1d(
        np.linspace(-9.5, 9.5, 33),
        [
            EYE[1] - EYE_HALF[1],
            EYE[1] + EYE_HALF[1],
            EYE[1],
            MOUTH_Y - MOUTH_HALF[1],
            MOUTH_Y + MOUTH_HALF[1],
        ],
    )
    return xs, ys


def _bump(p: np.ndarray, centre: tuple[float, float], radius: tuple[float, float]) -> np.ndarray:
    """Compact smooth fall-off (1 - d^2)^2 on an ellipse: exactly 0 outside, so far vertices stay rigid."""
    d2 = ((p[:, 0] - centre[0]) / radius[0]) ** 2 + ((p[:, 1] - centre[1]) / radius[1]) ** 2
    return np.clip(1 - d2, 0, None) ** 2


def _procedural_mesh() -> tuple[np.ndarray, list[tuple[int, ...]], np.ndarray]:
    xs, ys = _ground_grid()
    gx, gy = np.meshgrid(xs, ys)
    p = np.stack([gx.ravel(), gy.ravel()], -1)
    z = 9.0 * np.sqrt(np.clip(1 - (p[:, 0] / 8.5) ** 2 - (p[:, 1] / 12.0) ** 2, 0.05, None))
    z += 2.2 * _bump(p, (0, -1.0), (1.3, 3.2)) + 0.5 * _bump(p, (0, BROW_Y), (5.5, 1.0))
    z -= 0.6 * (_bump(p, EYE, (1.7, 1.0)) + _bump(p, (-EYE[0], EYE[1]), (1.7, 1.0)))
    verts = np.column_stack([p, z])
    nx = len(xs)
    quads = [
        (r * nx + c, r * nx + c + 1, (r + 1) * nx + c + 1, (r + 1) * nx + c)
        for r in range(len(ys) - 1)
        for c in range(nx - 1)
    ]
    quads = [q for q in quads if ((verts[list(q), 0] / 7.2) ** 2 + (verts[list(q), 1] / 9.6) ** 2).max() <= 1]
    used = np.unique(np.array(quads))
    remap = -np.ones(len(verts), dtype=int)
    remap[used] = np.arange(len(used))
    faces = [tuple(int(remap[i]) for i in q) for q in quads]
    verts = verts[used]

    centre = np.array([verts[list(f)].mean(0) for f in faces])
    colors = np.tile([0.93, 0.76, 0.64], (len(faces), 1))
    for sx in (1, -1):  # eye openings (white, dark iris) and brows
        e = ((centre[:, 0] - sx * EYE[0]) / EYE_HALF[0]) ** 2 + ((centre[:, 1] - EYE[1]) / EYE_HALF[1]) ** 2 < 1
        colors[e] = [0.97, 0.97, 0.97]
        colors[e & ((centre[:, 0] - sx * EYE[0]) ** 2 + (centre[:, 1] - EYE[1]) ** 2 < 0.45**2)] = [
            0.15,
            0.25,
            0.35,
        ]
        brow = (np.abs(centre[:, 1] - BROW_Y) < 0.35) & (np.abs(centre[:, 0] - sx * 3.0) < 2.0)
        colors[brow] = [0.35, 0.22, 0.15]
    mouth = np.abs(centre[:, 0]) < MOUTH_HALF[0]
    colors[mouth & (np.abs(centre[:, 1] - MOUTH_Y) < 0.6)] = [0.75, 0.38, 0.38]  # lips
    colors[mouth & (np.abs(centre[:, 1] - MOUTH_Y) < MOUTH_HALF[1])] = [0.25, 0.05, 0.08]  # between the lips
    return verts, faces, colors


def _procedural_delta(name: str, v: np.ndarray) -> np.ndarray | None:
    """Delta (V, 3) of one ARKit shape on the procedural face, None for a name it does not know."""
    name = to_camel(name)
    side, stem = 0.0, name
    for word, s in (("Left", 1.0), ("Right", -1.0)):
        if name.endswith(word):
            side, stem = s, name[: -len(word)]
    sx = side or 1.0
    eye = (sx * EYE[0], EYE[1])
    upper_lid = _bump(v, (eye[0], eye[1] + EYE_HALF[1]), (EYE_HALF[0] * 1.1, 0.5)) * (v[:, 1] > eye[1])
    lower_lid = _bump(v, (eye[0], eye[1] - EYE_HALF[1]), (EYE_HALF[0] * 1.1, 0.5)) * (v[:, 1] < eye[1])
    iris = _bump(v, eye, (0.7, 0.45))
    corner = (sx * MOUTH_HALF[0], MOUTH_Y)
    upper_lip = _bump(v, (0, MOUTH_Y + 0.3), (2.6, 0.9)) * (v[:, 1] > MOUTH_Y)
    lower_lip = _bump(v, (0, MOUTH_Y - 0.3), (2.6, 0.9)) * (v[:, 1] < MOUTH_Y)
    half = np.clip(0.5 + sx * v[:, 0] / 2.0, 0, 1) if side else 1.0  # the actor's side of the mouth
    jaw = np.clip((MOUTH_Y - v[:, 1]) / 4.0, 0, 1) * np.clip(1.2 - np.abs(v[:, 0]) / 6.0, 0, 1)
    jaw = jaw * (v[:, 1] < MOUTH_Y)
    lips = _bump(v, (0, MOUTH_Y), (2.8, 1.3))

    def move(w: np.ndarray, dx: float = 0.0, dy: float = 0.0, dz: float = 0.0) -> np.ndarray:
        return np.asarray(w, dtype=float)[:, None] * np.array([dx, dy, dz])

    brow = lambda x, r=1.6: _bump(v, (x, BROW_Y), (r, 1.4))  # noqa: E731
    lid_gap = 2 * EYE_HALF[1]
    table = {
        "browDown": lambda: move(brow(sx * 2.6, 2.2), dx=-sx * 0.2, dy=-0.55),
        "browInnerUp": lambda: move(brow(1.3) + brow(-1.3), dy=0.6),
        "browOuterUp": lambda: move(brow(sx * 4.0), dy=0.6),
        "cheekPuff": lambda: (
            move(_bump(v, (3.6, -3.6), (2.2, 2.2)), 0.4, 0, 0.8)
            + move(_bump(v, (-3.6, -3.6), (2.2, 2.2)), -0.4, 0, 0.8)
        ),
        "cheekSquint": lambda: move(_bump(v, (eye[0], eye[1] - 1.6), (2.0, 1.3)), dy=0.35) + move(lower_lid, dy=0.2),
        "eyeBlink": lambda: move(upper_lid, dy=-lid_gap, dz=0.1),
        "eyeLookDown": lambda: move(iris, dy=-0.3) + move(upper_lid, dy=-0.25),
        "eyeLookUp": lambda: move(iris, dy=0.25) + move(upper_lid, dy=0.15),
        "eyeLookIn": lambda: move(iris, dx=-sx * 0.45),
        "eyeLookOut": lambda: move(iris, dx=sx * 0.45),
        "eyeSquint": lambda: move(lower_lid, dy=0.3) + move(upper_lid, dy=-0.2),
        "eyeWide": lambda: move(upper_lid, dy=0.35),
        "jawOpen": lambda: move(jaw, dy=-1.8, dz=-0.5),
        "jawForward": lambda: move(jaw, dz=0.6),
        "jawLeft": lambda: move(jaw, dx=0.7),
        "jawRight": lambda: move(jaw, dx=-0.7),
        "mouthClose": lambda: move(upper_lip, dy=-0.1) + move(lower_lip, dy=0.25),
        "mouthDimple": lambda: move(_bump(v, corner, (1.2, 1.0)), dx=sx * 0.3, dz=-0.25),
        "mouthFrown": lambda: move(_bump(v, corner, (1.5, 1.2)), dy=-0.5),
        "mouthFunnel": lambda: move(lips, dz=0.5) + move(upper_lip, dy=0.15) + move(lower_lip, dy=-0.25),
        "mouthLeft": lambda: move(lips, dx=0.8),
        "mouthRight": lambda: move(lips, dx=-0.8),
        "mouthLowerDown": lambda: move(lower_lip * half, dy=-0.5),
        "mouthPress": lambda: move(lower_lip * half, dy=0.15, dz=-0.1) + move(upper_lip * half, dy=-0.05),
        "mouthPucker": lambda: move(lips, dz=0.7) + np.column_stack([-0.35 * lips * v[:, 0] / 2.3, 0 * lips, 0 * lips]),
        "mouthRollLower": lambda: move(lower_lip, dy=0.15, dz=-0.45),
        "mouthRollUpper": lambda: move(upper_lip, dy=-0.15, dz=-0.45),
        "mouthShrugLower": lambda: move(_bump(v, (0, -8.0), (2.5, 2.2)), dy=0.4, dz=0.2) + move(lower_lip, dy=0.15),
        "mouthShrugUpper": lambda: move(upper_lip, dy=0.3),
        "mouthSmile": lambda: move(_bump(v, corner, (1.8, 1.5)), dx=sx * 0.5, dy=0.7, dz=-0.1),
        "mouthStretch": lambda: move(_bump(v, corner, (1.8, 1.5)), dx=sx * 0.6, dy=-0.3),
        "mouthUpperUp": lambda: move(upper_lip * half, dy=0.45),
        "noseSneer": lambda: move(_bump(v, (sx * 1.1, 0.0), (1.0, 1.3)), dy=0.4, dz=0.05),
        "tongueOut": lambda: move(lower_lip, dy=-0.1, dz=0.1),
    }
    make = table.get(name) or table.get(stem)  # jawLeft is a shape of its own, eyeBlinkLeft a side of one
    return None if make is None else make()


def procedural_face_rig(shape_names: list[str]) -> BlendshapeRig:
    """A small analytic target face (about a thousand vertices, quads) with one delta per ARKit name.

    Unknown names raise a RetargetError. Three identity modes (wider face, longer face, bigger nose) let
    `make_rig_session` give the actor a different face from the target's.
    """
    verts, faces, colors = _procedural_mesh()
    deltas = []
    for name in shape_names:
        d = _procedural_delta(name, verts)
        if d is None:
            raise RetargetError("procedural_face_rig", f"no procedural blendshape for {name!r} (ARKit names only)")
        deltas.append(d)
    x, y = verts[:, 0], verts[:, 1]
    identities = np.stack(
        [
            np.column_stack([0.06 * x, 0 * y, 0 * y]),  # wider
            np.column_stack([0 * x, 0.05 * y, 0 * y]),  # longer
            np.column_stack([0 * x, 0 * y, 0.5 * _bump(verts, (0, -1.0), (1.3, 3.2))]),  # bigger nose
        ]
    )
    return BlendshapeRig(
        verts,
        np.stack(deltas),
        list(shape_names),
        faces,
        identities,
        units="cm",
        name="procedural",
        face_colors=colors,
    )


def _read_index(path: Path) -> dict:
    """vertex_indices.json of a rig folder, through the bounded reader; anything but a JSON object is one line."""
    from retarget_lab.io.safefile import read_text

    try:
        info = json.loads(read_text(path, limit=64 << 20))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        raise RetargetError(str(path), "not a JSON object") from None
    if not isinstance(info, dict):
        raise RetargetError(str(path), "not a JSON object")
    return info
