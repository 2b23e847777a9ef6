"""The analogues of the paper's figures 5-12 (and the timing), one row per session, seed bands."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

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
    if fig.get_layout_engine() is None:  # a figure with a legend outside its panels lays itself out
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
            ax.plot(
                [R.PAPER_FINAL_EPOCHS], [paper[region]], marker="*", color="tab:purple", ms=10, ls="", label="paper"
            )
        ax.axvline(R.PAPER_FINAL_EPOCHS, color="0.7", lw=0.8, label=f"{R.PAPER_FINAL_EPOCHS} epochs (paper's final)")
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


SEEDS_BAND = "shaded: min-max over seeds"


def _band_legend(ax, **kwargs) -> None:
    """The legend with one entry for the bands (every band is the min-max over seeds of its line's colour)."""
    handles, labels = ax.get_legend_handles_labels()
    if any(isinstance(c, PolyCollection) for c in ax.collections):
        handles.append(Patch(color="0.5", alpha=0.3, lw=0))
        labels.append(SEEDS_BAND)
    ax.legend(handles, labels, fontsize=LEGEND, **kwargs)


def _fig5(sessions: list[Measurements], out: Path) -> Path:
    return save_figure(figure5(sessions), out / "fig05_rbfn_shape.png")


def figure5(sessions: list[Measurements]) -> Figure:
    """Per session and region: the multiquadric RBFN's test and val MSE over the shape grid (median and
    min-max over seeds), each seed's choice on val and on test as a mark on that seed's own test curve, and
    the medians of those choices as vertical lines named as such (a median of choices need not sit at the
    median curve's minimum)."""
    cols = [*REGIONS, "face"]
    fig = Figure(figsize=(17, 3.6 * len(sessions) + 1.6), dpi=DPI, layout="constrained")
    axes = fig.subplots(len(sessions), 4, squeeze=False)
    for row, m in zip(axes, sessions):
        for ax, region in zip(row, cols):
            _fig5_panel(ax, m, region)
    handles, labels = axes[0][0].get_legend_handles_labels()
    handles.append(Patch(color="0.5", alpha=0.3, lw=0))
    fig.legend(handles, [*labels, SEEDS_BAND], loc="outside lower center", ncol=3, fontsize=LEGEND)
    fig.suptitle(
        "Fig. 5 analogue: multiquadric RBFN MSE against the shape parameter (PCA 85 %, whitened, [0,1]; "
        f"{len(sessions[0].seeds)} seeds; the paper's grid reached 0)",
        fontsize=11,
    )
    return fig


def _fig5_panel(ax, m: Measurements, region: str) -> None:
    variant = "no_regions" if region == "face" else "paper"
    sel = m.selection[(m.selection["variant"] == variant) & (m.selection["region"] == region)]
    lo = max(sel.groupby("seed")["epsilon"].min())
    hi = min(sel.groupby("seed")["epsilon"].max())
    x = np.geomspace(lo, hi, 200)
    for split, color, ls in (("test", "tab:red", "-"), ("val", "tab:green", ":")):
        ys = np.vstack([np.interp(x, g["epsilon"], g["mse"]) for _, g in sel[sel["split"] == split].groupby("seed")])
        _band(ax, x, ys, color, f"RBFN {split} MSE (median over seeds)", ls)
    tests = {s: g.sort_values("epsilon") for s, g in sel[sel["split"] == "test"].groupby("seed")}
    for i, g in enumerate(tests.values()):  # each seed's own grid: its choices below sit on its own line
        ax.plot(g["epsilon"], g["mse"], color="tab:red", lw=0.6, alpha=0.6,
                label="RBFN test MSE, each seed (its own grid)" if i == 0 else None)  # fmt: skip
    medians = []
    for on, marker, color in (("val", "o", "tab:green"), ("test", "x", "black")):
        chosen = {s: float(shape_choice(m, s, variant, on).loc[region, "epsilon"]) for s in m.seeds}
        at = [np.interp(e, tests[s]["epsilon"], tests[s]["mse"]) for s, e in chosen.items()]
        what = "its test MSE" if on == "val" else "its minimum"
        ax.plot(list(chosen.values()), at, marker, color=color, ms=6, ls="",
                label=f"ε chosen on {on}, each seed (on its test line, at {what})")  # fmt: skip
        medians.append(float(np.median(list(chosen.values()))))
        ax.axvline(medians[-1], color=color, lw=1, ls="--" if on == "test" else "-.",
                   label=f"median of the seeds' choices on {on}")  # fmt: skip
    ax.axhline(PAPER_RBFN[region], color="tab:purple", lw=1, ls=(0, (1, 1)),
               label="paper's minimum test MSE (at shape 0)")  # fmt: skip
    ax.set_title(
        f"{m.name}: {region}\nmedian choice on val {fmt_value(medians[0])}, on test {fmt_value(medians[1])}",
        fontsize=9,
    )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("shape parameter ε (scaled [0,1] input units, log)")
    ax.set_ylabel(MSE_LABEL)
    ax.grid(alpha=0.3)


def _curve_grid(sessions, out: Path, name: str, title: str, lines, paper_marks=None, hlines=None) -> Path:
    return save_figure(curve_grid(sessions, title, lines, paper_marks, hlines), out / name)


def curve_grid(sessions, title: str, lines, paper_marks=None, hlines=None) -> Figure:
    """One row per session, one column per region: `lines` = [(variant, split, color, ls, label)], each the
    median over seeds; test lines get their min-max band, val and train lines (thinner) none."""
    fig, axes = _new(len(sessions), 3, (18.5, 4.4 * len(sessions)))
    for row, m in zip(axes, sessions):
        for ax, region in zip(row, REGIONS):
            for variant, split, color, ls, label in lines:
                ys = _curves(m, variant, region, split)
                epochs = np.arange(1, ys.shape[1] + 1)
                if split == "test":
                    _band(ax, epochs, ys, color, f"{label} (median)", ls)
                else:
                    ax.plot(epochs, np.median(ys, axis=0), color=color, ls=ls, lw=0.9, label=f"{label} (median)")
            ax.axvspan(1000, 1500, color="0.85", alpha=0.5, lw=0, label="1000-1500 epochs (paper's optimum)")
            for value, color, label in hlines(m, region) if hlines else []:
                ax.axhline(value, color=color, lw=1, ls="--", label=label)
            if paper_marks and region in paper_marks:
                ax.plot(
                    [R.PAPER_FINAL_EPOCHS],
                    [paper_marks[region]],
                    marker="*",
                    color="tab:purple",
                    ms=12,
                    ls="",
                    label=f"paper's test MSE at {R.PAPER_FINAL_EPOCHS} epochs",
                )
            ax.set_yscale("log")
            ax.set_xlabel(EPOCH_LABEL)
            ax.set_ylabel(MSE_LABEL)
            ax.set_title(f"{_seeds_note(m)}: {region}", fontsize=9)
            ax.grid(alpha=0.3)
        _band_legend(row[-1], loc="upper left", bbox_to_anchor=(1.02, 1.0))  # beside the panels, over no curve
    fig.suptitle(title, fontsize=11)
    return fig


def _split_lines(variants: Sequence[tuple[str, str, str, str]], splits=("test", "val", "train")) -> list[tuple]:
    """(variant, color, test line style, label) -> one line per split: test as given, val dotted, train
    dash-dotted, in the variant's colour, each named with its split."""
    styles = {"val": ":", "train": "-."}
    return [
        (v, split, color, ls if split == "test" else styles[split], f"{label}, {split}")
        for v, color, ls, label in variants
        for split in splits
    ]


# figs. 7 and 9 show the val curve beside each test curve (the val curve is what a selection would use), fig. 7
# the train curve too; fig. 9 leaves train out: four variants' train curves crowd out the test ones
FIG7_LINES = _split_lines(
    [
        ("Huang", "tab:red", "-", "with whitening + [0,1]"),
        ("Huang, no whitening, no scaling", "tab:orange", "--", "without either"),
        ("Huang, whitening, no scaling", "tab:brown", "-", "whitening only"),
    ]
)
FIG9_LINES = _split_lines(
    [
        (v, c, "-" if "sigmoid" in v else "--", v)
        for v, c in zip(ACTIVATION_COMBOS, ("tab:blue", "tab:red", "tab:cyan", "tab:orange"))
    ],
    ("test", "val"),
)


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
    _bar_legend(ax)


WHISKER = "bar: median, whisker: min-max over seeds"


def _bar_legend(ax) -> None:
    """The legend of `_bars`' axes, with an entry for the whiskers (a black bar with caps)."""
    handles, labels = ax.get_legend_handles_labels()
    handles.append(Line2D([], [], color="black", lw=1.2, marker="_", markersize=7, markeredgewidth=1.2))
    ax.legend([*handles], [*labels, WHISKER], fontsize=LEGEND)


PREPROCESSING_LABELS = ("whitening + [0,1] scaling", "neither", "whitening only")


def _fig8(sessions, out: Path) -> Path:
    return save_figure(figure8(sessions), out / "fig08_preprocessing.png")


def figure8(sessions) -> Figure:
    """The ANN's test MSE at 1500 epochs (the paper's epoch count, the number the claims' "paper" selection
    uses) and the RBFN's, per preprocessing variant: never a minimum over 5000 epochs picked on test."""
    fig, axes = _new(len(sessions), 2, (15, 4.4 * len(sessions)))
    for row, m in zip(axes, sessions):
        series = {
            v: [[ann_at(m, s, v, "test", "at_1500")[r] for s in m.seeds] for r in REGIONS]
            for v in ("Huang", "Huang, no whitening, no scaling", "Huang, whitening, no scaling")
        }
        _bars(row[0], REGIONS, dict(zip(PREPROCESSING_LABELS, series.values())))
        row[0].axhline(R.ABOVE, color="black", ls="--", lw=0.8, label="0.1 (paper)")
        _bar_legend(row[0])
        row[0].set_title(
            f"{_seeds_note(m, True)}: ANN (Huang's topology, sigmoid) test MSE at {R.PAPER_FINAL_EPOCHS} epochs",
            fontsize=9,
        )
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
    return fig


def _fig10_11(sessions, out: Path) -> list[Path]:
    paths = []
    fig, axes = _new(len(sessions), 1, (13, 4.2 * len(sessions)))
    for ax, m in zip(axes[:, 0], sessions):
        tables = [kernel_table(m, s, "test") for s in m.seeds]
        # kernels by value (the median over seeds of the mean over regions), not in the registry's order
        kernels = sorted(KERNELS, key=lambda k: float(np.median([t.loc[k, "mean"] for t in tables])))
        series = {r: [[t.loc[k, r] for t in tables] for k in kernels] for r in REGIONS}
        given = {"multiquadric": R.PAPER_MQ_TEST, "linear": R.PAPER_LINEAR_TEST}  # the paper's only kernel numbers
        paper = {r: [given[k][r] if k in given else np.nan for k in kernels] for r in REGIONS}
        _bars(ax, kernels, series, paper)
        ax.set_title(
            f"{_seeds_note(m, True)}: test MSE per kernel, sorted by value (PCA 85 %, shape chosen on test)",
            fontsize=9,
        )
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
        return [(v, "black", "RBFN test MSE (median over seeds)")]  # one legend for all panels: no value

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
            "Fig. 7 analogue: ANN train / val / test MSE with and without whitening and "
            "scaling (Huang's topology, sigmoid; nothing else differs)",
            FIG7_LINES,
            hlines=lambda m, r: [(R.ABOVE, "black", "0.1 (paper)")],
        )
    )
    paths.append(_fig8(sessions, out))
    paths.append(
        _curve_grid(
            sessions,
            out,
            "fig09_activation.png",
            "Fig. 9 analogue: ANN test and val MSE per activation and input/target range "
            "(final topologies 10-10 / 15-10 / 25, PCA 85 %, whitened; only activation and range differ)",
            FIG9_LINES,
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
