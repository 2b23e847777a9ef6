"""Running the reproduction report's experiments over seeds (`measure_session`) into tidy tables."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits

from retarget_lab.defaults import group_defaults
from retarget_lab.experiments.run import run_experiment
from retarget_lab.experiments.search import PAPER_VARIANCES, encode_session, rbf_kernel_study, search_topologies
from retarget_lab.io.run_files import TRIAL_WARNINGS_LOGGER
from retarget_lab.models import huang_topology
from retarget_lab.models.population import NetSpec, train_population
from retarget_lab.pipeline.session import CaptureSession
from retarget_lab.reproduction import rules as R

REGIONS = ("upper", "eyes", "lower")
PAPER_RBFN = {"face": R.PAPER_RBFN_FACE_TEST, **R.PAPER_RBFN_TEST}  # section 5.1, test MSE
PAPER_RBFN_RAW = R.PAPER_RBFN_RAW_TEST
PAPER_ANN_1500 = R.PAPER_ANN_1500
GOOD_KERNELS = ("multiquadric", "linear")

RBFN_VARIANTS: dict[str, dict] = {
    "paper": {},  # regions, standardise, PCA 85 %, whiten, [0, 1] (the Retargeter defaults)
    "no_regions": {"regions": False},
    "no_whiten_no_scale": {"whiten": False, "scale": None},
    "whiten_no_scale": {"scale": None},
}
# name: (preprocess, activation, topology) -- topology "final" (section 5.4) or "huang" (section 5.1)
ANN_VARIANTS: dict[str, tuple[dict, str, str]] = {
    "sigmoid [0,1]": ({}, "sigmoid", "final"),
    "tanh [-1,1]": ({"scale": (-1.0, 1.0)}, "tanh", "final"),
    "sigmoid [-1,1]": ({"scale": (-1.0, 1.0)}, "sigmoid", "final"),
    "tanh [0,1]": ({}, "tanh", "final"),
    "no whitening, no scaling": ({"whiten": False, "scale": None}, "sigmoid", "final"),
    "whitening, no scaling": ({"scale": None}, "sigmoid", "final"),
    "Huang": ({}, "sigmoid", "huang"),
    "Huang, no regions": ({"regions": False}, "sigmoid", "huang"),
    "Huang, no whitening, no scaling": ({"whiten": False, "scale": None}, "sigmoid", "huang"),
    "Huang, whitening, no scaling": ({"scale": None}, "sigmoid", "huang"),
}
ACTIVATION_COMBOS = ("sigmoid [0,1]", "tanh [-1,1]", "sigmoid [-1,1]", "tanh [0,1]")


# The paper's presets are the experiment defaults (conf/, retarget_lab.defaults), read when a report starts:
# changing conf/model/ann.yaml changes the report's final ANN too.
def final_topologies() -> dict[str, tuple[int, ...]]:
    """The paper's final topologies (sections 5.3 / 5.4): conf/model/ann.yaml's region_hidden."""
    return {r: tuple(h) for r, h in (group_defaults("model", "ann")["region_hidden"] or {}).items()}


def final_epochs() -> int:
    """The paper's final ANN's epochs (section 5.3): conf/model/ann.yaml's epochs."""
    return int(group_defaults("model", "ann")["epochs"])


def paper_shape_step() -> float:
    """The paper's shape-grid step (section 5.2): conf/model/rbfn.yaml's shape_step."""
    return float(group_defaults("model", "rbfn")["shape_step"])


def paper_variance() -> float:
    """The paper's PCA variance (section 4.1): conf/preprocess/paper.yaml's pca_variance."""
    return float(group_defaults("preprocess")["pca_variance"])


@dataclass(frozen=True)
class Settings:
    """How big the runs are: the full report (the paper's grids, 5 seeds) or `quick` (for tests); the paper's
    presets from the experiment defaults."""

    quick: bool = False
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    curve_epochs: int = 5000  # length of the ANN curves (the paper trained up to 5000)
    fit_epochs: int = field(default_factory=final_epochs)  # the single ANN fit that is timed
    shape_step: float = field(default_factory=paper_shape_step)  # the paper's shape grid step
    variances: tuple[float, ...] = PAPER_VARIANCES  # kernel study, first seed; the others at `variance`
    variance: float = field(default_factory=paper_variance)  # every other run's PCA variance
    topologies: dict[str, tuple[int, ...]] = field(default_factory=final_topologies)  # the final ANN's

    @classmethod
    def make(cls, quick: bool, seeds: int | None = None) -> Settings:
        if quick:
            n = seeds or 2
            return cls(
                True, tuple(range(n)), curve_epochs=1600, fit_epochs=100, shape_step=0.1, variances=(paper_variance(),)
            )
        return cls(seeds=tuple(range(seeds or 5)))


