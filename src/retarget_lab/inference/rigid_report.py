"""The rigid residual report of a take: how well each rigid marker agreed with the calibrated rigid layout.

The stabiliser (pipeline.stabilise) fits every frame on its consistent rigid markers and leaves out one that
disagrees with the others by more than its tolerance. Per frame that is two columns of weights.csv
(`rigid_residual_mm`: the largest residual among the markers the fit used; `rigid_dropped`: how many visible
rigid markers it left out). Per take it is this summary: each rigid marker's median and largest residual, and
in how many of its visible frames it was left out. A marker left out of most of them was moved, not jittered
(knocked and re-stuck, or sliding): it is reported once, with its offset, and the take is solved from the
others.
"""

from __future__ import annotations

import numpy as np

from retarget_lab.pipeline.stabilise import RigidFit

MOVED_FRACTION = 0.5  # left out of more than half of its visible frames: the marker moved, it is not noise
MIN_FRAMES = 10  # fewer visible frames than this say nothing about a marker


def rigid_summary(fit: RigidFit, names: list[str], tolerance: float) -> dict:
    """Per rigid marker (in `names` order): median and largest residual, frames visible, frames left out and
    the median residual over those (its offset); the tolerance; and `moved`, the markers left out of most of
    their visible frames. Plain numbers (JSON-ready), residuals in the model's length unit."""
    visible = np.isfinite(fit.residual)
    dropped = visible & ~fit.used
    markers = {}
    for k, name in enumerate(names):
        r = fit.residual[visible[:, k], k]
        off = fit.residual[dropped[:, k], k]
        markers[name] = {
            "median_residual": _number(np.median(r)) if r.size else None,
            "max_residual": _number(r.max()) if r.size else None,
            "frames_visible": int(visible[:, k].sum()),
            "frames_left_out": int(dropped[:, k].sum()),
            "offset": _number(np.median(off)) if off.size else None,
        }
    moved = [
        name
        for name, m in markers.items()
        if m["frames_visible"] >= MIN_FRAMES and m["frames_left_out"] > MOVED_FRACTION * m["frames_visible"]
    ]
    return {
        "tolerance": _number(tolerance),
        "frames_with_left_out": int(dropped.any(axis=1).sum()),
        "frames_unstable": int(fit.unstable.sum()),
        "markers": markers,
        "moved": moved,
    }


def rigid_lines(summary: dict, units: str = "mm") -> list[str]:
    """What a user reads about the take's rigid markers: one line per moved marker, one for the rest."""
    markers, lines = summary["markers"], []
    for name in summary["moved"]:
        m = markers[name]
        share = m["frames_left_out"] / m["frames_visible"]
        others = len(markers) - len(summary["moved"])
        lines.append(
            f"rigid marker {name} is {m['offset']:.2g} {units} off the calibrated rigid layout in {share:.0%} of "
            f"its frames (knocked and re-stuck, or sliding?); the take is solved from the other {others}"
        )
    jitter = {n: m for n, m in markers.items() if m["frames_left_out"] and n not in summary["moved"]}
    if jitter:
        worst = max(jitter, key=lambda n: jitter[n]["frames_left_out"])
        lines.append(
            f"rigid markers left out of single frames (residual > {summary['tolerance'] or 0:.2g} {units}): "
            + ", ".join(f"{n} {m['frames_left_out']}" for n, m in jitter.items())
            + f" (most: {worst}, up to {jitter[worst]['max_residual']:.2g} {units})"
        )
    return lines


def _number(x) -> float | None:
    return round(float(x), 6) if np.isfinite(x) else None  # no tolerance: a model saved before the check
