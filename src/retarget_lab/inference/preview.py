"""Previews, headless: the rig driven by predicted weights beside ground truth or the actor's markers,
as a PNG frame or an animated GIF / MP4, and per-shape weight-curve plots of a take.

The mesh is drawn front on, as a camera facing the actor sees it (the actor's left on the image's right),
with matplotlib's Agg backend: back faces culled, the rest
sorted by depth (painter's algorithm) into one PolyCollection, Lambert-shaded. The ICT head (11k quads)
renders in well under a second. Every file is written atomically (retarget_lab.io.run_files.atomic_write).
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from retarget_lab.data.rig import BlendshapeRig  # noqa: E402
from retarget_lab.errors import RetargetError  # noqa: E402
from retarget_lab.io.run_files import atomic_write  # noqa: E402

SKIN = np.array([0.86, 0.72, 0.62])
LIGHT = np.array([0.35, 0.45, 1.0]) / np.linalg.norm([0.35, 0.45, 1.0])
DPI = 100
REGION_COLORS = {"rigid": "black", "upper": "tab:blue", "eyes": "tab:green", "lower": "tab:red"}


class _Mesh:
    """A rig's polygons grouped by size (normals and depths are one numpy op per group), and their colours."""

    def __init__(self, rig: BlendshapeRig):
        face = rig.neutral[rig.face_mask()]
        lo, hi = face.min(0), face.max(0)
        pad = 0.06 * (hi - lo)[:2].max()
        self.xlim, self.ylim = (lo[0] - pad, hi[0] + pad), (lo[1] - pad, hi[1] + pad)
        inside = (np.abs(rig.neutral[:, 0] - (lo[0] + hi[0]) / 2) <= (hi[0] - lo[0]) / 2 + pad) & (
            np.abs(rig.neutral[:, 1] - (lo[1] + hi[1]) / 2) <= (hi[1] - lo[1]) / 2 + pad
        )
        shown = [i for i, f in enumerate(rig.faces) if inside[list(f)].any()]  # the rest is out of view
        faces = [rig.faces[i] for i in shown]
        sizes = np.array([len(f) for f in faces])
        self.groups = [np.array([faces[i] for i in np.flatnonzero(sizes == k)]) for k in np.unique(sizes)]
        order = np.array(shown)[np.concatenate([np.flatnonzero(sizes == k) for k in np.unique(sizes)])]
        colors = np.tile(SKIN, (len(rig.faces), 1)) if rig.face_colors is None else rig.face_colors
        self.colors = np.asarray(colors, dtype=float)[order]
        n, c = self._normals(rig.neutral)  # outward normals point +z on the front of the neutral
        self.sign = 1.0 if np.sum(n[:, 2] * (c[:, 2] - rig.neutral[:, 2].mean())) >= 0 else -1.0

    def _normals(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = [v[f] for f in self.groups]  # (F, k, 3) per group
        normals = [np.cross(q, np.roll(q, -1, axis=1)).sum(1) for q in p]  # Newell: twice the area vector
        return np.concatenate(normals), np.concatenate([q.mean(1) for q in p])

    def polygons(self, v: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """Front-facing polygons projected on x-y, far to near, and their Lambert-shaded colours."""
        n, c = self._normals(v)
        n = self.sign * n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        keep = np.flatnonzero(n[:, 2] > 0)
        keep = keep[np.argsort(c[keep, 2], kind="stable")]
        shade = 0.3 + 0.7 * np.clip(n[keep] @ LIGHT, 0, 1)
        colors = np.clip(self.colors[keep] * shade[:, None], 0, 1)
        if len(self.groups) == 1:  # one polygon size (all quads): a single (F, k, 2) array
            return v[self.groups[0][keep]][..., :2], colors
        polys = [q[:, :2] for f in self.groups for q in v[f]]
        return [polys[i] for i in keep], colors


def _as_rig_weights(rig: BlendshapeRig, weights, shape_names: list[str] | None) -> np.ndarray:
    """(n, B_rig) rig weights from an array (rig order or `shape_names` order), a Series or a DataFrame."""
    if isinstance(weights, (pd.Series, pd.DataFrame)):
        names = list(weights.index if isinstance(weights, pd.Series) else weights.columns)
        return np.atleast_2d(weights.to_numpy(dtype=float)) @ rig.driver(names)
    w = np.atleast_2d(np.asarray(weights, dtype=float))
    if shape_names is not None:
        return w @ rig.driver(list(shape_names))
    if w.shape[-1] != len(rig.shape_names):
        raise RetargetError(
            "preview", f"{w.shape[-1]} weights for a rig of {len(rig.shape_names)} shapes (pass shape_names)"
        )
    return w


def _panels(mesh: _Mesh, truth: bool, markers: bool, size: tuple[int, int]):
    titles = ["predicted"] + ["ground truth"] * truth + ["actor markers"] * markers
    fig, axes = plt.subplots(1, len(titles), figsize=(size[0] / DPI, size[1] / DPI), dpi=DPI, squeeze=False)
    artists = []
    for ax, title in zip(axes[0], titles, strict=True):
        ax.set_title(title, fontsize=10)
        ax.set_aspect("equal")
        ax.set_axis_off()
        if title == "actor markers":
            ax.set_aspect("equal", adjustable="datalim")
            artists.append(ax.scatter([], [], s=8, c="k"))
            continue
        ax.set_xlim(*mesh.xlim)
        ax.set_ylim(*mesh.ylim)
        pc = PolyCollection([], edgecolors="none", antialiaseds=False)
        ax.add_collection(pc)
        artists.append(pc)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.92, wspace=0.02)
    return fig, axes[0], artists


def _update(mesh: _Mesh, axes, artists, pred_v, truth_v, markers, marker_colors):
    meshes = [pred_v] + ([truth_v] if truth_v is not None else [])
    for pc, v in zip(artists, meshes, strict=False):  # the markers panel has no mesh
        polys, colors = mesh.polygons(v)
        pc.set_verts(polys)
        pc.set_facecolor(colors)
    if markers is not None:
        sc, ax = artists[-1], axes[-1]
        ok = np.isfinite(markers).all(1)
        sc.set_offsets(markers[ok][:, :2])
        if marker_colors is not None:
            sc.set_color(np.asarray(marker_colors, dtype=object)[ok].tolist())
        ax.update_datalim(markers[ok][:, :2])
        ax.autoscale_view()
    return artists


def _marker_colors(marker_regions: list[str] | None):
    return None if marker_regions is None else [REGION_COLORS.get(r, "tab:purple") for r in marker_regions]


def render_frame(
    rig: BlendshapeRig,
    weights_pred,
    weights_truth=None,
    markers: np.ndarray | None = None,
    path: str | Path = "frame.png",
    size: tuple[int, int] = (900, 450),
    shape_names: list[str] | None = None,
    marker_regions: list[str] | None = None,
    title: str | None = None,
) -> Path:
    """A PNG of `size` pixels: the rig with predicted weights beside the truth and/or the actor's markers.

    weights: (B,) in rig order, in `shape_names` order, or a pandas Series named by shape. markers: (M, 3)
    one frame of the capture (front view, x-y), coloured by `marker_regions` when given.
    """
    mesh = _Mesh(rig)
    pred = rig.evaluate(_as_rig_weights(rig, weights_pred, shape_names))[0]
    truth = None if weights_truth is None else rig.evaluate(_as_rig_weights(rig, weights_truth, shape_names))[0]
    fig, axes, artists = _panels(mesh, truth is not None, markers is not None, size)
    _update(mesh, axes, artists, pred, truth, markers, _marker_colors(marker_regions))
    if title:
        fig.suptitle(title, fontsize=11)
    return _save(fig, Path(path))


def render_animation(
    rig: BlendshapeRig,
    weights_pred,
    weights_truth=None,
    path: str | Path = "preview.gif",
    fps: float = 30.0,
    size: tuple[int, int] = (640, 320),
    shape_names: list[str] | None = None,
    markers: np.ndarray | None = None,
    marker_regions: list[str] | None = None,
) -> Path:
    """An animated GIF (Pillow) or MP4 (ffmpeg): (T, B) predicted weights beside the truth and/or the
    markers (T, M, 3).

    Play back at `fps`; subsample the frames beforehand for long takes (a GIF of 300 frames is a few MB).
    """
    path = Path(path)
    kind = path.suffix.lower()
    if kind == ".gif":
        if not animation.writers.is_available("pillow"):
            raise RetargetError(str(path), "writing a GIF needs Pillow (pip install pillow)")
        writer = animation.PillowWriter(fps=fps)
    elif kind == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise RetargetError(str(path), "writing an MP4 needs ffmpeg on PATH; write a .gif instead")
        writer = animation.FFMpegWriter(fps=fps)
    else:
        raise RetargetError(str(path), "unknown animation format: use .gif or .mp4")
    mesh = _Mesh(rig)
    pred = rig.evaluate(_as_rig_weights(rig, weights_pred, shape_names))
    truth = None if weights_truth is None else rig.evaluate(_as_rig_weights(rig, weights_truth, shape_names))
    if truth is not None and len(truth) != len(pred):
        raise RetargetError(str(path), f"{len(pred)} predicted frames but {len(truth)} ground-truth frames")
    fig, axes, artists = _panels(mesh, truth is not None, markers is not None, size)
    colors = _marker_colors(marker_regions)

    def frame(t: int):
        return _update(
            mesh,
            axes,
            artists,
            pred[t],
            None if truth is None else truth[t],
            None if markers is None else markers[t],
            colors,
        )

    anim = animation.FuncAnimation(fig, frame, frames=len(pred), blit=False)

    def write(tmp: Path) -> None:
        real = tmp.with_name(tmp.name + kind)  # the writers pick the format from the suffix
        try:
            anim.save(str(real), writer=writer, dpi=DPI)
            os.replace(real, tmp)
        finally:
            if real.exists():
                real.unlink()

    try:
        atomic_write(path, write)
    finally:
        plt.close(fig)
    return path


def plot_weight_curves(
    times: np.ndarray,
    predicted,
    shape_names: list[str] | None = None,
    truth=None,
    shapes: list[str] | None = None,
    path: str | Path = "curves.png",
    size: tuple[int, int] = (1200, 800),
    title: str | None = None,
) -> Path:
    """Per-shape weight curves of one take: predicted (and truth) against time, one small plot per shape.

    predicted, truth: (T, B) DataFrames named by shape, or arrays in `shape_names` order. shapes: which to
    plot, default the 12 most active (largest range in the truth, else in the prediction).
    """
    pred = _frame(predicted, shape_names, "predicted")
    ref = None if truth is None else _frame(truth, list(pred.columns), "truth")
    if shapes is None:
        activity = (ref if ref is not None else pred).agg(lambda c: c.max() - c.min())
        shapes = list(activity.sort_values(ascending=False, kind="stable").index[:12])
    unknown = [s for s in shapes if s not in pred.columns]
    if unknown:
        raise RetargetError("preview.shapes", f"unknown blendshapes: {', '.join(unknown[:5])}")
    cols = min(3, len(shapes)) or 1
    rows = max(1, -(-len(shapes) // cols))
    fig, axes = plt.subplots(rows, cols, figsize=(size[0] / DPI, size[1] / DPI), dpi=DPI, sharex=True, squeeze=False)
    t = np.asarray(times, dtype=float)
    for ax, s in zip(axes.flat, shapes, strict=False):
        if ref is not None:
            ax.plot(t, ref[s].to_numpy(), color="0.25", lw=1.0, label="truth")
        ax.plot(t, pred[s].to_numpy(), color="tab:orange", lw=1.0, label="predicted")
        ax.set_title(s, fontsize=9)
        ax.set_ylim(-0.05, 1.05)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(shapes) :]:
        ax.set_axis_off()
    for ax in axes[-1]:
        ax.set_xlabel("time (s)", fontsize=8)
    axes.flat[0].legend(fontsize=7, loc="upper right")
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return _save(fig, Path(path))


def _frame(weights, names: list[str] | None, what: str) -> pd.DataFrame:
    if isinstance(weights, pd.DataFrame):
        return weights.astype(float).reset_index(drop=True)
    w = np.atleast_2d(np.asarray(weights, dtype=float))
    if names is None or len(names) != w.shape[1]:
        raise RetargetError(f"preview.{what}", f"{w.shape[1]} weight columns need as many shape_names")
    return pd.DataFrame(w, columns=list(names))


def _save(fig, path: Path) -> Path:
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=DPI))
    finally:
        plt.close(fig)
    return path