@dataclass
class Measurements:
    """Everything measured on one session kind over the seeds (MSE in weight units); every table has `seed`."""

    name: str
    description: str
    rbfn: pd.DataFrame  # seed, variant, select_on, split, region, mse
    shapes: pd.DataFrame  # seed, variant, select_on, region, epsilon, lowest, highest
    selection: pd.DataFrame  # seed, variant, region, epsilon, split, mse (the grid curves of fig. 5)
    kernels: pd.DataFrame  # seed + rbf_kernel_study's table
    curves: pd.DataFrame  # seed, variant, region, split, epoch, mse
    networks: pd.DataFrame  # seed, variant, region, hidden, activation, n_outputs
    timing: pd.DataFrame  # seed, rbfn_fit_s, rbfn_search_s, ann_fit_s, ...
    pca: pd.DataFrame  # seed, region, components
    warnings: pd.DataFrame  # seed, run, region, warning: the choices the runs flagged (add_warnings)
    shapes_per_region: dict[str, int]
    counts: dict[str, int]
    networks_per_region: dict[str, int]
    seeds: tuple[int, ...] = ()
    seconds: float = 0.0
    _curve_index: dict = field(default_factory=dict, repr=False)


def measure_session(
    make: Callable[[int], CaptureSession], settings: Settings, log: Callable[[str], None] = print, name: str = ""
) -> Measurements:
    """Run every experiment of the report on the session `make(seed)` for every seed, BLAS single-threaded:
    these are tiny matrices, and threaded BLAS on a busy 2-core machine made the RBFN runs ten times slower."""
    with threadpool_limits(limits=1), _warnings_off_console():
        return _measure(make, settings, log, name)


@contextmanager
def _warnings_off_console() -> Iterator[None]:
    """The runs' warnings (a shape on its grid's edge, a curve still falling at its last epoch) repeat for every
    seed and variant: ~90 console lines in a full report. They are kept as the `warnings` table and shown in
    report.md instead; the console gets one count per seed."""
    logger = logging.getLogger(TRIAL_WARNINGS_LOGGER)
    quiet, propagate = logging.NullHandler(), logger.propagate
    logger.addHandler(quiet)  # with no handler at all, logging would fall back to printing on stderr
    logger.propagate = False
    try:
        yield
    finally:
        logger.removeHandler(quiet)
        logger.propagate = propagate


def _flagged(metrics: dict, run: str) -> list[dict]:
    """One row per choice that `run_experiment` flagged in `metrics` (the marks add_warnings sets)."""
    rows = [
        dict(run=run, region=r, warning=f"shape parameter on the {c['at_grid_edge']} edge of its grid")
        for r, c in (metrics.get("shape") or {}).items()
        if c.get("at_grid_edge")
    ]
    split = metrics.get("objective_split", "val")
    rows += [
        dict(run=run, region=r, warning=f"{split} MSE lowest at the last epoch (still improving)")
        for r, a in (metrics.get("ann") or {}).items()
        if a.get("min_at_last_epoch")
    ]
    return rows


def _measure(
    make: Callable[[int], CaptureSession], settings: Settings, log: Callable[[str], None], name: str
) -> Measurements:
    started = time.perf_counter()
    parts: dict[str, list[pd.DataFrame]] = {
        k: [] for k in ("rbfn", "shapes", "selection", "kernels", "curves", "networks", "timing", "pca", "warnings")
    }
    session = None
    for i, seed in enumerate(settings.seeds):
        session = make(seed)
        t = time.perf_counter()
        rbfn, shapes, selection, timing, pca, flagged = _run_rbfn(session, settings)
        variances = settings.variances if i == 0 else (settings.variance,)
        kernels = rbf_kernel_study(session, variances=variances, step=settings.shape_step)
        networks, curves, population = _run_ann(session, settings, seed)
        ann = run_experiment(
            session,
            model={"name": "ann", "hidden": None, "region_hidden": {r: list(h) for r, h in settings.topologies.items()},
                   "epochs": settings.fit_epochs, "seed": seed},
        )  # fmt: skip
        flagged += _flagged(ann.metrics, f"ANN final topologies, {settings.fit_epochs} epochs")
        flagged = pd.DataFrame(flagged, columns=["run", "region", "warning"])
        timing.update(population, ann_fit_s=float(ann.metrics["fit_seconds"]), ann_fit_epochs=settings.fit_epochs)
        for key, table in (
            ("rbfn", rbfn),
            ("shapes", shapes),
            ("selection", selection),
            ("kernels", kernels),
            ("curves", curves),
            ("networks", networks),
            ("timing", pd.DataFrame([timing])),
            ("pca", pca),
            ("warnings", flagged),
        ):
            parts[key].append(table.assign(seed=seed))
        noted = f"; {len(flagged)} run warnings, listed in report.md" if len(flagged) else ""
        log(f"  {session.name}: seed {seed} done ({time.perf_counter() - t:.1f} s{noted})")
    assert session is not None, "at least one seed"
    counts = {s: int((session.labels["split"] == s).sum()) for s in ("train", "val", "test")}
    tables = {k: pd.concat(v, ignore_index=True) for k, v in parts.items()}
    return Measurements(
        name=name or session.name,
        description=f"`{session.name.rsplit('-', 1)[0]}-SEED`: {counts['train']} train, {counts['val']} val, "
        f"{counts['test']} test frames, "
        f"{len(session.marker_names)} markers, {len(session.shape_names)} blendshapes",
        **tables,
        shapes_per_region={r: len(session.shapes_in(r)) for r in session.regions},
        counts=counts,
        networks_per_region={r: len(search_topologies(len(session.shapes_in(r)), counts["train"])) for r in REGIONS},
        seeds=settings.seeds,
        seconds=time.perf_counter() - started,
    )


