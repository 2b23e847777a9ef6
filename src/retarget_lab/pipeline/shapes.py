"""The target character's blendshapes: ARKit names, face regions, and a FACS-to-ARKit mapping.

The character has the 51 ARKit blendshapes (ARKit's 52 less `tongueOut`: no marker sees the tongue), in
lowerCamel with `Left`/`Right` from the actor's point of view, in the alphabetical order that Apple's
`ARFaceAnchor.BlendShapeLocation` documentation and MediaPipe use. The paper's character also has 51.

Regions follow the paper (upper face, eyes, lower face; Kholgade et al. 2011):
- upper: the brows (forehead motion is brow motion);
- eyes: the eyelids, gaze and `cheekSquint`. AU6 (cheek raiser) is the orbital part of orbicularis oculi,
  an eye muscle: its clearest marker signal is the lower lid and the skin under the eye pushed up, and it is
  hard to tell from `eyeSquint` (AU7) without the same markers, so both live in one region;
- lower: cheek puff, nose, jaw and mouth.

`FACS_TO_ARKIT` follows the ICT-FaceKit FACS table (see shared/data/README.md), converted to ARKit names,
with the AUs the paper's training set uses that ICT leaves out added by hand (8, 13, 23, 25, 26, 41-44).
"""

from __future__ import annotations

ARKIT_SHAPES: list[str] = [
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "eyeBlinkLeft", "eyeBlinkRight", "eyeLookDownLeft", "eyeLookDownRight", "eyeLookInLeft", "eyeLookInRight",
    "eyeLookOutLeft", "eyeLookOutRight", "eyeLookUpLeft", "eyeLookUpRight", "eyeSquintLeft", "eyeSquintRight",
    "eyeWideLeft", "eyeWideRight",
    "jawForward", "jawLeft", "jawOpen", "jawRight",
    "mouthClose", "mouthDimpleLeft", "mouthDimpleRight", "mouthFrownLeft", "mouthFrownRight", "mouthFunnel",
    "mouthLeft", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthPressLeft", "mouthPressRight",
    "mouthPucker", "mouthRight", "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper",
    "mouthSmileLeft", "mouthSmileRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthUpperUpLeft", "mouthUpperUpRight",
    "noseSneerLeft", "noseSneerRight",
]  # fmt: skip


def _region(shape: str) -> str:
    if shape.startswith("brow"):
        return "upper"
    if shape.startswith("eye") or shape.startswith("cheekSquint"):
        return "eyes"
    return "lower"  # cheekPuff, jaw*, mouth*, nose*


SHAPE_REGIONS: dict[str, str] = {s: _region(s) for s in ARKIT_SHAPES}


def _both(stem: str, w: float = 1.0) -> dict[str, float]:
    return {f"{stem}Left": w, f"{stem}Right": w}


# FACS action unit -> blendshape weights at full (apex) intensity. An expression's weights are the
# intensity-weighted sum over its AUs, clipped to [0, 1] (see synthetic.arkit_weights).
FACS_TO_ARKIT: dict[int, dict[str, float]] = {
    0: {},  # neutral
    1: {"browInnerUp": 1.0},  # inner brow raiser
    2: _both("browOuterUp"),  # outer brow raiser
    4: _both("browDown"),  # brow lowerer
    5: _both("eyeWide"),  # upper lid raiser
    6: _both("cheekSquint"),  # cheek raiser
    7: _both("eyeSquint"),  # lid tightener
    8: {"mouthClose": 0.6, **_both("mouthPress", 0.4)},  # lips toward each other
    9: _both("noseSneer"),  # nose wrinkler
    10: {"mouthShrugUpper": 1.0},  # upper lip raiser (ICT's choice)
    11: _both("mouthUpperUp"),  # nasolabial deepener (ICT's choice)
    12: _both("mouthSmile"),  # lip corner puller
    13: {"cheekPuff": 1.0},  # cheek puffer (FACS 1978 name; "sharp lip puller" in 2002)
    14: _both("mouthDimple"),  # dimpler
    15: _both("mouthFrown"),  # lip corner depressor
    16: _both("mouthLowerDown"),  # lower lip depressor
    17: {"mouthShrugLower": 1.0},  # chin raiser
    18: {"mouthPucker": 1.0},  # lip pucker
    20: _both("mouthStretch"),  # lip stretcher
    22: {"mouthFunnel": 1.0},  # lip funneler
    23: {**_both("mouthPress", 0.4), "mouthRollLower": 0.3, "mouthRollUpper": 0.3},  # lip tightener
    24: _both("mouthPress"),  # lip pressor
    25: {**_both("mouthLowerDown", 0.4), **_both("mouthUpperUp", 0.2), "jawOpen": 0.1},  # lips part
    26: {"jawOpen": 0.5},  # jaw drop
    27: {"jawOpen": 1.0, **_both("mouthStretch", 0.3)},  # mouth stretch
    28: {"mouthRollLower": 1.0, "mouthRollUpper": 1.0},  # lip suck
    29: {"jawForward": 1.0},  # jaw thrust
    30: {"jawLeft": 1.0},  # jaw sideways, taken as towards the actor's left (FACS codes the side as L30/R30)
    33: {"cheekPuff": 1.0},  # cheek blow
    41: _both("eyeBlink", 0.3),  # lid droop
    42: {**_both("eyeBlink", 0.6), **_both("eyeSquint", 0.3)},  # slit
    43: _both("eyeBlink"),  # eyes closed
    44: {**_both("eyeSquint", 0.6), **_both("eyeBlink", 0.4)},  # squint
    45: _both("eyeBlink"),  # blink
    61: {"eyeLookOutLeft": 1.0, "eyeLookInRight": 1.0},  # eyes turn left
    62: {"eyeLookInLeft": 1.0, "eyeLookOutRight": 1.0},  # eyes turn right
    63: _both("eyeLookUp"),  # eyes up
    64: _both("eyeLookDown"),  # eyes down
}
