"""The paper's model searches as library functions, each run as one batched computation.

- `paper_ann_search`: the ANN topology search of section 5.3, 3 regions x 4 PCA variances x about 30
  topologies shrinking from Huang's, every network trained at once by `train_population`, with the train, val
  and test MSE of every network after every epoch.
- `rbf_kernel_study`: the RBF kernel study of section 5.2, 7 kernels x the shape-parameter grid x regions x
  PCA variances, each grid solved as one stacked linear solve (`rbf_grid_predict`).

Both use the project's own preprocessing (`Retargeter.fit_preprocessing` / `encode` / `encode_weights`), fitted on
the training frames per PCA variance, and report MSE in weight units (model-unit MSE / target_gain ** 2).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
import pandas as pd

from retarget_lab.defaults import group_defaults
from retarget_lab.errors import RetargetError
from retarget_lab.experiments.run import fit_on_usable
from retarget_lab.models import KERNELS, SHAPED_KERNELS, ANNRegressor, huang_topology, shape_grid, shrink_topologies
from retarget_lab.models.ann import PAPER_ANN
from retarget_lab.models.population import NetSpec, PopulationCallback, train_population
from retarget_lab.models.rbfn_batched import rbf_grid_predict
from retarget_lab.pipeline.retargeter import Retargeter
from retarget_lab.pipeline.session import CaptureSession

PAPER_VARIANCES = (0.80, 0.85, 0.90, 0.95)
EVAL_SPLITS = ("val", "test")
RBFN = group_defaults("model", "rbfn")  # the shape grid's defaults (conf/model/rbfn.yaml)


class SearchResult(NamedTuple):
    networks: pd.DataFrame  # one row per network
    curves: pd.DataFrame  # network, region, split, epoch, mse (weight units)


# ---------------------------------------------------------------------------------------------- data
def encode_session(
    session: CaptureSession, pca_variance: float, preprocess: Mapping | None = None
) -> tuple[Retargeter, dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]]:
    """The preprocessing fitted on the training frames for one PCA variance, and every labelled split encoded:
    {split: {region: (inputs, targets)}}. Labelled frames with a missing marker are left out, as everywhere
    (`experiment.labelled_splits`)."""
    session.validate()
    options = {**dict(preprocess or {}), "pca_variance": pca_variance}
    rt = Retargeter(session.layout, ANNRegressor(), **options)
    splits = fit_on_usable(rt, session)  # frames with a missing or implausible marker left out, as in run_experiment
    encoded = {}
    for split, (frames, weights) in splits.items():
        inputs, targets = rt.encode(frames), rt.encode_weights(weights)
        encoded[split] = {region: (inputs[region], targets[region]) for region in rt.regions}
    return rt, encoded


def _regions(rt: Retargeter, regions: Sequence[str] | None) -> list[str]:
    if regions is None:
        return list(rt.regions)
    unknown = [r for r in regions if r not in rt.regions]
    if unknown:
        raise RetargetError("regions", f"unknown region {unknown[0]!r} (regions: {', '.join(rt.regions)})")
    return list(regions)


def search_start(n_outputs: int, n_train: int, step: int = 5) -> tuple[int, int]:
    """Huang's topology for the region, each layer rounded to the nearest multiple of `step` (halves up, at
    least `step`): the paper's chosen (10, 10), (15, 10) and (25,) all lie on such grids."""
    return tuple(max(step, step * math.floor(h / step + 0.5)) for h in huang_topology(n_outputs, n_train))


def search_topologies(
    n_outputs: int, n_train: int, start: tuple[int, ...] | None = None, step: int = 5, min_size: int = 5
) -> list[tuple[int, ...]]:
    """The topologies the paper's search trains for one region: `start` (default: the region's Huang topology,
    `search_start`) shrunk in steps of `step`, single-layer variants included (`shrink_topologies`). The one
    definition that `paper_ann_search` and sweeps/ann_search.yaml (via `ann_search_grid`) both follow."""
    return shrink_topologies(tuple(start or search_start(n_outputs, n_train, step)), step, min_size)


