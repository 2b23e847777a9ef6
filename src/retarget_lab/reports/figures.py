"""The paper's figures from a sweep's tables, as PNG files (matplotlib's Agg canvas, no pyplot state).

Each `plot_*` returns the path it wrote, or None when the sweep has no data for that figure (e.g. no ANN
curves, a single kernel). Selections are made on the objective split (val by default) per region; the plotted
error is the testing error, as in the paper.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from retarget_lab.reports.tables import SweepTables

REGION_ORDER = ("upper", "eyes", "lower", "face")
SPLIT_STYLE = {"train": ("tab:blue", "-"), "val": ("tab:green", ":"), "test": ("tab:red", "-")}
DPI = 110


# ---------------------------------------------------------------------------- selections (also used by summary)


def regions(trials: pd.DataFrame) -> list[str]:
    found = {c.split("/")[2] for c in trials.columns if c.startswith("mse/test/")} - {"overall"}
    return sorted(found, key=lambda r: (REGION_ORDER.index(r) if r in REGION_ORDER else len(REGION_ORDER), r))


def objective_split(trials: pd.DataFrame) -> str:
    values = trials.get("config/objective", pd.Series(dtype=object)).dropna()
    values = values[values.isin(["train", "val", "test"])]
    return str(values.mode().iloc[0]) if len(values) else "val"


def complete(trials: pd.DataFrame) -> pd.DataFrame:
    return trials[trials["state"] == "COMPLETE"] if len(trials) else trials


def best_per(trials: pd.DataFrame, region: str, split: str, group: str | list[str] | None = None) -> pd.DataFrame:
    """The COMPLETE trial with the lowest `mse/<split>/<region>` (per `group`, when given)."""
    column = f"mse/{split}/{region}"
    done = complete(trials)
    if column not in done.columns:
        return done.iloc[0:0]
    done = done[done[column].notna()]
    if not len(done):
        return done
    if group is None:
        return done.loc[[done[column].idxmin()]]
    return done.loc[done.groupby(group, dropna=False)[column].idxmin()]


def varying(trials: pd.DataFrame, column: str) -> bool:
    return column in trials.columns and complete(trials)[column].astype(str).nunique() > 1


def label(row: pd.Series, columns: list[str]) -> str:
    return ", ".join(f"{c.removeprefix('config/').split('.')[-1]}={row[c]}" for c in columns)


# ---------------------------------------------------------------------------- figures


def write_figures(tables: SweepTables, out_dir: Path) -> list[Path]:
    """Every figure the sweep has data for, into `out_dir`."""
    out_dir.mkdir(parents=True, exist_ok=True)
    makers: list[Callable[[SweepTables, Path], Path | None]] = [
        plot_best_curves,
        plot_kernels,
        plot_shape_parameter,
        plot_activation,
        plot_whitening_scaling,
        plot_epochs,
    ]
    return [path for make in makers if (path := make(tables, out_dir)) is not None]


def plot_best_curves(tables: SweepTables, out_dir: Path) -> Path | None:
    """Train and test MSE versus epoch for the best trial of each region (paper figures 6, 7 and 12)."""
    curves, trials = tables.curves, tables.trials
    curves = curves[curves["source"] == "job"] if len(curves) else curves
    if not len(curves) or not len(trials):
        return None
    split = objective_split(trials)
    panels = []
    for region in regions(trials):
        best = best_per(trials[trials["number"].isin(curves["trial"])], region, split)
        if len(best):
            row = best.iloc[0]
            mine = curves[(curves["study"] == row["study"]) & (curves["trial"] == row["number"])]
            mine = mine[mine["region"] == region]
            if len(mine):
                panels.append((region, row, mine))
    if not panels:
        return None
    fig, axes = _panels(len(panels))
    for ax, (region, row, mine) in zip(axes, panels):
        for name, group in mine.groupby("split"):
            color, style = SPLIT_STYLE.get(str(name), ("gray", "-"))
            ax.plot(group["epoch"], group["mse"], color=color, linestyle=style, label=f"{name}")
        test = mine[mine["split"] == "test"]
        if len(test):
            low = test.loc[test["mse"].idxmin()]
            ax.axvline(low["epoch"], color="tab:red", alpha=0.3, linewidth=1)
        _style(ax, f"{region}: trial #{row['number']} ({_network(row)})", "epoch", "MSE", log=True)
    fig.suptitle(f"Training and testing MSE per epoch (best trial per region on {split})")
    return _save(fig, out_dir / "curves_best.png")


def plot_kernels(tables: SweepTables, out_dir: Path) -> Path | None:
    """Testing MSE per RBF kernel and region (paper figures 5 and 10)."""
    trials = tables.trials
    column = "config/model.kernel"
    rbfn = trials[trials.get("config/model.name", pd.Series(index=trials.index, dtype=object)) == "rbfn"]
    if not len(rbfn) or column not in rbfn or not len(complete(rbfn)):
        return None
    table = kernel_table(rbfn)
    if table.empty:
        return None
    fig, axes = _panels(1, width=max(6.0, 1.2 * len(table)))
    _bars(axes[0], table)
    lo, hi = kernel_intervals(rbfn, table)
    _bar_intervals(axes[0], table, lo, hi)
    _style(axes[0], "", "kernel", "testing MSE", log=bool((table.to_numpy() > 0).all()))
    fig.suptitle(f"Testing MSE per RBF kernel and region (trial selected on {objective_split(trials)})")
    _interval_note(fig, rbfn, lo)
    return _save(fig, out_dir / "kernels.png")


def kernel_table(trials: pd.DataFrame) -> pd.DataFrame:
    """kernel x region: the testing MSE of the trial with the lowest objective-split MSE."""
    split = objective_split(trials)
    out = {}
    for region in regions(trials):
        best = best_per(trials, region, split, "config/model.kernel")
        out[region] = best.set_index("config/model.kernel")[f"mse/test/{region}"]
    return pd.DataFrame(out).dropna(how="all")


def plot_shape_parameter(tables: SweepTables, out_dir: Path) -> Path | None:
    """Testing (else validation) MSE versus the RBF shape parameter, per region and kernel."""
    shapes, trials = tables.shape_search, tables.trials
    if not len(shapes):
        return None
    split = "test" if (shapes["split"] == "test").any() else str(shapes["split"].iloc[0])
    shapes = shapes[shapes["split"] == split]
    keyed = trials.set_index(["study", "number"])["value"] if len(trials) else pd.Series(dtype=float)
    panel_regions = [r for r in REGION_ORDER if r in set(shapes["region"])] + sorted(
        set(shapes["region"]) - set(REGION_ORDER)
    )
    fig, axes = _panels(len(panel_regions))
    for ax, region in zip(axes, panel_regions):
        mine = shapes[shapes["region"] == region]
        for kernel, group in mine.groupby("kernel", dropna=False):
            # one curve per kernel: the trial with the best objective among those that searched on `split`
            runs = group[["study", "trial"]].drop_duplicates()
            scores = [keyed.get((s, t), np.nan) for s, t in runs.itertuples(index=False)]
            pick = runs.iloc[int(np.nanargmin(scores))] if not np.all(np.isnan(scores)) else runs.iloc[0]
            line = group[(group["study"] == pick["study"]) & (group["trial"] == pick["trial"])]
            line = line.sort_values("epsilon")
            ax.plot(line["epsilon"], line["mse"], label=f"{kernel} (#{pick['trial']})")
            low = line.loc[line["mse"].idxmin()]
            ax.plot([low["epsilon"]], [low["mse"]], "o", color=ax.lines[-1].get_color())
        _style(ax, region, "shape parameter (epsilon)", f"{'testing' if split == 'test' else split} MSE", log=True)
    fig.suptitle(f"{'Testing' if split == 'test' else split.capitalize()} MSE versus the RBF shape parameter")
    return _save(fig, out_dir / "shape_parameter.png")


def plot_activation(tables: SweepTables, out_dir: Path) -> Path | None:
    """Sigmoid versus tanh: testing MSE of the best network of each (paper figure 9)."""
    return _compare(tables, ["config/model.activation"], out_dir / "activation.png", "Sigmoid versus tanh")


def plot_whitening_scaling(tables: SweepTables, out_dir: Path) -> Path | None:
    """With and without whitening and scaling: testing MSE of the best trial of each (paper figure 7)."""
    return _compare(
        tables,
        ["config/preprocess.whiten", "config/preprocess.scale"],
        out_dir / "whitening_scaling.png",
        "With and without whitening and scaling",
    )


def plot_epochs(tables: SweepTables, out_dir: Path) -> Path | None:
    """Final training and testing MSE versus the number of epochs trained (the paper's refinement, 5.3)."""
    column = "config/model.epochs"
    trials = tables.trials
    if column in trials:  # only trials that train for epochs (an RBFN study beside an ANN one has "none")
        epochs = pd.to_numeric(trials[column], errors="coerce")
        trials = trials[epochs.notna()].assign(**{column: epochs[epochs.notna()].astype(int)})
    if not varying(trials, column):
        return None
    split = objective_split(trials)
    panel_regions = regions(trials)
    fig, axes = _panels(len(panel_regions))
    for ax, region in zip(axes, panel_regions):
        best = best_per(trials, region, split, column).sort_values(column)
        for name in ("train", "test"):
            color, style = SPLIT_STYLE[name]
            ax.plot(best[column], best[f"mse/{name}/{region}"], marker="o", color=color, linestyle=style, label=name)
        _point_intervals(ax, best[column], best, region, SPLIT_STYLE["test"][0])
        _style(ax, region, "epochs", "MSE", log=True)
    fig.suptitle("MSE after training for N epochs")
    _interval_note(fig, trials)
    return _save(fig, out_dir / "epochs.png")


# ---------------------------------------------------------------------------- helpers


def _compare(tables: SweepTables, columns: list[str], path: Path, title: str) -> Path | None:
    """Per region, the best trial of each value of `columns`: its test curve if it has one, else a bar."""
    trials = tables.trials
    if not any(varying(trials, c) for c in columns):
        return None
    columns = [c for c in columns if c in trials.columns]
    split = objective_split(trials)
    curves = tables.curves
    curves = curves[(curves["source"] == "job") & (curves["split"] == "test")] if len(curves) else curves
    panel_regions = regions(trials)
    picks = {r: best_per(trials, r, split, columns) for r in panel_regions}
    with_curves = len(curves) and any(p["number"].isin(curves["trial"]).any() for p in picks.values())
    fig, axes = _panels(len(panel_regions))
    for ax, region in zip(axes, panel_regions):
        best = picks[region]
        if with_curves:
            for _, row in best.iterrows():
                line = curves[
                    (curves["study"] == row["study"])
                    & (curves["trial"] == row["number"])
                    & (curves["region"] == region)
                ]
                if len(line):
                    ax.plot(line["epoch"], line["mse"], label=label(row, columns))
                    # at the last epoch, each curve's bar a little to the right of the previous one's
                    end = line["epoch"].max() * (1 + 0.015 * (len(ax.lines) - 1))
                    _point_intervals(ax, [end], best.loc[[row.name]], region, ax.lines[-1].get_color())
            _style(ax, region, "epoch", "testing MSE", log=True)
        else:
            heights = best.set_index(best.apply(lambda r: label(r, columns), axis=1))[f"mse/test/{region}"]
            _bars(ax, pd.DataFrame({region: heights}))
            _bar_intervals(ax, pd.DataFrame({region: heights}), *_row_intervals(best, region, heights.index))
            _style(ax, region, "", "testing MSE")
    fig.suptitle(f"{title} (best trial of each on {split})")
    _interval_note(fig, trials, last_epoch=bool(with_curves))
    return _save(fig, path)


# ---------------------------------------------------------------------------- interval bars
# Each trial's test MSE rests on a handful of frames (9 in the paper): the error bars are its 95 % bootstrap
# interval over those frames, or blocks of neighbouring ones (mse_lo / mse_hi, tables.frame_intervals). A trial
# without per-frame errors (an older sweep) gets no bar rather than a made-up one.


def kernel_intervals(trials: pd.DataFrame, table: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """kernel x region: mse_lo / mse_hi of the test MSE of the trials `kernel_table` picked (NaN: none)."""
    split = objective_split(trials)
    lo, hi = {}, {}
    for region in table.columns:
        best = best_per(trials, region, split, "config/model.kernel").set_index("config/model.kernel")
        for name, out in ((f"mse_lo/test/{region}", lo), (f"mse_hi/test/{region}", hi)):
            out[region] = best[name] if name in best else pd.Series(np.nan, index=best.index)
    return pd.DataFrame(lo).reindex_like(table), pd.DataFrame(hi).reindex_like(table)


def _row_intervals(rows: pd.DataFrame, region: str, index) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One-column lo / hi tables of `rows` (in order), indexed like the bars they go on."""
    out = []
    for name in (f"mse_lo/test/{region}", f"mse_hi/test/{region}"):
        values = rows[name].to_numpy(float) if name in rows else np.full(len(rows), np.nan)
        out.append(pd.DataFrame({region: values}, index=index))
    return out[0], out[1]


def _bar_intervals(ax, table: pd.DataFrame, lo: pd.DataFrame, hi: pd.DataFrame) -> None:
    """Error bars from lo to hi on the bars `_bars` drew for `table` (same positions)."""
    x = np.arange(len(table))
    width = 0.8 / max(len(table.columns), 1)
    for i, column in enumerate(table.columns):
        _errorbar(ax, x + (i - (len(table.columns) - 1) / 2) * width, table[column], lo[column], hi[column], "black")


def _point_intervals(ax, x, rows: pd.DataFrame, region: str, color: str) -> None:
    """Error bars on points at `x` whose heights are the rows' test MSE."""
    lo, hi = _row_intervals(rows, region, rows.index)
    _errorbar(ax, np.asarray(x, dtype=float), rows[f"mse/test/{region}"], lo[region], hi[region], color)


def _errorbar(ax, x: np.ndarray, value: pd.Series, lo: pd.Series, hi: pd.Series, color: str) -> None:
    value, lo, hi = (np.asarray(v, dtype=float) for v in (value, lo, hi))
    ok = np.isfinite(value) & np.isfinite(lo) & np.isfinite(hi)
    if ok.any():  # the interval holds the MSE itself; clip round-off so matplotlib gets non-negative lengths
        below, above = np.clip(value[ok] - lo[ok], 0, None), np.clip(hi[ok] - value[ok], 0, None)
        ax.errorbar(x[ok], value[ok], yerr=[below, above], fmt="none", ecolor=color, elinewidth=1, capsize=3)


def _interval_note(fig: Figure, trials: pd.DataFrame, lo: pd.DataFrame | None = None, last_epoch=False) -> None:
    """Say what the error bars are, under the title (nothing when no trial has intervals)."""
    if not any(c.startswith("mse_lo/test/") for c in trials.columns) or (lo is not None and lo.isna().all().all()):
        return
    columns = [c for c in trials.columns if c.startswith("ci_unit/test/")]
    units = pd.unique(trials[columns].to_numpy().ravel()) if columns else []
    units = [u for u in units if isinstance(u, str)]
    frames = pd.to_numeric(trials.get("n_frames/test", pd.Series(dtype=float)), errors="coerce").dropna()
    n = f"{int(frames.median())} " if len(frames) and frames.nunique() == 1 else ""
    unit = f"({units[0]})" if len(units) == 1 else f"over the {n}test frames or blocks of them (ci_unit)"
    where = " (at each curve's last epoch)" if last_epoch else ""
    text = fig.get_suptitle()
    fig.suptitle(f"{text}\nerror bars{where}: 95 % CI of the test MSE {unit}")


def _network(row: pd.Series) -> str:
    hidden = row.get("config/model.hidden")
    if isinstance(hidden, str) and hidden not in ("none", ""):
        return f"hidden {hidden}"
    kernel = row.get("config/model.kernel")
    return str(kernel) if isinstance(kernel, str) and kernel != "none" else str(row.get("config/model.name", ""))


def _panels(n: int, width: float = 4.2) -> tuple[Figure, list]:
    fig = Figure(figsize=(width * n if n > 1 else width + 1.8, 3.6), layout="constrained")
    axes = fig.subplots(1, n, squeeze=False)[0]
    return fig, list(axes)


def _bars(ax, table: pd.DataFrame) -> None:
    """Grouped bars: one group per row of `table`, one bar per column."""
    x = np.arange(len(table))
    width = 0.8 / max(len(table.columns), 1)
    for i, column in enumerate(table.columns):
        ax.bar(x + (i - (len(table.columns) - 1) / 2) * width, table[column].to_numpy(float), width, label=column)
    ax.set_xticks(x, [str(i) for i in table.index], rotation=30, ha="right", fontsize=8)


def _style(ax, title: str, xlabel: str, ylabel: str, log: bool = False) -> None:
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if log:
        ax.set_yscale("log")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    return path
