"""The analogues of the paper's figures 5-12 (and the timing), one row per session, seed bands."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from retarget_lab.io.run_files import atomic_write
from retarget_lab.models import KERNELS
from retarget_lab.reproduction import rules as R
from retarget_lab.reproduction.claims import (
    ann_at,
    curve,
    fmt_value,
    kernel_table,
    rbfn_mse,
    shape_choice,
)
from retarget_lab.reproduction.runs import (
    ACTIVATION_COMBOS,
    FINAL_EPOCHS,
    GOOD_KERNELS,
    PAPER_ANN_1500,
    PAPER_RBFN,
    PAPER_RBFN_RAW,
    REGIONS,
    Measurements,
)

DPI = 110
LEGEND = 9  # pt: legends must read on their own
SPLIT_STYLE = {"train": ("tab:blue", "-"), "val": ("tab:green", ":"), "test": ("tab:red", "-")}


def _new(rows: int, cols: int, size: tuple[float, float]) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=size, dpi=DPI)
    return fig, fig.subplots(rows, cols, squeeze=False)


def save_figure(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=DPI))
    return path


def plot_epoch_curves(
    curves: pd.DataFrame,
    rbfn_test: Mapping[str, float] | None = None,
    regions: Sequence[str] = REGIONS,
    title: str = "",
    paper: Mapping[str, float] | None = None,
    axes: np.ndarray | None = None,
) -> Figure | None:
    """Train / val / test MSE per epoch, one panel per region (columns region, split, epoch, mse), with the
    RBFN's test MSE as a horizontal line and the paper's ANN value at 1500 epochs as a star."""
    fig = None
    if axes is None:
        fig, grid = _new(1, len(regions), (4.2 * len(regions), 3.4))
        axes = grid[0]
    for ax, region in zip(axes, regions):
        mine = curves[curves["region"] == region]
        for split, g in mine.groupby("split", observed=True):
            color, style = SPLIT_STYLE.get(str(split), ("gray", "-"))
            ax.plot(g["epoch"], g["mse"], color=color, linestyle=style, lw=1.2, label=f"ANN {split}")
        if rbfn_test and region in rbfn_test:
            ax.axhline(rbfn_test[region], color="black", linestyle="--", lw=1, label="RBFN test")
        if paper and region in paper:
            ax.plot([FINAL_EPOCHS], [paper[region]], marker="*", color="tab:purple", ms=10, ls="", label="paper")
        ax.axvline(FINAL_EPOCHS, color="0.7", lw=0.8)
        ax.set_yscale("log")
        ax.set_title(f"{title}{region}", fontsize=10)
        ax.set_xlabel("epoch")
        ax.set_ylabel("MSE")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=LEGEND)
    return fig


def plot_kernel_bars(table: pd.DataFrame, ax, title: str = "") -> None:
    """Grouped bars: test MSE per kernel (rows of `table`) and region (its columns)."""
    cols = [c for c in table.columns if c != "mean"]
    x = np.arange(len(table))
    width = 0.8 / len(cols)
    for i, c in enumerate(cols):
        ax.bar(x + i * width - 0.4 + width / 2, table[c].clip(upper=10.0), width, label=c)
    ax.set_xticks(x, table.index, rotation=30, fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("test MSE")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=LEGEND)
    ax.grid(alpha=0.3, axis="y")


MSE_LABEL = "MSE (weight², weights in [0, 1])"
EPOCH_LABEL = "epoch (passes over the training poses)"


def _band(ax, x: np.ndarray, ys: np.ndarray, color, label: str, ls: str = "-") -> None:
    """The median over seeds as a line, min-max over seeds as a band."""
    ax.fill_between(x, ys.min(axis=0), ys.max(axis=0), color=color, alpha=0.2, lw=0)
    ax.plot(x, np.median(ys, axis=0), color=color, ls=ls, lw=1.3, label=label)


def _curves(m: Measurements, variant: str, region: str, split: str) -> np.ndarray:
    cs = [curve(m, s, variant, region, split) for s in m.seeds]
    n = min(len(c) for c in cs)
    return np.vstack([c[:n] for c in cs])


def _seeds_note(m: Measurements, bars: bool = False) -> str:
    what = "bar: median, whisker: min-max" if bars else "line: median, band: min-max"
    return f"{m.name}, {len(m.seeds)} seeds ({what})"


def _fig5(sessions: list[Measurements], out: Path) -> Path:
    cols = [*REGIONS, "face"]
    fig, axes = _new(len(sessions), 4, (17, 3.9 * len(sessions)))
    for row, m in zip(axes, sessions):
        for ax, region in zip(row, cols):
            variant = "no_regions" if region == "face" else "paper"
            sel = m.selection[(m.selection["variant"] == variant) & (m.selection["region"] == region)]
            lo = max(sel.groupby("seed")["epsilon"].min())
            hi = min(sel.groupby("seed")["epsilon"].max())
            x = np.geomspace(lo, hi, 200)
            for split, color, ls in (("test", "tab:red", "-"), ("val", "tab:green", ":")):
                ys = np.vstack(
                    [np.interp(x, g["epsilon"], g["mse"]) for _, g in sel[sel["split"] == split].groupby("seed")]
                )
                _band(ax, x, ys, color, f"RBFN {split} MSE", ls)
            chosen = [float(shape_choice(m, s, variant, "test").loc[region, "epsilon"]) for s in m.seeds]
            ax.axvline(
                float(np.median(chosen)),
                color="black",
                lw=1,
                ls="--",
                label=f"chosen on test (median {fmt_value(float(np.median(chosen)))})",
            )
            chosen_val = [float(shape_choice(m, s, variant, "val").loc[region, "epsilon"]) for s in m.seeds]
            ax.axvline(
                float(np.median(chosen_val)),
                color="tab:green",
                lw=1,
                ls="-.",
                label=f"chosen on val (median {fmt_value(float(np.median(chosen_val)))})",
            )
            ax.axhline(
                PAPER_RBFN[region],
                color="tab:purple",
                lw=1,
                ls=(0, (1, 1)),
                label=f"paper's min test {PAPER_RBFN[region]} (at shape 0)",
            )
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("shape parameter ε (PCA-coefficient units, log)")
            ax.set_ylabel(MSE_LABEL)
            ax.set_title(f"{m.name}: {region}", fontsize=10)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=LEGEND, loc="best")
    fig.suptitle(
        "Fig. 5 analogue: multiquadric RBFN MSE against the shape parameter (PCA 85 %, whitened, [0,1]; "
        f"{len(sessions[0].seeds)} seeds: median, band min-max; the paper's grid reached 0)",
        fontsize=11,
    )
    return save_figure(fig, out / "fig05_rbfn_shape.png")


def _curve_grid(sessions, out: Path, name: str, title: str, lines, paper_marks=None, hlines=None) -> Path:
    """One row per session, one column per region: `lines` = [(variant, split, color, ls, label)]."""
    fig, axes = _new(len(sessions), 3, (15, 3.9 * len(sessions)))
    for row, m in zip(axes, sessions):
        for ax, region in zip(row, REGIONS):
            for variant, split, color, ls, label in lines:
                ys = _curves(m, variant, region, split)
                _band(ax, np.arange(1, ys.shape[1] + 1), ys, color, label, ls)
            ax.axvspan(1000, 1500, color="0.85", alpha=0.5, lw=0, label="1000-1500 (paper)")
            for value, color, label in hlines(m, region) if hlines else []:
                ax.axhline(value, color=color, lw=1, ls="--", label=label)
            if paper_marks and region in paper_marks:
                ax.plot(
                    [FINAL_EPOCHS],
                    [paper_marks[region]],
                    marker="*",
                    color="tab:purple",
                    ms=12,
                    ls="",
                    label=f"paper {paper_marks[region]} at 1500",
                )
            ax.set_yscale("log")
            ax.set_xlabel(EPOCH_LABEL)
            ax.set_ylabel(MSE_LABEL)
            ax.set_title(f"{_seeds_note(m)}: {region}", fontsize=9)
            ax.grid(alpha=0.3)
        row[0].legend(fontsize=LEGEND, loc="upper right")
    fig.suptitle(title, fontsize=11)
    return save_figure(fig, out / name)


def _bars(ax, groups: Sequence[str], series: Mapping[str, list[np.ndarray]], paper: Mapping[str, Sequence] = None):
    """Grouped bars of the median over seeds with min-max whiskers; paper values as black diamonds."""
    n = len(series)
    width = 0.8 / n
    x = np.arange(len(groups))
    marked = False
    for i, (label, per_group) in enumerate(series.items()):
        med = np.array([np.median(v) for v in per_group])
        err = np.array([[med[j] - np.min(v), np.max(v) - med[j]] for j, v in enumerate(per_group)]).T
        pos = x - 0.4 + width * (i + 0.5)
        ax.bar(pos, med, width, yerr=err, capsize=2, label=label)
        if paper and label in paper:
            ax.plot(
                pos, paper[label], "D", color="black", ms=5, ls="", label=None if marked else "paper (◆ on its bar)"
            )
            marked = True
    ax.set_xticks(x, groups, fontsize=9)
    ax.set_yscale("log")
    ax.set_ylabel("test " + MSE_LABEL)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=LEGEND)


PREPROCESSING_LABELS = ("whitening + [0,1] scaling", "neither", "whitening only")


def _fig8(sessions, out: Path) -> Path:
    fig, axes = _new(len(sessions), 2, (15, 4.2 * len(sessions)))
    for row, m in zip(axes, sessions):
        series = {
            v: [[ann_at(m, s, v, "test", "test_min")[r] for s in m.seeds] for r in REGIONS]
            for v in ("Huang", "Huang, no whitening, no scaling", "Huang, whitening, no scaling")
        }
        _bars(row[0], REGIONS, dict(zip(PREPROCESSING_LABELS, series.values())))
        row[0].axhline(R.ABOVE, color="black", ls="--", lw=0.8, label="0.1 (paper)")
        row[0].legend(fontsize=LEGEND)
        row[0].set_title(f"{_seeds_note(m, True)}: ANN (Huang's topology, sigmoid) minimum test MSE", fontsize=9)
        series = {
            v: [[rbfn_mse(m, s, v, "test")[r] for s in m.seeds] for r in REGIONS]
            for v in ("paper", "no_whiten_no_scale", "whiten_no_scale")
        }
        labels = PREPROCESSING_LABELS
        paper = {labels[0]: [PAPER_RBFN[r] for r in REGIONS], labels[1]: [PAPER_RBFN_RAW[r] for r in REGIONS]}
        _bars(row[1], REGIONS, dict(zip(labels, series.values())), paper)
        row[1].set_title(f"{_seeds_note(m, True)}: multiquadric RBFN test MSE (shape on test)", fontsize=9)
    fig.suptitle(
        "Fig. 8 analogue (the paper's is a rendering): sensitivity to preprocessing — with whitening and "
        "[0,1] scaling, without either, whitening only (PCA 85 %, regions)",
        fontsize=11,
    )
    return save_figure(fig, out / "fig08_preprocessing.png")


def _fig10_11(sessions, out: Path) -> list[Path]:
    paths = []
    fig, axes = _new(len(sessions), 1, (13, 4.2 * len(sessions)))
    for ax, m in zip(axes[:, 0], sessions):
        tables = [kernel_table(m, s, "test") for s in m.seeds]
        series = {r: [[t.loc[k, r] for t in tables] for k in KERNELS] for r in REGIONS}
        given = {"multiquadric": R.PAPER_MQ_TEST, "linear": R.PAPER_LINEAR_TEST}  # the paper's only kernel numbers
        paper = {r: [given[k][r] if k in given else np.nan for k in KERNELS] for r in REGIONS}
        _bars(ax, list(KERNELS), series, paper)
        ax.set_title(f"{_seeds_note(m, True)}: test MSE per kernel (PCA 85 %, shape chosen on test)", fontsize=9)
    fig.suptitle("Fig. 10 analogue (the paper's is a rendering): the seven RBF kernels", fontsize=11)
    paths.append(save_figure(fig, out / "fig10_kernels.png"))
    fig, axes = _new(1, len(sessions), (7 * len(sessions), 4))
    for ax, m in zip(axes[0], sessions):
        tables = [kernel_table(m, s, "test") for s in m.seeds]
        series = {k: [[t.loc[k, r] for t in tables] for r in REGIONS] for k in GOOD_KERNELS}
        paper = {
            "multiquadric": [R.PAPER_MQ_TEST[r] for r in REGIONS],
            "linear": [R.PAPER_LINEAR_TEST[r] for r in REGIONS],
        }
        _bars(ax, REGIONS, series, paper)
        ax.set_title(f"{_seeds_note(m, True)}", fontsize=9)
    fig.suptitle("Fig. 11 analogue: multiquadric against linear RBFN, test MSE per region (PCA 85 %)", fontsize=11)
    paths.append(save_figure(fig, out / "fig11_mq_linear.png"))
    return paths


def _timing_figure(sessions, out: Path) -> Path:
    fig, axes = _new(1, 1, (7, 3.6))
    ax = axes[0][0]
    keys = [("rbfn_fit_s", "RBFN fit"), ("rbfn_search_s", "RBFN + shape search"), ("ann_fit_s", "one ANN fit")]
    series = {m.name: [m.timing[k].to_numpy() for k, _ in keys] for m in sessions}
    _bars(ax, [label for _, label in keys], series)
    ax.set_ylabel("wall-clock seconds (this machine)")
    ax.set_title("Training time, median and min-max over seeds", fontsize=10)
    return save_figure(fig, out / "timing.png")


FIGURES = [
    "fig05_rbfn_shape.png",
    "fig06_ann_huang.png",
    "fig07_no_whitening.png",
    "fig08_preprocessing.png",
    "fig09_activation.png",
    "fig10_kernels.png",
    "fig11_mq_linear.png",
    "fig12_final_ann.png",
    "timing.png",
]


def write_figures(sessions: list[Measurements], out: Path) -> list[Path]:
    def rbfn_line(m, region):
        v = float(np.median([rbfn_mse(m, s, "paper", "test")[region] for s in m.seeds]))
        return [(v, "black", f"RBFN test {fmt_value(v)} (median)")]

    splits = [(split, split, *SPLIT_STYLE[split], f"ANN {split}") for split in ("train", "val", "test")]
    paths = [_fig5(sessions, out)]
    paths.append(
        _curve_grid(
            sessions,
            out,
            "fig06_ann_huang.png",
            "Fig. 6 analogue: ANN of Huang's topology (sigmoid, PCA 85 %, whitened, "
            "[0,1], lr 0.01 per sample), train / val / test MSE per epoch",
            [("Huang", *s[1:]) for s in splits],
            hlines=rbfn_line,
        )
    )
    paths.append(
        _curve_grid(
            sessions,
            out,
            "fig07_no_whitening.png",
            "Fig. 7 analogue: ANN test MSE with and without whitening and "
            "scaling (Huang's topology, sigmoid; nothing else differs)",
            [
                ("Huang", "test", "tab:red", "-", "with whitening + [0,1]"),
                ("Huang, no whitening, no scaling", "test", "tab:orange", "--", "without either"),
                ("Huang, whitening, no scaling", "test", "tab:brown", ":", "whitening only"),
            ],
            hlines=lambda m, r: [(R.ABOVE, "black", "0.1 (paper)")],
        )
    )
    paths.append(_fig8(sessions, out))
    colors = ("tab:blue", "tab:red", "tab:cyan", "tab:orange")
    paths.append(
        _curve_grid(
            sessions,
            out,
            "fig09_activation.png",
            "Fig. 9 analogue: ANN test MSE per activation and input/target range "
            "(final topologies 10-10 / 15-10 / 25, PCA 85 %, whitened; only activation and range differ)",
            [(v, "test", c, "-" if "sigmoid" in v else "--", v) for v, c in zip(ACTIVATION_COMBOS, colors)],
        )
    )
    paths += _fig10_11(sessions, out)
    paths.append(
        _curve_grid(
            sessions,
            out,
            "fig12_final_ann.png",
            "Fig. 12 analogue: the final ANN (10-10 / 15-10 / 25, sigmoid, PCA 85 %, "
            "whitened, [0,1]), train / val / test MSE per epoch",
            [("sigmoid [0,1]", *s[1:]) for s in splits],
            paper_marks=PAPER_ANN_1500,
            hlines=rbfn_line,
        )
    )
    paths.append(_timing_figure(sessions, out))
    return paths
