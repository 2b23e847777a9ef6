"""Small helpers the notebooks in notebooks/ call, so that their cells stay a few lines each.

- `run_sweep`: one of the project's sweep files, shortened by overrides, run as `retarget-lab -m` in a child
  process (the Hydra app), into a given sweep directory; `load_sweep` then reads it.
- `sweep_rbfn_test`, `sweep_kernel_table`: the RBFN numbers of a kernel sweep's tables.
- `final_ann`, `retarget_session_take`, `test_take`, `plot_take`: fit / retarget / plot a clip of a session.
- `preprocessing_grid`, `plot_preprocessing`: `run_experiment` over preprocessing variants, as a tidy frame.

Figures are matplotlib `Figure`s (no pyplot state); a notebook shows one as a cell's last expression.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from threadpoolctl import threadpool_limits

from retarget_lab.cli.configs import sweeps_root
from retarget_lab.experiments.run import ExperimentResult, run_experiment
from retarget_lab.inference.retarget import TakeResult, retarget_take
from retarget_lab.models import PAPER_ANN
from retarget_lab.pipeline.session import CaptureSession
from retarget_lab.reports.tables import SweepTables
from retarget_lab.reproduction.report import REGIONS, final_topologies, plot_epoch_curves, plot_kernel_bars

DPI = 100
PREPROCESSING_VARIANTS: dict[str, dict] = {
    "paper": {},  # regions, standardise, PCA 85 %, whiten, [0, 1]
    "no regions": {"regions": False},
    "PCA 80 %": {"pca_variance": 0.80},
    "PCA 90 %": {"pca_variance": 0.90},
    "PCA 95 %": {"pca_variance": 0.95},
    "no whitening": {"whiten": False},
    "whitening, no scaling": {"scale": None},
    "no whitening, no scaling": {"whiten": False, "scale": None},
    "scale [-1,1]": {"scale": [-1, 1]},
}

__all__ = [
    "PREPROCESSING_VARIANTS",
    "final_ann",
    "plot_epoch_curves",
    "plot_preprocessing",
    "plot_take",
    "preprocessing_grid",
    "project_root",
    "retarget_session_take",
    "run_sweep",
    "sweep_kernel_table",
    "sweep_rbfn_test",
    "test_take",
]


def project_root() -> Path:
    """The folder whose sweeps/ the sweeps come from: $RETARGET_LAB_ROOT, else the shipped sweeps' root (the
    checkout in an editable install, retarget_lab/conf in a wheel; see retarget_lab.cli.configs.sweeps_root)."""
    return Path(os.environ.get("RETARGET_LAB_ROOT") or sweeps_root())


def run_sweep(name: str, sweep_dir: str | Path, overrides: Sequence[str] = (), timeout: float = 1800) -> Path:
    """Run `retarget-lab -m +sweeps=NAME hydra.sweep.dir=SWEEP_DIR OVERRIDES...` in a child process and return
    the sweep directory. Re-running the same call resumes (finished trials are kept)."""
    sweep_dir = Path(sweep_dir).absolute()
    cmd = [
        sys.executable,
        "-m",
        "retarget_lab.cli.app",
        "-m",
        f"+sweeps={name}",
        f"hydra.sweep.dir={sweep_dir}",
        *overrides,
    ]
    env = {**os.environ, "RETARGET_LAB_ROOT": str(project_root())}
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    if done.returncode != 0:
        tail = "\n".join((done.stderr or done.stdout).strip().splitlines()[-15:])
        raise RuntimeError(f"sweep {name} failed (exit {done.returncode}): {' '.join(cmd)}\n{tail}")
    return sweep_dir


def _done(tables: SweepTables) -> pd.DataFrame:
    t = tables.trials
    return t[t["state"] == "COMPLETE"] if len(t) else t


def sweep_kernel_table(tables: SweepTables, split: str = "test") -> pd.DataFrame:
    """Best `split` MSE per kernel (rows) and region (columns) of an RBF kernel sweep, plus the mean."""
    t = _done(tables)
    regions = [r for r in REGIONS if f"mse/{split}/{r}" in t.columns]
    table = t.groupby("config/model.kernel")[[f"mse/{split}/{r}" for r in regions]].min()
    table.columns = regions
    table["mean"] = table[regions].mean(axis=1)
    return table.sort_values("mean")


def sweep_rbfn_test(tables: SweepTables, kernel: str = "multiquadric") -> dict[str, float]:
    """Test MSE per region of the sweep's best trial (on its objective) with this kernel."""
    t = _done(tables)
    t = t[t["config/model.kernel"] == kernel]
    best = t.loc[t["value"].idxmin()]
    return {r: float(best[f"mse/test/{r}"]) for r in REGIONS if f"mse/test/{r}" in best.index}


def plot_kernels(tables: SweepTables) -> Figure:
    fig = Figure(figsize=(8, 3.6), dpi=DPI)
    plot_kernel_bars(sweep_kernel_table(tables).drop(columns="mean"), fig.subplots(), "Test MSE per RBF kernel")
    fig.tight_layout()
    return fig


def final_ann(session: CaptureSession, epochs: int = 1500) -> dict:
    """The paper's final ANN (section 5.4) as a `model` dict, for the regions this session has, trained with the
    paper's preset (`PAPER_ANN`: PyBrain's per-sample backprop, N(0, 1) initial weights)."""
    hidden = {r: list(h) for r, h in final_topologies().items() if r in session.regions}
    preset = {k: v for k, v in PAPER_ANN.items() if k != "hidden"}
    return {"name": "ann", **preset, "hidden": None, "region_hidden": hidden, "epochs": epochs}