def ann_search_grid(session: CaptureSession, preprocess: Mapping | None = None, **options) -> list[dict]:
    """The search's (region, topology) pairs for `session`: [{"region": ..., "hidden": [...]}, ...], in
    `paper_ann_search`'s order (regions, then topologies): each region from its own Huang topology (`search_start`)
    shrunk in steps of 5. sweeps/ann_search.yaml builds its grid with it at sweep start (`${ann_grid:}`, the
    sweeper's resolver). `preprocess`: the sweep's preprocess options (which regions there are; the PCA variance
    does not matter: the topologies depend on the outputs and training rows only). `options`: start / step /
    min_size as for `search_topologies`."""
    rt, encoded = encode_session(session, PAPER_VARIANCES[0], preprocess)  # the training rows as the search sees them
    pairs = []
    for region in rt.regions:
        x, y = encoded["train"][region]
        pairs += [{"region": region, "hidden": list(h)} for h in search_topologies(y.shape[1], len(x), **options)]
    return pairs


def describe_grid(pairs: Sequence[Mapping]) -> str:
    """'upper 12 from 20-10, eyes 25 from 25-20, ...': each region's network count and start (its first)."""
    regions: dict[str, list] = {}
    for pair in pairs:
        regions.setdefault(pair["region"], []).append(pair["hidden"])
    return ", ".join(f"{r} {len(h)} from {'-'.join(map(str, h[0]))}" for r, h in regions.items())


def ann_search_choice(session: CaptureSession | None = None) -> str:
    """`ann_search_grid` (of the embedded session by default) in the sweeper's choice() syntax."""
    if session is None:
        from retarget_lab.data.embedded import make_session

        session = make_session()
    pairs = ann_search_grid(session)
    items = (f"{{region: {p['region']}, hidden: [{','.join(map(str, p['hidden']))}]}}" for p in pairs)
    return f"choice({', '.join(items)})"


# ---------------------------------------------------------------------------------------------- ANN search
def paper_ann_search(
    session: CaptureSession,
    variances: Sequence[float] = PAPER_VARIANCES,
    regions: Sequence[str] | None = None,
    activations: Sequence[str] = ("sigmoid",),
    epochs: int = 5000,
    start: tuple[int, ...] | None = None,
    step: int = 5,
    min_size: int = 5,
    trainer: str = PAPER_ANN["trainer"],
    optimizer: str = PAPER_ANN["optimizer"],
    learning_rate: float = PAPER_ANN["learning_rate"],
    loss_reduction: str = PAPER_ANN["loss_reduction"],
    init: str = PAPER_ANN["init"],
    seed: int = 0,
    preprocess: Mapping | None = None,
    callback: PopulationCallback | None = None,
    device: str = "cpu",
    threads: int | None = 1,
    workers: int = 1,
) -> SearchResult:
    """The paper's ANN search (section 5.3): for every region x PCA variance x activation, every topology of
    `shrink_topologies(start, step, min_size)`, trained on the training poses for `epochs` epochs, with the
    train, val and test MSE (weight units) after every epoch. `start` None is each region's Huang topology
    rounded to multiples of `step` (`search_start`); `start=(25, 25)` gives exactly 30 topologies per region.
    The training defaults are the paper's preset (`PAPER_ANN`: PyBrain's per-sample backprop, N(0, 1) weights);
    trainer="batch", init="uniform" is the full-batch variant. All networks train together
    (`train_population`); `callback` is its per-epoch population callback."""
    specs, X, Y, evals, rows = [], [], [], {s: ([], []) for s in EVAL_SPLITS}, []
    gains = {}
    for variance in variances:
        rt, encoded = encode_session(session, variance, preprocess)
        missing = [s for s in EVAL_SPLITS if s not in encoded]
        if missing:
            raise RetargetError("data", f"the session has no {missing[0]!r} frames to measure the search on")
        gains[variance] = rt.target_gain
        for region in _regions(rt, regions):
            x, y = encoded["train"][region]
            for activation in activations:
                for hidden in search_topologies(y.shape[1], len(x), start, step, min_size):
                    specs.append(
                        NetSpec(hidden, activation, optimizer, learning_rate, loss_reduction, init, seed, None, trainer)
                    )
                    X.append(x)
                    Y.append(y)
                    for split in EVAL_SPLITS:
                        evals[split][0].append(encoded[split][region][0])
                        evals[split][1].append(encoded[split][region][1])
                    rows.append(
                        dict(
                            network=len(rows), region=region, pca_variance=variance, n_inputs=x.shape[1],
                            n_outputs=y.shape[1], hidden="-".join(map(str, hidden)), n_layers=len(hidden),
                            activation=activation,
                        )
                    )  # fmt: skip
    results = train_population(
        specs, X, Y, evals={s: tuple(v) for s, v in evals.items()}, epochs=epochs, callback=callback,
        device=device, threads=threads, workers=workers,
    )  # fmt: skip

    curve_parts = []
    for row, result in zip(rows, results):
        g2 = gains[row["pca_variance"]] ** 2
        curves = {"train": result.train_curve / g2} | {s: c / g2 for s, c in result.eval_curves.items()}
        row.update(epochs_trained=result.n_epochs_trained, stop_reason=result.stop_reason)
        for split, curve in curves.items():
            row[f"final_{split}_mse"] = float(curve[-1]) if len(curve) else np.nan
            if split != "train":
                best = int(np.argmin(curve)) if len(curve) else -1
                row[f"best_{split}_mse"] = float(curve[best]) if len(curve) else np.nan
                row[f"best_{split}_epoch"] = best + 1
            curve_parts.append((row["network"], row["region"], split, curve))
    return SearchResult(pd.DataFrame(rows), _curves_frame(curve_parts))


