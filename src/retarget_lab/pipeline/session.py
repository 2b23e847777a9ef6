"""A capture session: the takes an actor performed, the labelled frames, and what belongs to which region.

This is the one data structure the pipeline consumes. The embedded generator (`retarget_lab.data.embedded`)
builds one in memory; session folders (C3D/TRC takes, labels CSV, layout YAML) load into the same thing.
Nothing here assumes 59 markers, 51 blendshapes or 120 Hz.

Arrays:
- `takes[name]`: (T, M, 3) marker positions in `units` (mm by default), NaN where a marker was occluded.
- `labels`: one row per hand-labelled frame — `take`, `frame`, `split` ("train", "val" or "test"), plus
  one column per blendshape in `shape_names` order (weights in [0, 1]).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from retarget_lab.errors import RetargetError, few
from retarget_lab.pipeline.reserved import RIGID, check_names

SPLITS = ("train", "val", "test")
# A capture's frame rate: no motion-capture system records a face below 1 Hz, and high-speed ones stop near 10 kHz;
# 1e-300 Hz or 1e300 Hz is a corrupt header, and would turn times and smoothing windows into inf or 0.
RATE_RANGE = (1.0, 100_000.0)


def rate_problem(rate: float) -> str:
    """The problem with a frame rate in Hz ("" when none): finite, within RATE_RANGE."""
    lo, hi = RATE_RANGE
    if not (isinstance(rate, numbers.Real) and not isinstance(rate, bool) and lo <= rate <= hi):
        return f"frame rate must be between {lo:g} and {hi:g} Hz, got {rate!r}"
    return ""


@dataclass(frozen=True)
class Layout:
    """What the pipeline needs to know about a marker set and a blendshape set — nothing about the frames.

    A fitted model keeps its layout, so a take recorded later can be checked against it marker by marker.
    """

    marker_names: tuple[str, ...]
    rigid_markers: tuple[str, ...]
    marker_regions: dict[str, str]
    shape_names: tuple[str, ...]
    shape_regions: dict[str, str]

    @property
    def regions(self) -> list[str]:
        """The regions that have blendshapes, in the order their markers first appear in the marker set
        (a region without markers last, so validation can name it)."""
        shape_regions = dict.fromkeys(self.shape_regions[s] for s in self.shape_names)
        marker_order = list(dict.fromkeys(self.marker_regions.get(m) for m in self.marker_names))
        return sorted(shape_regions, key=lambda r: marker_order.index(r) if r in marker_order else len(marker_order))

    def markers_in(self, region: str) -> list[str]:
        return [m for m in self.marker_names if self.marker_regions[m] == region]

    def shapes_in(self, region: str) -> list[str]:
        return [s for s in self.shape_names if self.shape_regions[s] == region]

    def marker_index(self, names: list[str]) -> np.ndarray:
        lookup = {m: i for i, m in enumerate(self.marker_names)}
        return np.array([lookup[m] for m in names], dtype=int)

    def shape_index(self, names: list[str]) -> np.ndarray:
        lookup = {s: i for i, s in enumerate(self.shape_names)}
        return np.array([lookup[s] for s in names], dtype=int)

    def whole_face(self) -> Layout:
        """The same markers and shapes as a single region "face" (the paper's no-regions variant)."""
        return Layout(
            self.marker_names,
            self.rigid_markers,
            {m: (RIGID if r == RIGID else "face") for m, r in self.marker_regions.items()},
            self.shape_names,
            {s: "face" for s in self.shape_names},
        )


@dataclass
class CaptureSession:
    marker_names: list[str]
    rigid_markers: list[str]
    marker_regions: dict[str, str]  # marker -> region name ("rigid" for the rigid markers)
    shape_names: list[str]
    shape_regions: dict[str, str]  # blendshape -> region name
    takes: dict[str, np.ndarray]  # take -> (T, M, 3)
    labels: pd.DataFrame  # take, frame, split, *shape_names
    rate: float = 120.0
    units: str = "mm"
    name: str = "session"
    meta: dict = field(default_factory=dict)  # free-form provenance (generator knobs, source files)

    # ---------------------------------------------------------------- structure
    @property
    def layout(self) -> Layout:
        return Layout(
            tuple(self.marker_names),
            tuple(self.rigid_markers),
            dict(self.marker_regions),
            tuple(self.shape_names),
            dict(self.shape_regions),
        )

    @property
    def regions(self) -> list[str]:
        return self.layout.regions

    def markers_in(self, region: str) -> list[str]:
        return self.layout.markers_in(region)

    def shapes_in(self, region: str) -> list[str]:
        return self.layout.shapes_in(region)

    # ---------------------------------------------------------------- data access
    def labelled(self, split: str) -> tuple[np.ndarray, np.ndarray]:
        """Marker frames (n, M, 3) and weights (n, B) of the labelled frames of one split."""
        rows = self.labels[self.labels["split"] == split]
        frames = (
            np.stack([self.takes[t][f] for t, f in zip(rows["take"], rows["frame"])])
            if len(rows)
            else (np.empty((0, len(self.marker_names), 3)))
        )
        return frames, rows[self.shape_names].to_numpy(dtype=float)

    def has_split(self, split: str) -> bool:
        return bool((self.labels["split"] == split).any())

    def complete_labelled(self, split: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`labelled(split)` and a mask of its frames with every marker visible: the only labelled frames a
        model is fitted on or measured on (a frame with a missing marker has no exact input to predict from)."""
        frames, weights = self.labelled(split)
        return frames, weights, np.isfinite(frames).all(axis=(1, 2))

    def frame_names(self, split: str) -> list[str]:
        """`take:frame` of each labelled frame of one split, in `labelled(split)` order."""
        rows = self.labels[self.labels["split"] == split]
        return [f"{t}:{f}" for t, f in zip(rows["take"], rows["frame"])]

    # ---------------------------------------------------------------- checks
    def validate(self) -> CaptureSession:
        """Raise RetargetError for anything the pipeline cannot work with; return self."""
        where = f"session {self.name!r}"
        if not isinstance(self.name, str) or not self.name.strip():
            raise RetargetError("session.name", f"must be a non-empty text, got {self.name!r}")
        if not self.marker_names:
            raise RetargetError(where, "the marker set is empty")
        dup = _duplicates(self.marker_names)
        if dup:
            raise RetargetError(where, f"duplicate marker labels: {few(dup)}")
        dup = _duplicates(self.shape_names)
        if dup:
            raise RetargetError(where, f"duplicate blendshape names: {few(dup)}")
        if not self.shape_names:
            raise RetargetError(where, "the blendshape set is empty")
        missing = [m for m in self.marker_names if m not in self.marker_regions]
        if missing:
            raise RetargetError(where, f"markers without a region: {', '.join(missing[:5])}")
        markers = set(self.marker_names)
        unknown = [m for m in self.rigid_markers if m not in markers]
        if unknown:
            raise RetargetError(where, f"rigid markers not in the marker set: {few(unknown)}")
        if len(self.rigid_markers) < 3:
            raise RetargetError(
                where, f"needs at least 3 rigid markers for stabilisation, has {len(self.rigid_markers)}"
            )
        missing = [s for s in self.shape_names if s not in self.shape_regions]
        if missing:
            raise RetargetError(where, f"blendshapes without a region: {', '.join(missing[:5])}")
        # names the tool writes beside the user's (data.reserved): a shape 'unstable' would lose its curve
        check_names("session.shape_names", self.shape_names, self.regions, regions_where="session.shape_regions")
        for region in self.regions:
            if not self.markers_in(region):
                raise RetargetError(where, f"region {region!r} has blendshapes but no markers")
        problem = rate_problem(self.rate)
        if problem:
            raise RetargetError(where, problem)
        for take, arr in self.takes.items():
            if arr.ndim != 3 or arr.shape[1:] != (len(self.marker_names), 3):
                raise RetargetError(
                    f"take {take!r}", f"expected shape (frames, {len(self.marker_names)}, 3), got {arr.shape}"
                )
        self._validate_labels()
        return self

    def _validate_labels(self) -> None:
        where = f"session {self.name!r} labels"
        need = ["take", "frame", "split", *self.shape_names]
        missing = [c for c in need if c not in self.labels.columns]
        if missing:
            raise RetargetError(where, f"missing columns: {', '.join(missing[:5])}")
        bad_split = sorted(set(self.labels["split"]) - set(SPLITS))
        if bad_split:
            raise RetargetError(where, f"unknown split {bad_split[0]!r} (use train, val or test)")
        for take, frame in zip(self.labels["take"], self.labels["frame"]):
            if take not in self.takes:
                raise RetargetError(where, f"unknown take {take!r}")
            if not 0 <= frame < len(self.takes[take]):
                raise RetargetError(
                    where, f"frame {frame} out of range for take {take!r} ({len(self.takes[take])} frames)"
                )
        weights = self.labels[self.shape_names].to_numpy(dtype=float)
        if not np.isfinite(weights).all():
            raise RetargetError(where, "NaN or infinite weights")
        if not self.has_split("train"):
            raise RetargetError(where, "no frames labelled 'train'")


def _duplicates(names: list[str]) -> list[str]:
    seen: set[str] = set()
    return sorted({n for n in names if n in seen or seen.add(n)})