def test_take(session: CaptureSession) -> str:
    """The take that holds the most test frames."""
    return str(session.labels[session.labels["split"] == "test"]["take"].value_counts().idxmax())


def retarget_session_take(result: ExperimentResult, session: CaptureSession, take: str) -> TakeResult:
    return retarget_take(result.retargeter, session.takes[take], session.marker_names, session.rate, name=take)


def plot_take(
    session: CaptureSession,
    take: str,
    curves: Mapping[str, TakeResult],
    shapes: Sequence[str] | None = None,
    n_shapes: int = 6,
) -> Figure:
    """Retargeted weight curves of a take, one panel per shape: each model, the noise-free truth when the
    session has it (`meta["truth"]`), and the labelled frames of the take as dots."""
    truth = (session.meta.get("truth") or {}).get(take)
    labels = session.labels[session.labels["take"] == take]
    first = next(iter(curves.values()))
    names = list(first.shape_names)
    if shapes is None:
        ref = truth if truth is not None else np.nan_to_num(first.weights)
        shapes = [names[i] for i in np.argsort(-np.ptp(np.asarray(ref), axis=0), kind="stable")[:n_shapes]]
    cols = 3
    rows = -(-len(shapes) // cols)
    fig = Figure(figsize=(13, 2.6 * rows), dpi=DPI)
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True)
    t = first.time
    for ax, shape in zip(axes.flat, shapes):
        j = names.index(shape)
        if truth is not None:
            ax.plot(t, np.asarray(truth)[:, j], color="0.3", lw=1.2, label="truth")
        for (name, result), color in zip(curves.items(), ("tab:orange", "tab:blue", "tab:green")):
            ax.plot(t, result.weights[:, j], color=color, lw=1, label=name)
        for split, marker in (("test", "o"), ("val", "s")):
            rows_ = labels[labels["split"] == split]
            ax.plot(
                rows_["frame"] / session.rate,
                rows_[shape],
                marker,
                color="black",
                ms=4,
                ls="",
                mfc="none" if split == "val" else "black",
                label=f"{split} label",
            )
        ax.set_title(shape, fontsize=9)
        ax.set_ylim(-0.05, 1.05)
    for ax in list(axes.flat)[len(shapes) :]:
        ax.set_axis_off()
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"take {take!r}: retargeted weights", fontsize=11)
    fig.tight_layout()
    return fig


def preprocessing_grid(
    session: CaptureSession, models: Mapping[str, Mapping], variants: Mapping[str, Mapping] = PREPROCESSING_VARIANTS
) -> pd.DataFrame:
    """`run_experiment` for every model x preprocessing variant: one row per (model, variant, split, region)
    with the MSE, the mean-predictor MSE, the PCA count of the region and the fit time."""
    rows = []
    for model_name, model in models.items():
        for variant, preprocess in variants.items():
            with threadpool_limits(limits=1):  # tiny matrices: threaded BLAS only adds contention
                m = run_experiment(session, model=model, preprocess=preprocess).metrics
            for split, table in m["mse"].items():
                for region, mse in table.items():
                    rows.append(
                        dict(
                            model=model_name,
                            variant=variant,
                            split=split,
                            region=region,
                            mse=mse,
                            mean_predictor=m["baseline_mse"][split][region],
                            pca_components=m["pca_components"].get(region),
                            fit_seconds=m["fit_seconds"],
                        )
                    )
    return pd.DataFrame(rows)


def plot_preprocessing(grid: pd.DataFrame, split: str = "test") -> Figure:
    """Bars of `split` MSE per variant, one panel per model, one bar per region (overall for whole-face)."""
    models = list(dict.fromkeys(grid["model"]))
    fig = Figure(figsize=(6.5 * len(models), 4), dpi=DPI)
    axes = fig.subplots(1, len(models), squeeze=False)[0]
    for ax, model in zip(axes, models):
        g = grid[(grid["model"] == model) & (grid["split"] == split)]
        table = g.pivot_table(index="variant", columns="region", values="mse", sort=False)
        table = table[[c for c in (*REGIONS, "overall") if c in table.columns]]
        x = np.arange(len(table))
        width = 0.8 / len(table.columns)
        for i, c in enumerate(table.columns):
            ax.bar(x + i * width - 0.4 + width / 2, table[c], width, label=c)
        ax.set_xticks(x, table.index, rotation=35, ha="right", fontsize=8)
        ax.set_yscale("log")
        ax.set_title(f"{model}: {split} MSE", fontsize=10)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return fig


def plot_pca_variance(grid: pd.DataFrame, split: str = "test") -> Figure:
    """`split` MSE (overall) versus PCA variance for each model, from the paper / PCA xx % variants."""
    fig = Figure(figsize=(5, 3.4), dpi=DPI)
    ax = fig.subplots()
    variance = {"paper": 0.85, "PCA 80 %": 0.80, "PCA 90 %": 0.90, "PCA 95 %": 0.95}
    g = grid[grid["variant"].isin(list(variance)) & (grid["split"] == split) & (grid["region"] == "overall")]
    for model, rows in g.groupby("model", sort=False):
        rows = rows.assign(v=rows["variant"].map(variance)).sort_values("v")
        ax.plot(rows["v"], rows["mse"], marker="o", label=model)
    ax.set_xlabel("PCA variance kept")
    ax.set_ylabel(f"overall {split} MSE")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
