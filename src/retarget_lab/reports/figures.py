"""The paper's figures from a sweep's tables, as PNG files (matplotlib's Agg canvas, no pyplot state).

Each `figure_*` returns the matplotlib Figure (tests read its legends and axes), or None when the sweep has no
data for that figure (e.g. no ANN curves, a single kernel: a chart only for a parameter that was swept);
`write_figures` saves them. Selections are made on the objective split (val by default) per region; the plotted
error is the testing error, as in the paper.
"""

from __future__ import annotations

import textwrap
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from retarget_lab.reports.pareto import figure_pareto
from retarget_lab.reports.tables import SweepTables, first_objective

REGION_ORDER = ("upper", "eyes", "lower", "face")
SPLIT_STYLE = {"train": ("tab:blue", "-"), "val": ("tab:green", ":"), "test": ("tab:red", "-")}
DPI = 110


# ---------------------------------------------------------------------------- selections (also used by summary)


def regions(trials: pd.DataFrame) -> list[str]:
    found = {c.split("/")[2] for c in trials.columns if c.startswith("mse/test/")} - {"overall"}
    return sorted(found, key=lambda r: (REGION_ORDER.index(r) if r in REGION_ORDER else len(REGION_ORDER), r))


def objective_split(trials: pd.DataFrame) -> str:
    values = trials.get("config/objective", pd.Series(dtype=object)).dropna().map(first_objective)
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


FIGURES: dict[str, Callable[[SweepTables], Figure | None]] = {}  # file stem -> figure maker, filled below