def _curves_frame(parts: list[tuple[int, str, str, np.ndarray]]) -> pd.DataFrame:
    """One row per (network, split, epoch), built from whole arrays (millions of rows for the full search)."""
    lengths = np.array([len(p[3]) for p in parts], dtype=np.int64)
    return pd.DataFrame(
        {
            "network": np.repeat([p[0] for p in parts], lengths).astype(np.int32),
            "region": pd.Categorical(np.repeat([p[1] for p in parts], lengths)),
            "split": pd.Categorical(np.repeat([p[2] for p in parts], lengths)),
            "epoch": np.concatenate([np.arange(1, n + 1, dtype=np.int32) for n in lengths]),
            "mse": np.concatenate([p[3] for p in parts]),
        }
    )


# ---------------------------------------------------------------------------------------------- RBF study
def rbf_kernel_study(
    session: CaptureSession,
    kernels: Sequence[str] = tuple(KERNELS),
    variances: Sequence[float] = PAPER_VARIANCES,
    regions: Sequence[str] | None = None,
    width: float = RBFN["shape_width"],
    step: float = RBFN["shape_step"],
    smooth: float = RBFN["smooth"],
    preprocess: Mapping | None = None,
) -> pd.DataFrame:
    """The paper's RBF kernel study (section 5.2): for every kernel x region x PCA variance, the val and test
    MSE (weight units) of the RBF network fitted on the training poses, for every value of the region's
    shape-parameter grid (`shape_grid(X_train, width, step)`); epsilon is NaN for kernels without one.
    One row per (kernel, region, pca_variance, epsilon)."""
    frames = []
    for variance in variances:
        rt, encoded = encode_session(session, variance, preprocess)
        g2 = rt.target_gain**2
        for region in _regions(rt, regions):
            x, y = encoded["train"][region]
            splits = [s for s in EVAL_SPLITS if s in encoded]
            X_eval = np.vstack([encoded[s][region][0] for s in splits])
            grid = shape_grid(x, width, step)
            bounds = np.cumsum([0, *(len(encoded[s][region][0]) for s in splits)])
            for kernel in kernels:
                pred = rbf_grid_predict(x, y, X_eval, kernel, grid, smooth)  # (G, val + test rows, m)
                frame = {
                    "kernel": kernel,
                    "region": region,
                    "pca_variance": variance,
                    "epsilon": grid if kernel in SHAPED_KERNELS else [np.nan],
                }
                for split, a, b in zip(splits, bounds[:-1], bounds[1:]):
                    mse = np.mean((pred[:, a:b] - encoded[split][region][1][None]) ** 2, axis=(1, 2)) / g2
                    frame[f"{split}_mse"] = np.where(np.isfinite(mse), mse, np.inf)
                frames.append(pd.DataFrame(frame))
    return pd.concat(frames, ignore_index=True)
