"""Blendshape naming conventions and mapping weight tables between shape sets (Live Link Face CSVs: io.live_link).

Three spellings of the same ARKit shapes:
- "arkit": CamelCase, `EyeBlinkLeft` — what Apple's Live Link Face app writes in its CSVs;
- "camel": lowerCamel, `eyeBlinkLeft` — the ARKit API's names and this project's default;
- "ict": ICT-FaceKit, `eyeBlink_L` — sides as `_L`/`_R` suffixes.

`jawLeft`, `jawRight`, `mouthLeft` and `mouthRight` are single shapes that move the jaw or mouth sideways,
not halves, and keep their names in every convention. ICT-FaceKit also splits two ARKit shapes into halves
(`browInnerUp` -> `browInnerUp_L`/`_R`, `cheekPuff` -> `cheekPuff_L`/`_R`); `map_weights` gives both halves
the single shape's value, and a single shape the mean of its halves.
"""

from __future__ import annotations

import pandas as pd

from retarget_lab.errors import RetargetError
from retarget_lab.pipeline.shapes import ARKIT_SHAPES

CONVENTIONS = ("arkit", "camel", "ict")
ARKIT_52 = [*ARKIT_SHAPES, "tongueOut"]  # everything Live Link Face writes
NOT_HALVES = frozenset({"jawLeft", "jawRight", "mouthLeft", "mouthRight"})


# ------------------------------------------------------------------------------------------------ names
def to_camel(name: str) -> str:
    """`EyeBlinkLeft` / `eyeBlink_L` / `eyeBlinkLeft` -> `eyeBlinkLeft`."""
    if name.endswith(("_L", "_R")):
        name = name[:-2] + ("Left" if name[-1] == "L" else "Right")
    return name[:1].lower() + name[1:]


def to_arkit(name: str) -> str:
    """Any convention -> `EyeBlinkLeft` (Live Link Face)."""
    name = to_camel(name)
    return name[:1].upper() + name[1:]


def to_ict(name: str) -> str:
    """Any convention -> `eyeBlink_L` (ICT-FaceKit); `jawLeft` and friends stay whole."""
    name = to_camel(name)
    for side, suffix in (("Left", "_L"), ("Right", "_R")):
        if name.endswith(side) and name not in NOT_HALVES:
            return name[: -len(side)] + suffix
    return name


CONVERTERS = {"arkit": to_arkit, "camel": to_camel, "ict": to_ict}


def convert(names: list[str], convention: str) -> list[str]:
    """All `names` in one convention ("arkit", "camel" or "ict")."""
    if convention not in CONVERTERS:
        raise RetargetError("convention", f"unknown naming convention {convention!r} (use arkit, camel or ict)")
    return [CONVERTERS[convention](n) for n in names]


def detect_convention(names: list[str]) -> str:
    """ "ict" if any name has an `_L`/`_R` suffix, else "arkit" (all CamelCase) or "camel" (all lowerCamel)."""
    names = list(names)
    if not names:
        raise RetargetError("blendshape names", "empty list, cannot tell the naming convention")
    if any(n.endswith(("_L", "_R")) for n in names):
        if any(n[:1].isupper() for n in names):
            raise RetargetError("blendshape names", "mixes ICT-FaceKit (_L/_R) and CamelCase names")
        return "ict"
    upper = [n[:1].isupper() for n in names]
    if all(upper):
        return "arkit"
    if not any(upper):
        return "camel"
    raise RetargetError("blendshape names", f"mixes CamelCase and lowerCamel names ({names[upper.index(True)]!r})")


def map_weights(weights: pd.DataFrame, target: list[str], fill: float | None = None) -> pd.DataFrame:
    """The weight table `weights` (columns: shapes in any convention) on the shape set `target` (any convention).

    A target shape takes the source shape of the same name in any convention; a half (`browInnerUp_L`) takes
    its single shape (`browInnerUp`); a single shape takes the mean of its two halves. Source shapes the target
    lacks are dropped; target shapes with no source are an error, or `fill` where given.
    """
    source = {to_camel(str(c)): c for c in weights.columns}
    if len(source) != len(weights.columns):
        raise RetargetError("weights", "two columns name the same blendshape in different conventions")
    out, missing = {}, []
    for name in target:
        key = to_camel(name)
        single = key.removesuffix("Left").removesuffix("Right")
        if key in source:
            out[name] = weights[source[key]]
        elif key != single and key not in NOT_HALVES and single in source:
            out[name] = weights[source[single]]
        elif key + "Left" in source and key + "Right" in source:
            out[name] = (weights[source[key + "Left"]] + weights[source[key + "Right"]]) / 2
        elif fill is not None:
            out[name] = pd.Series(fill, index=weights.index, dtype=float)
        else:
            missing.append(name)
    if missing:
        raise RetargetError(
            "weights",
            f"no source for blendshapes: {', '.join(missing[:8])}"
            + (f" (and {len(missing) - 8} more)" if len(missing) > 8 else ""),
        )
    return pd.DataFrame(out, index=weights.index).astype(float)