def write_figures(tables: SweepTables, out_dir: Path) -> list[Path]:
    """Every figure the sweep has data for, into `out_dir`."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for stem, make in FIGURES.items():
        fig = make(tables)
        if fig is not None:
            written.append(_save(fig, out_dir / f"{stem}.png"))
    return written


def figure_best_curves(tables: SweepTables) -> Figure | None:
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
            ax.plot(group["epoch"], group["mse"], color=color, linestyle=style, label=f"{name} MSE")
        _epoch_marks(ax, mine, split)
        _style(ax, f"{region}: trial #{row['number']} ({_network(row)})", "epoch", "MSE", log=True)
    fig.suptitle(f"MSE per epoch of the trial with the lowest final {split} MSE per region")
    return fig


def _epoch_marks(ax, mine: pd.DataFrame, split: str) -> None:
    """The epoch where the selection split's curve is lowest (what an epoch chosen on it would be) as a
    vertical line, and the test curve's own minimum as a cross: both named in the legend, never one for the
    other."""
    chosen = mine[mine["split"] == split]
    if len(chosen):
        at = chosen.loc[chosen["mse"].idxmin(), "epoch"]
        ax.axvline(at, color=SPLIT_STYLE.get(split, ("gray",))[0], alpha=0.6, linewidth=1, linestyle="--",
                   label=f"lowest {split} MSE (epoch {int(at)})")  # fmt: skip
    test = mine[mine["split"] == "test"]
    if len(test) and split != "test":
        low = test.loc[test["mse"].idxmin()]
        ax.plot([low["epoch"]], [low["mse"]], "x", color="tab:red", markersize=8,
                label=f"test minimum (epoch {int(low['epoch'])}; not a selection)")  # fmt: skip


def figure_kernels(tables: SweepTables) -> Figure | None:
    """Testing MSE per RBF kernel and region (paper figures 5 and 10), kernels sorted by their mean testing MSE
    over the regions; only when the sweep tried more than one kernel."""
    trials = tables.trials
    column = "config/model.kernel"
    rbfn = trials[trials.get("config/model.name", pd.Series(index=trials.index, dtype=object)) == "rbfn"]
    if not len(rbfn) or not varying(rbfn, column):
        return None
    table = kernel_table(rbfn)
    if table.empty:
        return None
    fig, axes = _panels(1, width=max(6.0, 1.2 * len(table)))
    _bars(axes[0], table)
    lo, hi = kernel_intervals(rbfn, table)
    _bar_intervals(axes[0], table, lo, hi)
    _style(axes[0], "", "kernel", "testing MSE", log=bool((table.to_numpy() > 0).all()))
    fig.suptitle(
        f"Testing MSE per RBF kernel and region (trial selected on {objective_split(trials)}; "
        "kernels sorted by mean testing MSE)"
    )
    _interval_note(fig, rbfn, lo)
    return fig


def kernel_table(trials: pd.DataFrame) -> pd.DataFrame:
    """kernel x region: the testing MSE of the trial with the lowest objective-split MSE."""
    split = objective_split(trials)
    out = {}
    for region in regions(trials):
        best = best_per(trials, region, split, "config/model.kernel")
        out[region] = best.set_index("config/model.kernel")[f"mse/test/{region}"]
    table = pd.DataFrame(out).dropna(how="all")
    # sorted by value, not by name: the reader looks for the ranking (the mean skips a region a kernel lacks)
    return table.loc[table.mean(axis=1).sort_values(kind="stable").index] if len(table.columns) else table


def figure_shape_parameter(tables: SweepTables) -> Figure | None:
    """Testing MSE versus the RBF shape parameter, per region and kernel (the trial with the best objective per
    kernel), with its selection-split curve where the search stored one. The epsilon the trial chose (the
    minimum of its selection split's curve, what the model uses) is a filled dot on the testing curve; the
    testing curve's own minimum, where it differs, a cross: each named in the legend."""
    shapes, trials = tables.shape_search, tables.trials
    if not len(shapes):
        return None
    keyed = trials.set_index(["study", "number"]) if len(trials) else pd.DataFrame()
    panel_regions = [r for r in REGION_ORDER if r in set(shapes["region"])] + sorted(
        set(shapes["region"]) - set(REGION_ORDER)
    )
    fig, axes = _panels(len(panel_regions))
    picked_on = set()
    for ax, region in zip(axes, panel_regions):
        for kernel, group in shapes[shapes["region"] == region].groupby("kernel", dropna=False):
            line, chosen_on = _shape_lines(group, keyed, objective_split(trials) if len(trials) else "val")
            picked_on.add(chosen_on)
            _shape_curves(ax, kernel, line, chosen_on)
        _shape_legend_marks(ax, picked_on)
        _style(ax, region, "shape parameter (epsilon, scaled input units)", "MSE", log=True)
        if _log_spaced_or_near_zero(shapes.loc[shapes["region"] == region, "epsilon"]):
            _log_x(ax)
    on = "/".join(sorted(picked_on))
    fig.suptitle(f"MSE versus the RBF shape parameter (dot: the epsilon chosen on {on}; cross: the test minimum)")
    return fig


def _shape_lines(group: pd.DataFrame, keyed: pd.DataFrame, split: str) -> tuple[pd.DataFrame, str]:
    """The search of the trial with the best objective among `group`'s trials, and the split it chose on (its
    `model.select_on`, else the sweep's objective split)."""
    runs = group[["study", "trial"]].drop_duplicates()
    scores = [keyed["value"].get((s, t), np.nan) if "value" in keyed else np.nan for s, t in runs.itertuples(False)]
    pick = runs.iloc[int(np.nanargmin(scores))] if not np.all(np.isnan(scores)) else runs.iloc[0]
    line = group[(group["study"] == pick["study"]) & (group["trial"] == pick["trial"])].assign(trial_no=pick["trial"])
    select_on = keyed["config/model.select_on"].get(tuple(pick), None) if "config/model.select_on" in keyed else None
    chosen_on = str(select_on) if select_on in ("train", "val", "test") else split
    if chosen_on not in set(line["split"]):  # a search stored on one split only chose on that one
        chosen_on = str(line["split"].iloc[0])
    return line.sort_values("epsilon"), chosen_on


def _shape_curves(ax, kernel, line: pd.DataFrame, chosen_on: str) -> None:
    shown = "test" if (line["split"] == "test").any() else chosen_on
    test = line[line["split"] == shown]
    name = f"{kernel} (#{line['trial_no'].iloc[0]}) {shown}, chosen on {chosen_on}"
    (drawn,) = ax.plot(test["epsilon"], test["mse"], label=name)
    color = drawn.get_color()
    crit = line[line["split"] == chosen_on]
    if chosen_on != shown:
        ax.plot(crit["epsilon"], crit["mse"], color=color, linestyle=":", label=f"{kernel} {chosen_on}")
    eps = crit.loc[crit["mse"].idxmin(), "epsilon"]
    at = test.iloc[int(np.argmin(np.abs(test["epsilon"].to_numpy(float) - eps)))]
    ax.plot([at["epsilon"]], [at["mse"]], "o", color=color, label="_chosen")
    low = test.loc[test["mse"].idxmin()]
    if low["epsilon"] != at["epsilon"]:
        ax.plot([low["epsilon"]], [low["mse"]], "x", color=color, markersize=8, label="_test minimum")


def _shape_legend_marks(ax, picked_on: set[str]) -> None:
    """One legend entry per kind of mark (black proxies; each curve's marks take its colour)."""
    on = "/".join(sorted(picked_on))
    ax.plot([], [], "o", color="black", label=f"epsilon chosen on {on} (at its test MSE)" if len(picked_on) == 1
            else "epsilon chosen (on the split its line names; at its test MSE)")  # fmt: skip
    if any(line.get_label() == "_test minimum" for line in ax.lines):
        ax.plot([], [], "x", color="black", label="test minimum (not a selection)")


def _log_x(ax) -> None:
    """A log x axis with plain numbers (at 1, 2 and 5 of each decade when it spans less than 30x): otherwise a
    short span gets overlapping minor labels (2x10^-1, 3x10^-1, ...)."""
    ax.set_xscale("log")
    low, high = ax.dataLim.intervalx
    ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0) if high / low < 30 else (1.0,)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())


