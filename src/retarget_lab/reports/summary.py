"""summary.md: the best configuration per model and region, the kernels table, where the test error bottoms
out over the epochs, and links to the figures."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from retarget_lab.reports.figures import best_per, complete, figure_notes, kernel_table, objective_split, regions
from retarget_lab.reports.pareto import pareto_section
from retarget_lab.reports.tables import SweepTables, rank_agreement

STATES = ("COMPLETE", "PRUNED", "FAIL", "RUNNING", "WAITING")


def write_summary(tables: SweepTables, figures: Sequence[Path], path: Path) -> Path:
    path.write_text(summary_markdown(tables, [f.relative_to(path.parent) for f in figures]))
    return path


def summary_markdown(tables: SweepTables, figures: Sequence[Path] = ()) -> str:
    trials = tables.trials
    lines = [f"# Sweep report: {', '.join(tables.studies)}", ""]
    if not len(trials):
        return "\n".join([*lines, "No trials yet.", ""])
    states = trials["state"].value_counts()
    lines += [
        f"{len(trials)} trials: " + ", ".join(f"{states[s]} {s.lower()}" for s in STATES if s in states) + ".",
        "",
    ]
    split = objective_split(trials)
    lines += pareto_section(trials, tables.params)  # a multi-objective sweep's front (nothing otherwise)
    lines += _best_section(tables, split)
    lines += _kernel_section(trials)
    lines += _epoch_section(tables, split)
    lines += _warnings_section(trials)
    lines += _failures(trials)
    if figures:
        notes = figure_notes(tables)  # what a figure draws twice is said here too, not only on the figure
        lines += ["## Figures", ""]
        lines += [f"- [{f.stem}]({f.as_posix()})" + (f": {notes[f.stem]}" if f.stem in notes else "") for f in figures]
        lines += [""]
    lines += [
        "Tables (one pandas call each): `pd.read_parquet('trials.parquet')`, `curves.parquet`, "
        "`shape_search.parquet` (CSV beside the trials and shape search; curves.csv with `--curves-csv`); or "
        "`retarget_lab.reports.load_sweep(SWEEP_DIR)`.",
        "",
    ]
    return "\n".join(lines)


def _best_section(tables: SweepTables, split: str) -> list[str]:
    trials = tables.trials
    lines = [
        "## Best configuration per model and region",
        "",
        f"Selected on the {split} frames (the sweep's objective); the paper selected on the test frames, shown "
        "in the last columns (optimistic: the test error of a trial picked on the test frames).",
        "",
        f"| study | model | region | trial | {split} MSE | test MSE | configuration | best on test | its test MSE |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    models = trials.get("config/model.name", pd.Series(["?"] * len(trials), index=trials.index)).fillna("?")
    for (study, model), mine in trials.groupby([trials["study"], models], sort=False):
        for region in regions(mine):
            best = best_per(mine, region, split)
            on_test = best_per(mine, region, "test")
            if not len(best):
                continue
            row, test_row = best.iloc[0], on_test.iloc[0]
            lines.append(
                f"| {study} | {model} | {region} | #{row['number']} | {_ci(row, split, region)} | "
                f"{_ci(row, 'test', region)} | {_config(row, tables.params)} | "
                f"#{test_row['number']} | {_ci(test_row, 'test', region)} |"
            )
    lines += [
        "",
        "MSE [a–b]: the 95 % bootstrap interval over the labelled frames (n frames), or over blocks of "
        "neighbouring frames where their errors are correlated (n blocks; trials.parquet's ci_unit says which); "
        "'no keys': a run from before the frames' takes were stored, resampled frame by frame as if independent. "
        "Where two trials' intervals overlap, the frames cannot tell them apart.",
        "",
    ]
    return [*lines, *_rank_section(trials)]


def _warnings_section(trials: pd.DataFrame) -> list[str]:
    """How many trials warned, and of what: a choice on the edge of its grid or a curve still falling at its end
    means the sweep's range, not the data, set the result."""
    if "warnings" not in trials or not trials["warnings"].notna().any():
        return []
    warned = trials[trials["warnings"].notna()]
    kinds = {"shape parameter on the edge of its grid": "edge of its grid", "lowest at the last epoch": "last epoch"}
    lines = ["## Warnings", ""]
    for text, key in kinds.items():
        hits = warned[warned["warnings"].str.contains(key, regex=False)]
        if len(hits):
            numbers = ", ".join(f"#{n}" for n in hits["number"].head(12)) + (" ..." if len(hits) > 12 else "")
            lines.append(f"- {text}: {len(hits)} of {len(trials)} trials ({numbers})")
    lines += ["", "Each trial's text is in the `warnings` column of trials.parquet.", ""]
    return lines


