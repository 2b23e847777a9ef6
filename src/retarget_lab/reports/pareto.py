"""A multi-objective sweep's Pareto front (`hydra.sweeper.direction: [minimize, minimize]`, `objective: [val,
fit_seconds]`): the trials no other trial beats in every objective, as a figure and a summary.md table."""

from __future__ import annotations

import pandas as pd
from matplotlib.figure import Figure

from retarget_lab.reports.tables import SweepTables

DIRECTIONS = "directions"  # trials column (tables.load_sweeps): the study's directions, "minimize,maximize"


def value_columns(trials: pd.DataFrame) -> list[str]:
    """`value`, `value_1`, ...: one per objective; [] for a single-objective sweep."""
    extra = sorted((c for c in trials.columns if c.startswith("value_")), key=lambda c: int(c.split("_")[1]))
    return ["value", *extra] if extra else []


def objective_names(trials: pd.DataFrame, n: int) -> list[str]:
    """Axis names: the objective list's entries ("[val,fit_seconds]": val MSE, fit_seconds), else value, value_1."""
    text = next(iter(trials.get("config/objective", pd.Series(dtype=object)).dropna()), None)
    names = text.strip("[]").split(",") if isinstance(text, str) and text.startswith("[") else []
    if len(names) != n:
        return ["value", *(f"value_{i}" for i in range(1, n))]
    return [f"{names[0]} MSE", *names[1:]]


def pareto_trials(trials: pd.DataFrame) -> pd.DataFrame:
    """The COMPLETE trials on the front (per study), sorted by the first objective; empty if single-objective."""
    columns = value_columns(trials)
    if not columns or not len(trials):
        return trials.iloc[0:0]
    fronts = []
    for _, group in trials[trials["state"] == "COMPLETE"].dropna(subset=columns).groupby("study"):
        text = group[DIRECTIONS].iloc[0] if DIRECTIONS in group else None
        directions = str(text).split(",") if isinstance(text, str) else ["minimize"] * len(columns)
        signed = group[columns] * [1.0 if d == "minimize" else -1.0 for d in directions]
        points = signed.to_numpy()
        keep = [not ((points <= p).all(axis=1) & (points < p).any(axis=1)).any() for p in points]
        fronts.append(group[keep])
    front = pd.concat(fronts) if fronts else trials.iloc[0:0]
    return front.sort_values(["study", "value"])


def figure_pareto(tables: SweepTables) -> Figure | None:
    """The first two objectives of every complete trial, the front's trials marked, numbered and joined."""
    trials = tables.trials
    columns = value_columns(trials)
    front = pareto_trials(trials)
    if not len(front):
        return None
    done = trials[trials["state"] == "COMPLETE"]
    x, y = columns[:2]
    fig = Figure(figsize=(6, 4.5))
    ax = fig.subplots()
    ax.scatter(done[x], done[y], s=14, color="0.65", label="complete trials")
    ax.plot(
        front[x], front[y], "o-", color="tab:red", label=f"Pareto front ({len(front)} trial{'s' * (len(front) != 1)})"
    )
    for _, row in front.iterrows():
        ax.annotate(f"#{int(row['number'])}", (row[x], row[y]), textcoords="offset points", xytext=(4, 4), fontsize=7)
    names = objective_names(trials, len(columns))
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    ax.set_title("Pareto front of the sweep's objectives")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def pareto_section(trials: pd.DataFrame, params: list[str]) -> list[str]:
    """summary.md's table of the front: trial, each objective, the params."""
    front = pareto_trials(trials)
    if not len(front):
        return []
    columns = value_columns(trials)
    names = objective_names(trials, len(columns))
    count = f"{len(front)} trial{'s' * (len(front) != 1)}"
    lines = ["## Pareto front", "", f"{count} that no other trial beats in every objective.", ""]
    lines += ["| study | trial | " + " | ".join(names) + " | params |", "|---" * (len(names) + 3) + "|"]
    for _, row in front.iterrows():
        values = " | ".join(f"{row[c]:.6g}" for c in columns)
        shown = ", ".join(f"{p}={row[p]}" for p in params if p in row and pd.notna(row[p]))
        lines.append(f"| {row['study']} | #{int(row['number'])} | {values} | {shown} |")
    return [*lines, ""]