def _log_spaced_or_near_zero(values: pd.Series) -> bool:
    """A log axis when the values are positive and span a factor of 10 or more: a grid that reaches close to
    zero (or a log-spaced one) puts its action in a sliver of a linear axis."""
    v = pd.to_numeric(values, errors="coerce").dropna().to_numpy(float)
    return bool(len(v) and (v > 0).all() and v.max() / v.min() >= 10)


def figure_activation(tables: SweepTables) -> Figure | None:
    """Sigmoid versus tanh: testing MSE of the best network of each (paper figure 9)."""
    return _compare(tables, ["config/model.activation"], "Sigmoid versus tanh")


WHITEN_SCALE = ["config/preprocess.whiten", "config/preprocess.scale"]


def figure_whitening_scaling(tables: SweepTables) -> Figure | None:
    """With and without whitening and scaling: testing MSE of the best trial of each (paper figure 7)."""
    return _compare(
        tables,
        WHITEN_SCALE,
        "With and without whitening and scaling",
    )


def figure_epochs(tables: SweepTables) -> Figure | None:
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
    return fig


FIGURES.update(
    curves_best=figure_best_curves,
    kernels=figure_kernels,
    shape_parameter=figure_shape_parameter,
    activation=figure_activation,
    whitening_scaling=figure_whitening_scaling,
    epochs=figure_epochs,
    pareto_front=figure_pareto,  # a multi-objective sweep (reports.pareto)
)


# ---------------------------------------------------------------------------- helpers


def _compare(tables: SweepTables, columns: list[str], title: str) -> Figure | None:
    """Per region, the best trial of each value of `columns`: its test curve if it has one, else a bar."""
    trials = tables.trials
    if not any(varying(trials, c) for c in columns):
        return None
    columns = [c for c in columns if varying(trials, c)]  # a setting the sweep never changed is no axis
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
            best = best.sort_values(f"mse/test/{region}", kind="stable")  # bars by value, lowest first
            heights = best.set_index(best.apply(lambda r: label(r, columns), axis=1))[f"mse/test/{region}"]
            _bars(ax, pd.DataFrame({region: heights}))
            _bar_intervals(ax, pd.DataFrame({region: heights}), *_row_intervals(best, region, heights.index))
            _style(ax, region, "", "testing MSE", log=_log_spaced_or_near_zero(heights))
    fig.suptitle(f"{title} (best trial of each on {split})")
    _interval_note(fig, trials, last_epoch=bool(with_curves))
    note = identical_note(trials, columns)
    if note:
        fig.suptitle(f"{fig.get_suptitle()}\n{note}")
    return fig