def _ci(row: pd.Series, split: str, region: str) -> str:
    """The MSE with its bootstrap interval over frames, when the trial stored its per-frame errors."""
    text = _fmt(row[f"mse/{split}/{region}"])
    lo, hi = row.get(f"mse_lo/{split}/{region}"), row.get(f"mse_hi/{split}/{region}")
    if lo is None or hi is None or pd.isna(lo) or pd.isna(hi):
        return text
    unit = row.get(f"ci_n/{split}/{region}")
    unit = unit if isinstance(unit, str) else f"{int(row.get(f'n_frames/{split}', 0))} frames"
    return f"{text} [{_fmt(lo)}–{_fmt(hi)}] ({unit})"


def _rank_section(trials: pd.DataFrame) -> list[str]:
    """Does the val ranking of the trials predict their test ranking? One row per study and region."""
    table = rank_agreement(trials)
    if not len(table):
        return []
    lines = [
        "## Does selecting on val pick what is best on test?",
        "",
        "Spearman rank correlation of the trials' val and test MSE per region (1: the same order; near 0: the "
        "val pick is a lottery on test), and the test MSE of the val pick against the best test MSE.",
        "",
        "| study | region | trials | Spearman val-test | test MSE of the val pick | best test MSE |",
        "|---|---|---|---|---|---|",
    ]
    for r in table.itertuples():
        lines.append(
            f"| {r.study} | {r.region} | {r.trials} | {r.spearman:.2f} | {_fmt(r.val_pick_test)} | "
            f"{_fmt(r.best_test)} |"
        )
    return [*lines, ""]


def _kernel_section(trials: pd.DataFrame) -> list[str]:
    column = "config/model.kernel"
    if column not in trials or "config/model.name" not in trials:
        return []
    rbfn = trials[trials["config/model.name"] == "rbfn"]
    if not len(complete(rbfn)):
        return []
    table = kernel_table(rbfn)
    if table.empty:
        return []
    lines = [
        "## RBF kernels",
        "",
        f"Testing MSE per kernel and region (the trial with the lowest {objective_split(trials)} MSE per kernel; "
        "sorted by the mean over the regions).",
        "",
        "| kernel | " + " | ".join(table.columns) + " |",
        "|---|" + "---|" * len(table.columns),
    ]
    for kernel, row in table.iterrows():
        lines.append(f"| {kernel} | " + " | ".join(_fmt(v) for v in row) + " |")
    return [*lines, ""]


def _epoch_section(tables: SweepTables, split: str) -> list[str]:
    curves, trials = tables.curves, tables.trials
    curves = curves[(curves["source"] == "job") & (curves["split"] == "test")] if len(curves) else curves
    if not len(curves):
        return []
    lines = [
        "## Where the test error is lowest over the epochs",
        "",
        f"For the best trial per region (on {split}): the epoch of its minimum testing MSE.",
        "",
        "| region | trial | network | epochs trained | min test MSE | at epoch | final test MSE |",
        "|---|---|---|---|---|---|---|",
    ]
    for region in regions(trials):
        best = best_per(trials[trials["number"].isin(curves["trial"])], region, split)
        if not len(best):
            continue
        row = best.iloc[0]
        line = curves[(curves["study"] == row["study"]) & (curves["trial"] == row["number"])]
        line = line[line["region"] == region].sort_values("epoch")
        if not len(line):
            continue
        low = line.loc[line["mse"].idxmin()]
        network = row.get("config/model.hidden", "")
        lines.append(
            f"| {region} | #{row['number']} | {network} | {int(line['epoch'].max())} | {_fmt(low['mse'])} | "
            f"{int(low['epoch'])} | {_fmt(line['mse'].iloc[-1])} |"
        )
    return [*lines, ""]


def _failures(trials: pd.DataFrame) -> list[str]:
    failed = trials[trials["state"] == "FAIL"]
    if not len(failed):
        return []
    lines = ["## Failed trials", ""]
    for _, row in failed.head(20).iterrows():
        lines.append(f"- #{row['number']} ({row['study']}): {row.get('fail_reason') or 'no reason recorded'}")
    if len(failed) > 20:
        lines.append(f"- ... and {len(failed) - 20} more (trials.csv, column fail_reason)")
    return [*lines, ""]


def _config(row: pd.Series, params: Sequence[str]) -> str:
    shown = [p for p in params if p in row.index and not (isinstance(row[p], float) and pd.isna(row[p]))]
    return "; ".join(f"`{p}={row[p]}`" for p in shown) or "-"


def _fmt(value: object) -> str:
    try:
        return f"{float(value):.4g}"
    except (TypeError, ValueError):
        return str(value)
