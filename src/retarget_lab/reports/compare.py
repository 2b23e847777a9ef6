"""`retarget-lab-compare DIR [DIR ...] --out OUT`: every model family side by side (docs/beyond_paper.md).

Reads every finished run (a folder with metrics.json, config.json and predictions.csv) under the given run or
sweep folders and writes into OUT:
- runs.csv: one row per run: session, model, poses (n, selection, seed), the labelled test frames' MSE with its
  95 % bootstrap interval over those frames, or blocks of neighbouring ones (retarget_lab.evaluation.uncertainty;
  test_ci_unit says which), the every-frame MSE and its baseline,
  the smoothness ratio (predicted over true mean absolute second difference), the roughness itself (the
  predicted curves' mean absolute second difference), the active weights per frame (|w| > 0.01,
  pipeline.postprocess.ACTIVE_THRESHOLD) on every frame and on the labelled test frames, beside the truth's,
  the run's postprocess, the fit time;
- families.csv and compare.md: per session and model, at each session's largest number of poses: the median
  over the runs (seeds) of each number, with the test interval of the median run and the range over runs;
- poses.csv and figures/mse_vs_poses.png: every-frame and test MSE against the number of training poses, per
  model and selection, median over seeds with a band from the lowest to the highest seed;
- figures/every_frame.png: per session, the 9-frame test MSE beside the every-frame MSE, the smoothness
  ratio, and the active weights per frame beside the truth's, per model;
- with --curves SHAPE: figures/curves.png, that shape's predicted curve of every model (runs on all poses)
  beside the truth over 8 s of the performance take where the truth moves it most (each session is rebuilt
  from its run's config.json data section, each model loaded from the run's model/ folder).
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from retarget_lab.errors import RetargetError  # noqa: E402
from retarget_lab.evaluation.uncertainty import bootstrap_interval, median_range  # noqa: E402
from retarget_lab.io.run_files import write_csv  # noqa: E402
from retarget_lab.io.safefile import MAX_TEXT_BYTES, read_text, regular_file  # noqa: E402

MODEL_ORDER = ("rbfn", "ann", "krr", "gp", "gp-iso", "rbfi")
POSTPROCESS_ORDER = ("none", "clip", "savgol", "one_euro")  # pipeline.postprocess.NAMES: a model's rows in this order


# ---------------------------------------------------------------------------------------------- loading
def find_runs(sources: list[Path]) -> list[Path]:
    """Every folder under `sources` holding a finished run (metrics.json beside config.json)."""
    runs = []
    for src in sources:
        if not src.is_dir():
            raise RetargetError(str(src), "no such run or sweep folder")
        runs += sorted(p.parent for p in src.rglob("metrics.json") if (p.parent / "config.json").is_file())
    if not runs:
        raise RetargetError(str(sources[0]), "holds no finished run (metrics.json and config.json)")
    return runs


def model_label(config: dict) -> str:
    """The model family, with the GP's isotropic variant told apart from the ARD one, and a postprocess other
    than none after a '+' with its parameters in its config's order (rbfn+savgol(9,2)): a filtered model is
    another row, and so is each filter setting."""
    model = config.get("model", {})
    name = model.get("name", "?")
    name = "gp-iso" if name == "gp" and model.get("ard") is False else name
    post = dict(config.get("postprocess") or {"name": "none"})
    kind = post.pop("name", "none")
    if kind == "none":
        return name
    return f"{name}+{kind}" + (f"({','.join(f'{v:g}' for v in post.values())})" if post else "")


def labelled_test_errors(run: Path) -> pd.Series:
    """Squared error per labelled test frame, averaged over its shapes (uncertainty.frame_errors' "overall"),
    indexed by (take, frame): the keys the interval needs to resample neighbouring frames together."""
    regular_file(run / "predictions.csv", limit=MAX_TEXT_BYTES)  # a FIFO would block pandas; io/safefile.py
    table = pd.read_csv(run / "predictions.csv")
    test = table[table["split"] == "test"]
    if test.empty:
        return pd.Series([], dtype=float, index=pd.MultiIndex.from_tuples([], names=["take", "frame"]))
    err = (test["prediction"] - test["label"]) ** 2
    # a frame with a NaN prediction in any shape is NaN, as uncertainty.frame_errors makes it
    per_frame = err.groupby([test["take"], test["frame"]], sort=False).agg(  # the split's frame order
        lambda e: e.mean() if e.notna().all() else np.nan
    )
    return per_frame.astype(float)


def run_row(run: Path) -> dict:
    metrics = json.loads(read_text(run / "metrics.json"))
    config = json.loads(read_text(run / "config.json"))
    poses = metrics.get("poses") or {}
    per_frame = labelled_test_errors(run)
    errors = per_frame.to_numpy(dtype=float)
    takes, frames = (per_frame.index.get_level_values(k).to_numpy() for k in ("take", "frame"))
    interval = bootstrap_interval(errors, takes, frames)
    lo, hi = interval
    every = metrics.get("every_frame") or {}
    smooth = every.get("smoothness") or {}
    active = metrics.get("active_weights") or {}
    every_active = every.get("active_weights") or {}
    return {
        "run": str(run),
        "session": metrics.get("provenance", {}).get("data", {}).get("session", "?"),
        "model": model_label(config),
        "poses": poses.get("n", metrics["n_frames"]["train"]),
        "selection": poses.get("selection", "all"),
        "pose_seed": poses.get("seed", 0),
        "test_mse": metrics["mse"].get("test", {}).get("overall", np.nan),
        "test_lo": lo,
        "test_hi": hi,
        "n_test": int(np.isfinite(errors).sum()),
        "test_ci_unit": interval.unit,
        "test_ci_n": interval.short,
        "every_mse": every.get("mse", {}).get("overall", np.nan),
        "every_baseline": every.get("baseline_mse", {}).get("overall", np.nan),
        "smooth_ratio": _number(smooth.get("ratio")),
        "roughness": _number(smooth.get("pred")),
        "active_every": _number(every_active.get("pred")),
        "active_truth": _number(every_active.get("truth")),
        "active_test": _number((active.get("test") or {}).get("pred")),
        "postprocess": (metrics.get("postprocess") or {}).get("name", "none"),
        "fit_seconds": metrics.get("fit_seconds", np.nan),
    }


def _number(v) -> float:
    """A metrics.json number, NaN where a run has none (null, or a run older than the key)."""
    return np.nan if v is None else float(v)


def load_runs(sources: list[Path]) -> pd.DataFrame:
    rows = [run_row(r) for r in find_runs(sources)]
    table = pd.DataFrame(rows)
    order = {m: i for i, m in enumerate(MODEL_ORDER)}
    table["_order"] = table["model"].map(lambda m: order.get(m.split("+")[0], len(order)))
    table["_post"] = table["postprocess"].map(lambda p: POSTPROCESS_ORDER.index(p) if p in POSTPROCESS_ORDER else 9)
    keys = ["session", "_order", "_post", "model", "poses", "selection", "pose_seed"]
    return table.sort_values(keys).drop(columns=["_order", "_post"])


# ---------------------------------------------------------------------------------------------- tables
def _median_range_columns(group: pd.DataFrame, columns: list[str]) -> dict:
    out = {}
    for col in columns:
        med, lo, hi = median_range(group[col].to_numpy(dtype=float))
        out |= {col: med, f"{col}_min": lo, f"{col}_max": hi}
    return out


FAMILY_COLUMNS = ["test_mse", "every_mse", "smooth_ratio", "roughness", "active_every", "active_test"]


def families(table: pd.DataFrame) -> pd.DataFrame:
    """Per session and model, at the session's largest pose count: medians over runs and their ranges, and
    the bootstrap interval of the median-test-MSE run."""
    rows = []
    for session, part in table.groupby("session", sort=False):
        full = part[part["poses"] == part["poses"].max()]
        for model, group in full.groupby("model", sort=False):
            mid = group.iloc[int(np.argsort(group["test_mse"].to_numpy())[len(group) // 2])]
            rows.append(
                {"session": session, "model": model, "poses": int(group["poses"].iloc[0]), "runs": len(group)}
                | _median_range_columns(group, [*FAMILY_COLUMNS, "fit_seconds"])
                | {"test_lo": mid["test_lo"], "test_hi": mid["test_hi"], "n_test": int(mid["n_test"])}
                | {"test_ci_n": mid["test_ci_n"]}
                | {"every_baseline": float(group["every_baseline"].median())}
                | {"active_truth": float(group["active_truth"].median())}
            )
    return pd.DataFrame(rows)


def pose_curves(table: pd.DataFrame) -> pd.DataFrame:
    """Per session, model, selection and pose count: medians and ranges over the seeds."""
    keys = ["session", "model", "selection", "poses"]
    rows = [
        dict(zip(keys, k)) | {"runs": len(g)} | _median_range_columns(g, ["test_mse", "every_mse", "smooth_ratio"])
        for k, g in table.groupby(keys, sort=False)
    ]
    return pd.DataFrame(rows)


def markdown(fam: pd.DataFrame, curves: pd.DataFrame) -> str:
    lines = ["# Model families side by side", ""]
    lines += [
        "MSE in weight units. test: the labelled test frames (95 % bootstrap interval of the median run, over its",
        "frames, or over blocks of neighbouring frames where their errors are correlated: runs.csv test_ci_unit);",
        "every frame: all frames of the performance clips with truth; smoothness: predicted / true mean absolute",
        "second difference (1 = as smooth as the truth); roughness: the predicted curves' mean absolute second",
        "difference; active / frame: weights above 0.01 per frame, every frame (the truth's in brackets) and the",
        "labelled test frames. A model+filter row ran with that postprocess. Medians over runs, [min, max] over",
        "runs where runs > 1.",
        "",
    ]
    for session, part in fam.groupby("session", sort=False):
        lines += [f"## {session} ({int(part['poses'].iloc[0])} training poses)", ""]
        lines += [
            "| model | runs | test MSE [95 % CI] | every-frame MSE | active / frame (truth) | active / test frame "
            "| roughness | smoothness | fit s |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for _, r in part.iterrows():
            lines.append(
                f"| {r['model']} | {r['runs']} | {r['test_mse']:.5f} [{r['test_lo']:.5f}, {r['test_hi']:.5f}] "
                f"({r['test_ci_n']}) | {r['every_mse']:.5f}{_spread(r, 'every_mse')} | "
                f"{r['active_every']:.1f} ({r['active_truth']:.1f}) | {r['active_test']:.1f} | "
                f"{r['roughness']:.4f} | {r['smooth_ratio']:.1f} | {r['fit_seconds']:.2f} |"
            )
        lines += [f"| mean pose (baseline) | | | {part['every_baseline'].median():.5f} | | | | | |", ""]
    if curves["poses"].nunique() > 1:
        lines += ["## Every-frame MSE against the number of training poses (median [min, max] over seeds)", ""]
        for (session, selection), part in curves.groupby(["session", "selection"], sort=False):
            sizes = sorted(part["poses"].unique())
            lines += [f"### {session}, {selection} poses", ""]
            lines += ["| model | " + " | ".join(str(n) for n in sizes) + " |", "|---" * (len(sizes) + 1) + "|"]
            for model, g in part.groupby("model", sort=False):
                cells = {int(r["poses"]): f"{r['every_mse']:.4f}{_spread(r, 'every_mse', 4)}" for _, r in g.iterrows()}
                lines.append(f"| {model} | " + " | ".join(cells.get(int(n), "") for n in sizes) + " |")
            lines.append("")
    return "\n".join(lines) + "\n"


def _spread(row, col: str, digits: int = 5) -> str:
    lo, hi = row.get(f"{col}_min"), row.get(f"{col}_max")
    if lo is None or not np.isfinite(lo) or lo == hi:
        return ""
    return f" [{lo:.{digits}f}, {hi:.{digits}f}]"


# ---------------------------------------------------------------------------------------------- figures
def plot_mse_vs_poses(curves: pd.DataFrame, path: Path) -> Path | None:
    """Sessions with more than one pose count; the runs on all poses (no selection) are left out of it."""
    curves = curves[curves["selection"] != "all"]
    sessions = [s for s, g in curves.groupby("session", sort=False) if g["poses"].nunique() > 1]
    if not sessions:
        return None
    fig, axes = plt.subplots(len(sessions), 2, figsize=(11, 4 * len(sessions)), squeeze=False)
    colors = {m: f"C{i}" for i, m in enumerate(MODEL_ORDER)}
    titles = ("every frame of the performance", "labelled test frames")
    for row, session in zip(axes, sessions):
        part = curves[curves["session"] == session]
        for ax, col, title in zip(row, ("every_mse", "test_mse"), titles):
            for (model, selection), g in part.groupby(["model", "selection"], sort=False):
                g = g.sort_values("poses")
                style = "-" if selection == "farthest" else "--"
                label = f"{model} {selection}"
                ax.plot(g["poses"], g[col], style, marker="o", ms=3, color=colors.get(model), label=label)
                ax.fill_between(g["poses"], g[f"{col}_min"], g[f"{col}_max"], color=colors.get(model), alpha=0.1)
            ax.set(xlabel="training poses", ylabel="MSE (weight units)", title=f"{session}: {title}", yscale="log")
            ax.grid(alpha=0.3)
        row[0].legend(fontsize=7, ncol=2)
    fig.suptitle(
        "MSE against the number of labelled poses (solid: farthest-first, dashed: random; median over seeds, "
        "band: min-max)"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_every_frame(fam: pd.DataFrame, path: Path) -> Path:
    sessions = list(dict.fromkeys(fam["session"]))
    fig, axes = plt.subplots(len(sessions), 3, figsize=(16, 3.6 * len(sessions)), squeeze=False)
    for row, session in zip(axes, sessions):
        part = fam[fam["session"] == session]
        _plot_active(row[2], part, session)
        x = np.arange(len(part))
        ax = row[0]
        err = np.vstack([part["test_mse"] - part["test_lo"], part["test_hi"] - part["test_mse"]]).clip(min=0)
        ax.bar(x - 0.2, part["test_mse"], 0.4, yerr=err, capsize=3, label="labelled test frames (95 % CI)")
        ax.bar(x + 0.2, part["every_mse"], 0.4, label="every frame of the clips")
        ax.axhline(part["every_baseline"].median(), color="0.4", ls=":", label="mean pose, every frame")
        ax.set(xticks=x, xticklabels=part["model"], ylabel="MSE (weight units)", title=f"{session}: error")
        ax.legend(fontsize=7)
        ax = row[1]
        ax.bar(x, part["smooth_ratio"], 0.6, color="C2")
        ax.axhline(1.0, color="0.4", ls=":")
        ax.set(
            xticks=x,
            xticklabels=part["model"],
            ylabel="predicted / true |2nd difference|",
            title=f"{session}: jitter (1 = as smooth as the truth)",
            yscale="log",
        )
        for ax in row:  # model+filter labels are long: slanted, so they do not run into each other
            plt.setp(ax.get_xticklabels(), rotation=25, ha="right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_active(ax, part: pd.DataFrame, session: str) -> None:
    """Sparsity beside the error: active weights per frame (|w| > 0.01) of each model, every frame and labelled
    test frames, with the truth's as a line."""
    x = np.arange(len(part))
    ax.bar(x - 0.2, part["active_every"], 0.4, color="C4", label="every frame")
    ax.bar(x + 0.2, part["active_test"], 0.4, color="C5", label="labelled test frames")
    truth = part["active_truth"].median()
    if np.isfinite(truth):
        ax.axhline(truth, color="0.4", ls=":", label="truth, every frame")
    ax.set(xticks=x, xticklabels=part["model"], ylabel="weights > 0.01 per frame", title=f"{session}: sparsity")
    ax.legend(fontsize=7)


def _session_of(run: Path):
    """The run's session, rebuilt from config.json's data section (its factory called with the other keys)."""
    import importlib

    spec = dict(json.loads(read_text(run / "config.json"))["data"])
    module, _, name = spec.pop("_target_").rpartition(".")
    return getattr(importlib.import_module(module), name)(**spec)


def _take_curves(model_dir: Path, take: np.ndarray, rate: float) -> np.ndarray:
    """A saved model's weights for every frame of a take, after the postprocess its run recorded (model.json
    meta), filtered over the whole take as the run measured it."""
    from retarget_lab.io.model_files import load_retargeter, read_postprocess
    from retarget_lab.pipeline.postprocess import Postprocess

    rt = load_retargeter(model_dir)
    post = Postprocess.from_options(read_postprocess(model_dir))
    return post.apply(rt.predict(take), rate, [rt.region_shapes_[r] for r in rt.regions])


def plot_clip_curves(table: pd.DataFrame, shape: str, path: Path, seconds: float = 8.0) -> Path:
    from retarget_lab.evaluation.every_frame import performance_truth

    runs = table[table["selection"] == "all"].drop_duplicates(["session", "model"])
    if runs.empty:
        raise RetargetError("--curves", "no run on all training poses to draw")
    sessions = list(dict.fromkeys(runs["session"]))
    fig, axes = plt.subplots(len(sessions), 1, figsize=(11, 3.4 * len(sessions)), squeeze=False)
    for ax, session_name in zip(axes[:, 0], sessions):
        part = runs[runs["session"] == session_name]
        session = _session_of(Path(part["run"].iloc[0]))
        if shape not in session.shape_names:
            raise RetargetError("--curves", f"session {session_name!r} has no blendshape {shape!r}")
        j = session.shape_names.index(shape)
        parts = performance_truth(session)
        take = max(parts, key=lambda t: np.var(parts[t][0][:, j]))
        truth, mask = parts[take]
        start = int(np.argmax(mask))
        frames = np.arange(start, min(len(truth), start + int(seconds * session.rate)))
        t = frames / session.rate
        ax.plot(t, truth[frames, j], color="k", lw=2.0, label="truth")
        for _, r in part.iterrows():
            pred = _take_curves(Path(r["run"]) / "model", session.takes[take], session.rate)[frames]
            ax.plot(t, pred[:, j], lw=0.9, label=r["model"])
        ax.set(xlabel=f"{take}: seconds", ylabel=f"{shape} weight", title=f"{session_name}: {shape}, every frame")
        ax.legend(fontsize=7, ncol=len(part) + 1)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------- the command
def compare(sources: list[Path], out: Path, curves: str | None = None) -> list[Path]:
    """Load the runs, write the tables, compare.md and the figures into `out`; returns the paths written."""
    table = load_runs(sources)
    fam, curve_table = families(table), pose_curves(table)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, frame in (("runs.csv", table), ("families.csv", fam), ("poses.csv", curve_table)):
        write_csv(out / name, frame)
        written.append(out / name)
    (out / "compare.md").write_text(markdown(fam, curve_table))
    written.append(out / "compare.md")
    written.append(plot_every_frame(fam, out / "figures" / "every_frame.png"))
    figure = plot_mse_vs_poses(curve_table, out / "figures" / "mse_vs_poses.png")
    written += [figure] if figure else []
    if curves is not None:
        written.append(plot_clip_curves(table, curves, out / "figures" / "curves.png"))
    return written