TIE = 1e-12  # relative: equal up to float round-off, not "close"


def ties(trials: pd.DataFrame, columns: list[str]) -> list[list[str]]:
    """Groups (2 or more) of settings of `columns` whose best trials have the same objective-split and test
    MSE to TIE (relative) in every region: their bars and curves are one result drawn twice."""
    split = objective_split(trials)
    keys = None
    for region in regions(trials):
        best = best_per(trials, region, split, columns)
        names = best.apply(lambda r: label(r, columns), axis=1).tolist()
        values = best[[f"mse/{split}/{region}", f"mse/test/{region}"]].to_numpy(float)
        keys = {n: [] for n in names} if keys is None else keys
        for n, v in zip(names, values):
            keys.setdefault(n, []).append(v)
    if not keys:
        return []
    groups: list[list[str]] = []
    for name, vals in keys.items():
        for g in groups:
            other = keys[g[0]]
            if len(other) == len(vals) and all(np.allclose(a, b, rtol=TIE, atol=0) for a, b in zip(other, vals)):
                g.append(name)
                break
        else:
            groups.append([name])
    return [g for g in groups if len(g) > 1]


def identical_note(trials: pd.DataFrame, columns: list[str]) -> str | None:
    """The figure's (and summary's) sentence for settings that tie: whitening followed by per-component scaling
    is undone by it (each component is rescaled to [0, 1] whatever its variance), so it cannot change a result."""
    groups = ties(trials, [c for c in columns if varying(trials, c)])
    if not groups:
        return None
    text = "; ".join(" = ".join(g) for g in groups)
    scale = complete(trials).get("config/preprocess.scale", pd.Series(dtype=object)).astype(str)
    scaled = not (scale.nunique() == 1 and scale.iloc[0].lower() in ("none", "false", "nan"))
    why = ": whitening is undone by per-component scaling" if scaled and _only_whitening_differs(groups) else ""
    return f"identical{why} ({text}; {TIE:g} relative)"


def _only_whitening_differs(groups: list[list[str]]) -> bool:
    """Each group's settings differ in whiten= only, and none of them leaves the scaling off."""

    def rest(name: str) -> str:
        return ", ".join(p for p in name.split(", ") if not p.startswith("whiten="))

    return all(
        len({rest(n) for n in g}) == 1 and len({n for n in g if "whiten=" in n}) == len(g) and "scale=none" not in g[0]
        for g in groups
    )


def figure_notes(tables: SweepTables) -> dict[str, str]:
    """figure stem -> the note the figure carries about settings that tie (for summary.md's figure list)."""
    columns = {"whitening_scaling": WHITEN_SCALE, "activation": ["config/model.activation"]}
    notes = {}
    for stem, cols in columns.items():
        if any(varying(tables.trials, c) for c in cols):
            note = identical_note(tables.trials, [c for c in cols if c in tables.trials])
            if note:
                notes[stem] = note
    return notes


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


def _wrap_title(fig: Figure) -> None:
    """Wrap the title to the figure's width: a one-panel figure's long title (with its notes) ran off both
    edges."""
    title = fig.get_suptitle()
    if title:
        width = max(40, int(fig.get_figwidth() * 10))
        lines = [w for line in title.split("\n") for w in (textwrap.wrap(line, width) or [""])]
        fig.suptitle("\n".join(lines), fontsize=10)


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
    _wrap_title(fig)
    fig.savefig(path, dpi=DPI)
    return path