def _run_rbfn(session: CaptureSession, settings: Settings):
    rows, shapes, selection, timing, flagged = [], [], [], {}, []
    pca = pd.DataFrame()
    for variant, preprocess in RBFN_VARIANTS.items():
        for select_on in ("test", "val"):
            model = {"name": "rbfn", "select_on": select_on, "shape_step": settings.shape_step}
            result = run_experiment(session, model=model, preprocess=preprocess)
            flagged += _flagged(result.metrics, f"RBFN {variant}, shape chosen on {select_on}")
            for split, table in result.metrics["mse"].items():
                rows += [
                    dict(variant=variant, select_on=select_on, split=split, region=r, mse=v) for r, v in table.items()
                ]
            for r, v in result.metrics["baseline_mse"]["test"].items():
                rows.append(dict(variant=variant, select_on=select_on, split="baseline_test", region=r, mse=v))
            grid = result.selection
            for region, chosen in result.metrics["shape"].items():
                eps = grid[grid["region"] == region]["epsilon"]
                shapes.append(
                    dict(
                        variant=variant,
                        select_on=select_on,
                        region=region,
                        epsilon=chosen["epsilon"],
                        lowest=float(eps.min()),
                        highest=float(eps.max()),
                    )
                )
            if select_on == "test":  # the grid curves are the same whichever split selects
                selection.append(grid.assign(variant=variant))
            if variant == "paper" and select_on == "val":
                timing["rbfn_search_s"] = float(result.metrics["fit_seconds"])
                timing["rbfn_grid_points"] = int(grid.groupby(["region", "split"]).size().max())
                pca = pd.DataFrame(
                    {
                        "region": list(result.metrics["pca_components"]),
                        "components": list(result.metrics["pca_components"].values()),
                    }
                )
    fixed = run_experiment(session, model={"name": "rbfn", "shape_search": False})  # scipy's default shape
    timing["rbfn_fit_s"] = float(fixed.metrics["fit_seconds"])
    return pd.DataFrame(rows), pd.DataFrame(shapes), pd.concat(selection, ignore_index=True), timing, pca, flagged


def _run_ann(session: CaptureSession, settings: Settings, seed: int) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """Every ANN variant x region as one population (each network is the one ANNRegressor would train with the
    paper's preset and initial weights from `seed`)."""
    specs, X, Y, evals, rows, gains, encoded = [], [], [], {"val": ([], []), "test": ([], [])}, [], [], {}
    for variant, (preprocess, activation, topology) in ANN_VARIANTS.items():
        key = repr(sorted(preprocess.items()))
        if key not in encoded:
            encoded[key] = encode_session(session, settings.variance, preprocess)
        rt, data = encoded[key]
        for region in rt.regions:
            x, y = data["train"][region]
            hidden = settings.topologies[region] if topology == "final" else huang_topology(y.shape[1], len(x))
            specs.append(NetSpec.paper(hidden, activation=activation, seed=seed))  # the preset, as model=ann
            X.append(x)
            Y.append(y)
            for split, (xs, ys) in evals.items():
                xs.append(data[split][region][0])
                ys.append(data[split][region][1])
            gains.append(rt.target_gain)
            rows.append(
                dict(
                    variant=variant,
                    region=region,
                    hidden="-".join(map(str, hidden)),
                    activation=activation,
                    n_outputs=y.shape[1],
                )
            )
    started = time.perf_counter()
    results = train_population(specs, X, Y, evals={k: tuple(v) for k, v in evals.items()}, epochs=settings.curve_epochs)
    seconds = time.perf_counter() - started
    parts = []
    for row, result, gain in zip(rows, results, gains):
        curves = {"train": result.train_curve} | dict(result.eval_curves)
        for split, c in curves.items():
            c = np.asarray(c, dtype=float) / gain**2
            parts.append(
                pd.DataFrame(
                    {
                        "variant": row["variant"],
                        "region": row["region"],
                        "split": split,
                        "epoch": np.arange(1, len(c) + 1),
                        "mse": c,
                    }
                )
            )
    population = {
        "population_s": seconds,
        "population_networks": len(specs),
        "population_epochs": settings.curve_epochs,
    }
    return pd.DataFrame(rows), pd.concat(parts, ignore_index=True), population
