"""The reproduction report: every quantitative claim of Costigan, Prasad and McDonnell (2014) beside what this
project measures, as a median [min-max] over seeds, on the embedded session and on the real-rig session.

`paper_report(out)` RUNS the experiments with the library (no sweep needed), once per seed: the seed is both the
embedded session's `data.seed` (or the rig session's) and the ANNs' initial weights. Per seed:
`run_experiment` for the RBFN with and without regions / whitening / scaling, each with the shape parameter
selected on the test frames (the paper) and on the validation frames (honest); `rbf_kernel_study` for the seven
kernels; `train_population` for the ANN curves of the final topologies (10-10 / 15-10 / 25) and of Huang's (with
and without regions), sigmoid vs tanh, [0, 1] vs [-1, 1], with and without whitening and scaling; and the wall
time of one RBFN fit against one ANN fit. Each claim's verdict comes from a pure rule in
`retarget_lab.reproduction.rules`, applied to the medians over seeds, and to each seed for the agreement count.
It writes report.md, claims.json, measurements CSVs and figures/*.png into `out`, all atomically.

`retarget-lab-report --paper [--out DIR] [--quick] [--no-rig] [--seeds N]` is the command (reports/cli.py).
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from threadpoolctl import threadpool_limits

from retarget_lab.experiment import run_experiment
from retarget_lab.models import KERNELS, huang_topology
from retarget_lab.models.population import NetSpec, train_population
from retarget_lab.reproduction import rules as R
from retarget_lab.results import atomic_write, write_csv, write_json
from retarget_lab.search import encode_session, rbf_kernel_study, search_topologies
from retarget_lab.session import CaptureSession

REGIONS = ("upper", "eyes", "lower")
FINAL_TOPOLOGIES = {"upper": (10, 10), "eyes": (15, 10), "lower": (25,)}  # section 5.3 / 5.4
FINAL_EPOCHS = 1500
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
DPI = 110
LEGEND = 9  # pt: legends must read on their own
SPLIT_STYLE = {"train": ("tab:blue", "-"), "val": ("tab:green", ":"), "test": ("tab:red", "-")}


@dataclass(frozen=True)
class Settings:
    """How big the runs are: the full report (the paper's grids, 5 seeds) or `quick` (for tests)."""

    quick: bool = False
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    curve_epochs: int = 5000  # length of the ANN curves (the paper trained up to 5000)
    fit_epochs: int = FINAL_EPOCHS  # the single ANN fit that is timed
    shape_step: float = 0.01  # the paper's shape grid step
    variances: tuple[float, ...] = (0.80, 0.85, 0.90, 0.95)  # kernel study, first seed; the others at 0.85

    @classmethod
    def make(cls, quick: bool, seeds: int | None = None) -> Settings:
        if quick:
            n = seeds or 2
            return cls(True, tuple(range(n)), curve_epochs=1600, fit_epochs=100, shape_step=0.1, variances=(0.85,))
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
    shapes_per_region: dict[str, int]
    counts: dict[str, int]
    networks_per_region: dict[str, int]
    seeds: tuple[int, ...] = ()
    seconds: float = 0.0
    _curve_index: dict = field(default_factory=dict, repr=False)


# ============================================================================================== running
def measure_session(
    make: Callable[[int], CaptureSession], settings: Settings, log: Callable[[str], None] = print, name: str = ""
) -> Measurements:
    """Run every experiment of the report on the session `make(seed)` for every seed, BLAS single-threaded:
    these are tiny matrices, and threaded BLAS on a busy 2-core machine made the RBFN runs ten times slower."""
    with threadpool_limits(limits=1):
        return _measure(make, settings, log, name)


def _measure(
    make: Callable[[int], CaptureSession], settings: Settings, log: Callable[[str], None], name: str
) -> Measurements:
    started = time.perf_counter()
    parts: dict[str, list[pd.DataFrame]] = {k: [] for k in ("rbfn", "shapes", "selection", "kernels", "curves",
                                                             "networks", "timing", "pca")}  # fmt: skip
    session = None
    for i, seed in enumerate(settings.seeds):
        session = make(seed)
        t = time.perf_counter()
        rbfn, shapes, selection, timing, pca = _run_rbfn(session, settings)
        variances = settings.variances if i == 0 else (0.85,)
        kernels = rbf_kernel_study(session, variances=variances, step=settings.shape_step)
        networks, curves, population = _run_ann(session, settings, seed)
        ann = run_experiment(
            session,
            model={"name": "ann", "hidden": None, "region_hidden": {r: list(h) for r, h in FINAL_TOPOLOGIES.items()},
                   "epochs": settings.fit_epochs, "seed": seed},
        )  # fmt: skip
        timing.update(population, ann_fit_s=float(ann.metrics["fit_seconds"]), ann_fit_epochs=settings.fit_epochs)
        for key, table in (("rbfn", rbfn), ("shapes", shapes), ("selection", selection), ("kernels", kernels),
                           ("curves", curves), ("networks", networks), ("timing", pd.DataFrame([timing])),
                           ("pca", pca)):  # fmt: skip
            parts[key].append(table.assign(seed=seed))
        log(f"  {session.name}: seed {seed} done ({time.perf_counter() - t:.1f} s)")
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
    rows, shapes, selection, timing = [], [], [], {}
    pca = pd.DataFrame()
    for variant, preprocess in RBFN_VARIANTS.items():
        for select_on in ("test", "val"):
            model = {"name": "rbfn", "select_on": select_on, "shape_step": settings.shape_step}
            result = run_experiment(session, model=model, preprocess=preprocess)
            for split, table in result.metrics["mse"].items():
                rows += [dict(variant=variant, select_on=select_on, split=split, region=r, mse=v) for r, v in
                         table.items()]  # fmt: skip
            for r, v in result.metrics["baseline_mse"]["test"].items():
                rows.append(dict(variant=variant, select_on=select_on, split="baseline_test", region=r, mse=v))
            grid = result.selection
            for region, chosen in result.metrics["shape"].items():
                eps = grid[grid["region"] == region]["epsilon"]
                shapes.append(dict(variant=variant, select_on=select_on, region=region, epsilon=chosen["epsilon"],
                                   lowest=float(eps.min()), highest=float(eps.max())))  # fmt: skip
            if select_on == "test":  # the grid curves are the same whichever split selects
                selection.append(grid.assign(variant=variant))
            if variant == "paper" and select_on == "val":
                timing["rbfn_search_s"] = float(result.metrics["fit_seconds"])
                timing["rbfn_grid_points"] = int(grid.groupby(["region", "split"]).size().max())
                pca = pd.DataFrame({"region": list(result.metrics["pca_components"]),
                                    "components": list(result.metrics["pca_components"].values())})  # fmt: skip
    fixed = run_experiment(session, model={"name": "rbfn", "shape_search": False})  # scipy's default shape
    timing["rbfn_fit_s"] = float(fixed.metrics["fit_seconds"])
    return pd.DataFrame(rows), pd.DataFrame(shapes), pd.concat(selection, ignore_index=True), timing, pca


def _run_ann(session: CaptureSession, settings: Settings, seed: int) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """Every ANN variant x region as one population (each network is the one ANNRegressor would train with the
    paper's preset and initial weights from `seed`)."""
    specs, X, Y, evals, rows, gains, encoded = [], [], [], {"val": ([], []), "test": ([], [])}, [], [], {}
    for variant, (preprocess, activation, topology) in ANN_VARIANTS.items():
        key = repr(sorted(preprocess.items()))
        if key not in encoded:
            encoded[key] = encode_session(session, 0.85, preprocess)
        rt, data = encoded[key]
        for region in rt.regions:
            x, y = data["train"][region]
            hidden = FINAL_TOPOLOGIES[region] if topology == "final" else huang_topology(y.shape[1], len(x))
            specs.append(NetSpec.paper(hidden, activation=activation, seed=seed))  # the preset, as model=ann
            X.append(x)
            Y.append(y)
            for split, (xs, ys) in evals.items():
                xs.append(data[split][region][0])
                ys.append(data[split][region][1])
            gains.append(rt.target_gain)
            rows.append(dict(variant=variant, region=region, hidden="-".join(map(str, hidden)),
                             activation=activation, n_outputs=y.shape[1]))  # fmt: skip
    started = time.perf_counter()
    results = train_population(specs, X, Y, evals={k: tuple(v) for k, v in evals.items()},
                               epochs=settings.curve_epochs)  # fmt: skip
    seconds = time.perf_counter() - started
    parts = []
    for row, result, gain in zip(rows, results, gains):
        curves = {"train": result.train_curve} | dict(result.eval_curves)
        for split, c in curves.items():
            c = np.asarray(c, dtype=float) / gain**2
            parts.append(pd.DataFrame({"variant": row["variant"], "region": row["region"], "split": split,
                                       "epoch": np.arange(1, len(c) + 1), "mse": c}))  # fmt: skip
    population = {"population_s": seconds, "population_networks": len(specs),
                  "population_epochs": settings.curve_epochs}  # fmt: skip
    return pd.DataFrame(rows), pd.concat(parts, ignore_index=True), population


# ============================================================================================== formatting
def _fmt(x: float | None, digits: int = 3) -> str:
    if x is None or not np.isfinite(x):
        return "n/a"
    if x == 0:
        return "0"
    if 100 <= abs(x) < 1e6 and float(x).is_integer():  # epochs, counts
        return f"{x:.0f}"
    if abs(x) >= 100 or abs(x) < 10 ** (-digits - 1):
        return f"{x:.2g}"
    return f"{x:.{max(digits, 1 - int(math.floor(math.log10(abs(x)))) + 1)}f}".rstrip("0").rstrip(".")


def _triple(values: Mapping[str, float], regions: Sequence[str] = REGIONS) -> str:
    return " / ".join(_fmt(values[r]) for r in regions)


def md_table(headers: Sequence[str], rows: Sequence[Sequence]) -> str:
    def cell(v) -> str:
        text = _fmt(v) if isinstance(v, (float, np.floating)) else str(v)
        return text.replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


# ============================================================================================== numbers per seed
def _index(m: Measurements) -> dict:
    """{(seed, variant, region, split): curve} once, since claims read hundreds of curves."""
    if not m._curve_index:
        for key, g in m.curves.groupby(["seed", "variant", "region", "split"], sort=False):
            m._curve_index[key] = g.sort_values("epoch")["mse"].to_numpy()
    return m._curve_index


def curve(m: Measurements, seed: int, variant: str, region: str, split: str) -> np.ndarray:
    return _index(m)[(seed, variant, region, split)]


def rbfn_mse(m: Measurements, seed: int, variant: str, select_on: str, split: str = "test") -> dict[str, float]:
    t = m.rbfn
    t = t[(t["seed"] == seed) & (t["variant"] == variant) & (t["select_on"] == select_on) & (t["split"] == split)]
    return dict(zip(t["region"], t["mse"].astype(float)))


def overall(m: Measurements, per_region: Mapping[str, float]) -> float:
    """Shape-weighted mean of per-region MSEs (the same frames in every region): the MSE over all shapes."""
    w = np.array([m.shapes_per_region[r] for r in REGIONS], dtype=float)
    return float(np.dot(w, [per_region[r] for r in REGIONS]) / w.sum())


def epoch_stats(m: Measurements, seed: int, variant: str, region: str, select_on: str) -> dict:
    """The epoch chosen on `select_on` (its curve's minimum), the test MSE there, at 1500, its minimum, the end."""
    test = curve(m, seed, variant, region, "test")
    crit = curve(m, seed, variant, region, select_on)
    best = int(np.argmin(crit))
    train = curve(m, seed, variant, region, "train")
    return dict(epoch=best + 1, test=float(test[best]), test_min=float(test.min()), crit=float(crit[best]),
                at_1500=float(test[min(FINAL_EPOCHS, len(test)) - 1]), end=float(test[-1]),
                crit_end=float(crit[-1]), test_median=float(np.median(test)), train_min=float(train.min()))  # fmt: skip


def ann_at(m: Measurements, seed: int, variant: str, select_on: str, key: str) -> dict[str, float]:
    regions = ["face"] if "no regions" in variant else REGIONS
    return {r: epoch_stats(m, seed, variant, r, select_on)[key] for r in regions}


def ann_chosen(m: Measurements, seed: int, variant: str, select_on: str) -> dict[str, float]:
    """The paper's number (test selection: the test MSE at its chosen 1500 epochs) or ours (val selection: the
    test MSE at the epoch of the val minimum)."""
    return ann_at(m, seed, variant, select_on, "at_1500" if select_on == "test" else "test")


def kernel_table(m: Measurements, seed: int, select_on: str, variance: float = 0.85) -> pd.DataFrame:
    """Test MSE per kernel (rows) and region (columns) at one PCA variance, the shape parameter chosen on
    `select_on`, plus the mean over regions."""
    k = m.kernels[(m.kernels["seed"] == seed) & np.isclose(m.kernels["pca_variance"], variance)]
    out = {}
    for (kernel, region), g in k.groupby(["kernel", "region"], sort=False):
        out[(kernel, region)] = float(g["test_mse"].to_numpy()[int(np.argmin(g[f"{select_on}_mse"].to_numpy()))])
    table = pd.Series(out).unstack()[list(REGIONS)].reindex(list(KERNELS))
    table["mean"] = table[list(REGIONS)].mean(axis=1)
    return table


def shape_choice(m: Measurements, seed: int, variant: str, select_on: str) -> pd.DataFrame:
    s = m.shapes
    return s[(s["seed"] == seed) & (s["variant"] == variant) & (s["select_on"] == select_on)].set_index("region")


# ============================================================================================== claims
# one function per claim: (m, seed, select_on) -> (the rule's arguments, the numbers shown)
def c_p1(m, seed, sel):
    train = rbfn_mse(m, seed, "paper", sel, "train")
    face = rbfn_mse(m, seed, "no_regions", sel, "train")["overall"]
    test = rbfn_mse(m, seed, "paper", sel)
    args = ({**{r: train[r] for r in REGIONS}, "face": face},)
    return args, {"train": args[0], "test": {**{r: test[r] for r in REGIONS},
                                             "face": rbfn_mse(m, seed, "no_regions", sel)["overall"]}}  # fmt: skip


def c_p2(m, seed, sel):
    rbfn_r = rbfn_mse(m, seed, "paper", sel)["overall"]
    rbfn_f = rbfn_mse(m, seed, "no_regions", sel)["overall"]
    ann_r = overall(m, ann_at(m, seed, "Huang", sel, "test"))
    ann_f = ann_at(m, seed, "Huang, no regions", sel, "test")["face"]
    return (rbfn_r, rbfn_f, ann_r, ann_f), {"RBFN regions": rbfn_r, "RBFN face": rbfn_f, "ANN regions": ann_r,
                                            "ANN face": ann_f}  # fmt: skip


def c_p3(m, seed, sel):
    chosen, lowest = {}, {}
    for variant, regions in (("paper", REGIONS), ("no_regions", ("face",))):
        t = shape_choice(m, seed, variant, sel)
        for r in regions:
            chosen[r], lowest[r] = float(t.loc[r, "epsilon"]), float(t.loc[r, "lowest"])
    gap = {r: chosen[r] - lowest[r] for r in chosen}  # paired per seed: 0 when the lowest value was chosen
    return (gap,), {"chosen shape": chosen, "grid lowest": lowest}


def c_p4(m, seed, sel):
    with_r = overall(m, ann_at(m, seed, "Huang", sel, "train_min"))
    face = ann_at(m, seed, "Huang, no regions", sel, "train_min")["face"]
    return (with_r, face), {"min train, regions": with_r, "min train, face": face}


def c_p5(m, seed, sel):
    mins = ann_at(m, seed, "Huang", "test", "test_min")
    epochs = ann_at(m, seed, "Huang", "test", "epoch")
    rbfn = {r: rbfn_mse(m, seed, "paper", sel)[r] for r in REGIONS}
    return (mins, epochs, rbfn), {"ANN min test": mins, "at epoch": epochs, "RBFN test": rbfn}


def c_p6(m, seed, sel):
    epochs = ann_at(m, seed, "Huang", sel, "epoch")
    at_min = ann_at(m, seed, "Huang", sel, "crit")
    end = ann_at(m, seed, "Huang", sel, "crit_end")
    return (epochs, at_min, end), {f"{sel} minimum at epoch": epochs, f"{sel} MSE there": at_min,
                                   f"at epoch {m.curves['epoch'].max()}": end}  # fmt: skip


def c_p7(m, seed, sel):
    w = {r: rbfn_mse(m, seed, "paper", sel)[r] for r in REGIONS}
    raw = {r: rbfn_mse(m, seed, "no_whiten_no_scale", sel)[r] for r in REGIONS}
    return (w, raw), {"with": w, "without": raw}


def c_p8(m, seed, sel):
    med = ann_at(m, seed, "Huang, no whitening, no scaling", sel, "test_median")
    raw_min = ann_at(m, seed, "Huang, no whitening, no scaling", sel, "test_min")
    with_min = ann_at(m, seed, "Huang", sel, "test_min")
    return (med, raw_min, with_min), {"without: median over epochs": med, "without: min": raw_min,
                                      "with: min": with_min}  # fmt: skip


def c_p9(m, seed, sel):
    rw = rbfn_mse(m, seed, "paper", sel)["overall"]
    rn = rbfn_mse(m, seed, "whiten_no_scale", sel)["overall"]
    aw = overall(m, ann_at(m, seed, "Huang", sel, "test_min"))
    an = overall(m, ann_at(m, seed, "Huang, whitening, no scaling", sel, "test_min"))
    return (rw, rn, aw, an), {"RBFN with scaling": rw, "RBFN whitening only": rn, "ANN with scaling (min)": aw,
                              "ANN whitening only (min)": an}  # fmt: skip


def c_p10(m, seed, sel):
    per = {v: ann_chosen(m, seed, v, sel) for v in ACTIVATION_COMBOS}
    tot = {v: overall(m, p) for v, p in per.items()}
    return (tot, per), {"overall": tot}


def c_p11(m, seed, sel):
    sig, tanh = ann_chosen(m, seed, "sigmoid [0,1]", sel), ann_chosen(m, seed, "tanh [-1,1]", sel)
    return (sig, tanh), {"sigmoid [0,1]": sig, "tanh [-1,1]": tanh}


def c_p12(m, seed, sel):
    mean = kernel_table(m, seed, sel)["mean"].to_dict()
    return (mean,), {"mean test MSE": mean}


def c_p13(m, seed, sel):
    t = kernel_table(m, seed, sel)
    mq, lin = t.loc["multiquadric", list(REGIONS)].to_dict(), t.loc["linear", list(REGIONS)].to_dict()
    return (mq, lin), {"multiquadric": mq, "linear": lin}


def c_p14(m, seed, sel):
    v = ann_chosen(m, seed, "sigmoid [0,1]", sel)
    return (v,), {"at 1500 epochs" if sel == "test" else "at the val epoch": v}


def c_p15(m, seed, sel):
    ann = overall(m, ann_chosen(m, seed, "sigmoid [0,1]", sel))
    rbfn = rbfn_mse(m, seed, "paper", sel)["overall"]
    return (ann, rbfn), {"final ANN": ann, "RBFN": rbfn}


def _timing(m, seed) -> dict:
    return m.timing[m.timing["seed"] == seed].iloc[0].to_dict()


def c_p16(m, seed, sel):
    t = _timing(m, seed)
    return (t["ann_fit_s"], t["rbfn_fit_s"]), {"one ANN fit (s)": t["ann_fit_s"], "one RBFN fit (s)": t["rbfn_fit_s"],
                                               "ratio": t["ann_fit_s"] / t["rbfn_fit_s"]}  # fmt: skip


def c_p17(m, seed, sel):
    n = [m.networks_per_region[r] for r in REGIONS]
    return (n,), {"topologies per region": dict(zip(REGIONS, n)), "x 4 variances": 4 * sum(n)}


def c_p18(m, seed, sel):
    return (m.counts["test"],), {"test frames": m.counts["test"]}


def c_p19(m, seed, sel):
    p = m.pca[m.pca["seed"] == seed].set_index("region")["components"].astype(int).to_dict()
    return ({r: p[r] for r in REGIONS},), {"components": {r: p[r] for r in REGIONS}}


@dataclass(frozen=True)
class ClaimSpec:
    id: str
    title: str
    paper: str
    extract: Callable
    rule: Callable
    on_val: bool = False  # repeated with the selection on the validation frames


CLAIMS: list[ClaimSpec] = [
    ClaimSpec(
        "P1",
        "the RBFN interpolates its training poses (5.1, fig. 5)",
        "train 1.7e-31 / 9.63e-31 / 8.4e-31, face 2.5e-31; test 0.076 / 0.043 / 0.018, face 0.045",
        c_p1,
        R.rule_p1_interpolates,
    ),
    ClaimSpec(
        "P2",
        "regions beat the whole face (4.1)",
        "'poor compared to using regions' (no number)",
        c_p2,
        R.rule_p2_regions_better,
        True,
    ),
    ClaimSpec("P3", "shape parameter 0 is best, with and without regions (5.1)", "0", c_p3, R.rule_p3_shape_zero, True),
    ClaimSpec(
        "P4", "ANN minimum training MSE ~0.01 with and without regions (5.1)", "~0.01 both", c_p4, R.rule_p4_ann_train
    ),
    ClaimSpec(
        "P5",
        "ANN minimum test MSE close to the RBFN's, at 1000-1500 epochs (5.1)",
        "close, at 1000-1500",
        c_p5,
        R.rule_p5_ann_close_to_rbfn,
    ),
    ClaimSpec(
        "P6",
        "ANN test MSE starts rising at ~1000-1500 epochs in every region (fig. 6)",
        "minimum at ~1000-1500, rising to 5000",
        c_p6,
        R.rule_p6_rises,
        True,
    ),
    ClaimSpec(
        "P7",
        "RBFN almost the same without whitening and scaling, the eyes worse (5.1)",
        "0.072 / 1.75 / 0.022 (from 0.076 / 0.043 / 0.018)",
        c_p7,
        R.rule_p7_rbfn_raw,
    ),
    ClaimSpec(
        "P8",
        "ANN test MSE without whitening and scaling increases and stays above 0.1 (5.1, fig. 7)",
        "> 0.1 in all three regions",
        c_p8,
        R.rule_p8_ann_raw,
    ),
    ClaimSpec(
        "P9",
        "whitening without scaling: RBFN unaffected, ANN still poor (5.1)",
        "no number",
        c_p9,
        R.rule_p9_whiten_no_scale,
    ),
    ClaimSpec(
        "P10",
        "lowest ANN test MSE with sigmoid and [0,1] (5.1)",
        "sigmoid [0,1] lowest",
        c_p10,
        R.rule_p10_sigmoid_01_lowest,
    ),
    ClaimSpec(
        "P11",
        "sigmoid lower test MSE than tanh (fig. 9)",
        "sigmoid [0,1] < tanh [-1,1]",
        c_p11,
        R.rule_p11_sigmoid_beats_tanh,
    ),
    ClaimSpec(
        "P12",
        "multiquadric and linear beat the other five kernels (5.2, fig. 10)",
        "MQ 0.077 / 0.043 / 0.01, linear 0.077 / 0.043 / 0.18; the others 'do not match at all'",
        c_p12,
        R.rule_p12_good_kernels,
        True,
    ),
    ClaimSpec(
        "P13",
        "multiquadric and linear give similar errors (5.2, fig. 11)",
        "0.077 / 0.043 / 0.01 vs 0.077 / 0.043 / 0.18",
        c_p13,
        R.rule_p13_mq_like_linear,
    ),
    ClaimSpec(
        "P14",
        "final ANN test MSE at 1500 epochs (5.3, fig. 12)",
        "about 0.04 / 0.03 / 0.01",
        c_p14,
        R.rule_p14_ann_scale,
        True,
    ),
    ClaimSpec(
        "P15", "final ANN and RBFN test MSE very similar (6)", "'very similar'", c_p15, R.rule_p15_final_similar, True
    ),
    ClaimSpec(
        "P16", "RBFN trains in seconds, an ANN in minutes (6)", "seconds vs 'several minutes'", c_p16, R.rule_p16_speed
    ),
    ClaimSpec(
        "P17",
        "networks in the ANN search (5.3)",
        "~30 per region x 3 regions x 4 variances = ~360",
        c_p17,
        R.rule_p17_network_count,
    ),
    ClaimSpec("P18", "size of the labelled test set (4)", "9 frames", c_p18, R.rule_p18_test_frames),
    ClaimSpec("P19", "PCA components at 85 % variance (4.1)", "4 / 7 / 5", c_p19, R.rule_p19_pca),
]


@dataclass
class Claim:
    id: str
    claim: str
    quote: str
    paper: str
    embedded: str
    rig: str
    verdict_embedded: str
    verdict_rig: str
    seeds_embedded: str
    seeds_rig: str
    rule: str
    values: dict = field(default_factory=dict)  # session -> {label: per-seed values}

    @property
    def verdict(self) -> str:
        return (f"embedded: **{self.verdict_embedded}** ({self.seeds_embedded}); rig: **{self.verdict_rig}** "
                f"({self.seeds_rig})")  # fmt: skip


def combine(values: Sequence, fn: Callable[[np.ndarray], float]):
    """Apply `fn` across seeds to every number of a nested structure (dicts, lists, tuples) of the same shape."""
    first = values[0]
    if isinstance(first, Mapping):
        return {k: combine([v[k] for v in values], fn) for k in first}
    if isinstance(first, (list, tuple)):
        return type(first)(combine([v[i] for v in values], fn) for i in range(len(first)))
    out = fn(np.asarray(values, dtype=float))
    return int(out) if all(isinstance(v, (int, np.integer)) for v in values) and float(out).is_integer() else out


def evaluate_claim(spec: ClaimSpec, m: Measurements, select_on: str) -> tuple[str, str, str, dict]:
    """(numbers shown, verdict on the medians, per-seed agreement, per-seed values) of one claim on one session."""
    per_seed = [spec.extract(m, seed, select_on) for seed in m.seeds]
    args = [a for a, _ in per_seed]
    shown = [s for _, s in per_seed]
    verdict = spec.rule(*combine(args, np.median))
    agreement = R.seed_agreement([spec.rule(*a) for a in args])
    lo, med, hi = combine(shown, np.min), combine(shown, np.median), combine(shown, np.max)
    text = "; ".join(f"{k}: {_shown(med[k], lo[k], hi[k])}" for k in med)
    return text, verdict, agreement, _per_seed(shown)


def _per_seed(shown: list[dict]) -> dict:
    return {k: [s[k] for s in shown] for k in shown[0]}


def _shown(med, lo, hi) -> str:
    if isinstance(med, Mapping):
        return " / ".join(f"{k} {_shown(med[k], lo[k], hi[k])}" for k in med)
    if lo == hi:
        return _fmt(med)
    return f"{_fmt(med)} [{_fmt(lo)}–{_fmt(hi)}]"


def build_claims(emb: Measurements, rig: Measurements | None, rig_note: str) -> list[Claim]:
    """The report's rows: every claim with the paper's selection on test, then those the selection affects
    again with the selection on the validation frames (ids P2v, ...)."""
    rows = []
    for select_on in ("test", "val"):
        for spec in CLAIMS:
            if select_on == "val" and not spec.on_val:
                continue
            e = evaluate_claim(spec, emb, select_on)
            r = evaluate_claim(spec, rig, select_on) if rig is not None else (f"skipped: {rig_note}", "skipped",
                                                                                 "-", {})  # fmt: skip
            cid, title, paper = spec.id, spec.title, spec.paper
            if select_on == "val":
                cid, title, paper = f"{cid}v", f"{title} — selected on validation frames", "(paper selected on test)"
            rule = " ".join((spec.rule.__doc__ or "").split())
            rows.append(Claim(cid, title, R.QUOTES[spec.id], paper, e[0], r[0], e[1], r[1], e[2], r[2], rule,
                              {"embedded": e[3], "rig": r[3]}))  # fmt: skip
    return rows


# ============================================================================================== figures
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
                ys = np.vstack([np.interp(x, g["epsilon"], g["mse"]) for _, g in
                                sel[sel["split"] == split].groupby("seed")])  # fmt: skip
                _band(ax, x, ys, color, f"RBFN {split} MSE", ls)
            chosen = [float(shape_choice(m, s, variant, "test").loc[region, "epsilon"]) for s in m.seeds]
            ax.axvline(float(np.median(chosen)), color="black", lw=1, ls="--",
                       label=f"chosen on test (median {_fmt(float(np.median(chosen)))})")  # fmt: skip
            chosen_val = [float(shape_choice(m, s, variant, "val").loc[region, "epsilon"]) for s in m.seeds]
            ax.axvline(float(np.median(chosen_val)), color="tab:green", lw=1, ls="-.",
                       label=f"chosen on val (median {_fmt(float(np.median(chosen_val)))})")  # fmt: skip
            ax.axhline(PAPER_RBFN[region], color="tab:purple", lw=1, ls=(0, (1, 1)),
                       label=f"paper's min test {PAPER_RBFN[region]} (at shape 0)")  # fmt: skip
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
                ax.plot([FINAL_EPOCHS], [paper_marks[region]], marker="*", color="tab:purple", ms=12, ls="",
                        label=f"paper {paper_marks[region]} at 1500")  # fmt: skip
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
        series = {v: [[ann_at(m, s, v, "test", "test_min")[r] for s in m.seeds] for r in REGIONS]
                  for v in ("Huang", "Huang, no whitening, no scaling", "Huang, whitening, no scaling")}  # fmt: skip
        _bars(row[0], REGIONS, dict(zip(PREPROCESSING_LABELS, series.values())))
        row[0].axhline(R.ABOVE, color="black", ls="--", lw=0.8, label="0.1 (paper)")
        row[0].legend(fontsize=LEGEND)
        row[0].set_title(f"{_seeds_note(m, True)}: ANN (Huang's topology, sigmoid) minimum test MSE", fontsize=9)
        series = {v: [[rbfn_mse(m, s, v, "test")[r] for s in m.seeds] for r in REGIONS]
                  for v in ("paper", "no_whiten_no_scale", "whiten_no_scale")}  # fmt: skip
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
        paper = {"multiquadric": [R.PAPER_MQ_TEST[r] for r in REGIONS],
                 "linear": [R.PAPER_LINEAR_TEST[r] for r in REGIONS]}  # fmt: skip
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
        return [(v, "black", f"RBFN test {_fmt(v)} (median)")]

    splits = [(split, split, *SPLIT_STYLE[split], f"ANN {split}") for split in ("train", "val", "test")]
    paths = [_fig5(sessions, out)]
    paths.append(_curve_grid(
        sessions, out, "fig06_ann_huang.png", "Fig. 6 analogue: ANN of Huang's topology (sigmoid, PCA 85 %, whitened, "
        "[0,1], lr 0.01 per sample), train / val / test MSE per epoch", [("Huang", *s[1:]) for s in splits],
        hlines=rbfn_line))  # fmt: skip
    paths.append(_curve_grid(
        sessions, out, "fig07_no_whitening.png", "Fig. 7 analogue: ANN test MSE with and without whitening and "
        "scaling (Huang's topology, sigmoid; nothing else differs)",
        [("Huang", "test", "tab:red", "-", "with whitening + [0,1]"),
         ("Huang, no whitening, no scaling", "test", "tab:orange", "--", "without either"),
         ("Huang, whitening, no scaling", "test", "tab:brown", ":", "whitening only")],
        hlines=lambda m, r: [(R.ABOVE, "black", "0.1 (paper)")]))  # fmt: skip
    paths.append(_fig8(sessions, out))
    colors = ("tab:blue", "tab:red", "tab:cyan", "tab:orange")
    paths.append(_curve_grid(
        sessions, out, "fig09_activation.png", "Fig. 9 analogue: ANN test MSE per activation and input/target range "
        "(final topologies 10-10 / 15-10 / 25, PCA 85 %, whitened; only activation and range differ)",
        [(v, "test", c, "-" if "sigmoid" in v else "--", v) for v, c in zip(ACTIVATION_COMBOS, colors)]))  # fmt: skip
    paths += _fig10_11(sessions, out)
    paths.append(_curve_grid(
        sessions, out, "fig12_final_ann.png", "Fig. 12 analogue: the final ANN (10-10 / 15-10 / 25, sigmoid, PCA 85 %, "
        "whitened, [0,1]), train / val / test MSE per epoch", [("sigmoid [0,1]", *s[1:]) for s in splits],
        paper_marks=PAPER_ANN_1500, hlines=rbfn_line))  # fmt: skip
    paths.append(_timing_figure(sessions, out))
    return paths


# ============================================================================================== report
DATA_DIFFERENCES = [
    "**The data are not the paper's.** The paper used one actor's optical capture (59 markers, 33 hand-labelled "
    "FACS poses) and a hand-rigged character. Ours: (a) the *embedded* session, a simulated capture generated by "
    "`retarget_lab.synthetic` with the same marker count, regions and 33 FACS training poses, labels derived from "
    "the AUs plus labelling noise; (b) the *rig* session, the ICT-FaceKit head driven by a real Live Link Face "
    "take, with simulated markers (52 face + 6 rigid), 40 training poses chosen far apart in weight space. "
    "Absolute MSEs therefore measure different problems; orderings and trends are what we compare.",
    "**Test and validation frames.** The paper's test set is 9 hand-retargeted frames of its testing clips "
    "(section 4). The embedded session labels 9 test and 9 validation frames in the dialogue clips; the rig "
    "session 80 test and 40 val frames from held-out blocks of the take. With 9 frames a mean moves a lot when "
    "one frame is swapped: the sweep reports give each MSE a bootstrap interval over frames.",
    "**Seeds.** Every number is a median [min–max] over the seeds; a seed sets both the session "
    "(`make_session(seed)`: poses, noise, labels; the rig session's marker noise) and the ANNs' initial weights "
    "and sample orders. The verdict applies the rule to the medians; 'holds in k/n seeds' applies it to each seed.",
    "**Selection.** The paper chose shape parameters, topologies and epochs on the test frames. Rows P1-P19 do "
    "the same (so they are optimistic, like the paper's); rows Pnv repeat the selection-dependent claims with the "
    "choice made on the validation frames.",
    "**Models.** RBFNs use scipy's `Rbf` formulas (the paper used scipy too); our shape grid is the paper's "
    "(mean distance ± 2 in steps of 0.01) without the non-positive values, so 'shape 0' is read as 'the lowest "
    "grid value'. ANNs are the paper's preset: PyBrain's per-sample backprop (learning rate 0.01, a fresh sample "
    "order every epoch), N(0, 1) initial weights, float64; checked against PyBrain itself "
    "(tests/test_pybrain_equivalence.py). Whitening before a [0,1] range scaling changes nothing (the scaling "
    "undoes the per-component variance), so 'whitening and scaling' reduces to 'scaling' in our pipeline.",
    "**Timing.** Wall clock on this machine; the paper's 2014 Python/PyBrain times are not comparable in "
    "absolute terms, only the RBFN/ANN ratio is.",
]
FIGURE_CAPTIONS = {
    "fig05_rbfn_shape.png": "Figure 5: RBFN MSE against the shape parameter per region and for the whole face",
    "fig06_ann_huang.png": "Figure 6: ANN (Huang's topology) train / val / test MSE per epoch",
    "fig07_no_whitening.png": "Figure 7: ANN test MSE without whitening and scaling",
    "fig08_preprocessing.png": "Figure 8: sensitivity of the ANN and the RBFN to preprocessing",
    "fig09_activation.png": "Figure 9: sigmoid against tanh, [0,1] against [-1,1]",
    "fig10_kernels.png": "Figure 10: the seven RBF kernels",
    "fig11_mq_linear.png": "Figure 11: multiquadric against linear",
    "fig12_final_ann.png": "Figure 12: the final ANN's MSE per epoch",
    "timing.png": "Training time",
}


def render_report(claims: list[Claim], sessions: list[Measurements], settings: Settings, rig_note: str,
                  seconds: float, command: str, from_sweeps: Sequence = ()) -> str:  # fmt: skip
    lines = ["# Reproduction report: Costigan, Prasad & McDonnell 2014, *Facial retargeting using neural networks*",
             ""]  # fmt: skip
    mode = (
        "**quick** (shortened: fewer epochs and seeds, coarser shape grid — not for conclusions)"
        if (settings.quick)
        else "full"
    )
    variances = ", ".join(f"{v:.2f}" for v in settings.variances)
    lines += [f"- command: `{command}`", f"- mode: {mode}; seeds {', '.join(map(str, settings.seeds))}; ANN curves "
              f"to {settings.curve_epochs} epochs, shape grid step {settings.shape_step}, kernel study at PCA "
              f"{variances} (first seed; 0.85 for the others)",
              f"- run time: {seconds:.0f} s on {os.cpu_count()} CPU cores ({platform.machine()}, Python "
              f"{platform.python_version()}), {_dt.datetime.now().isoformat(timespec='seconds')}"]  # fmt: skip
    for m in sessions:
        lines.append(f"- {m.name}: {m.description} (measured in {m.seconds:.0f} s)")
    if rig_note:
        lines.append(f"- rig session: **skipped** — {rig_note}")
    lines += ["", "## Claims", "",
              "MSE is in weight units (blendshape weights in [0, 1]); each number is the median [min–max] over "
              f"{len(settings.seeds)} seeds. Rows Pn select shape parameters and epochs on the test frames, as the "
              "paper did; rows Pnv select on the validation frames. The sentence each row tests and its rule are "
              "under *Verdict rules*.", ""]  # fmt: skip
    lines.append(md_table(["#", "claim", "paper", "embedded", "rig", "verdict"],
                          [[c.id, c.claim, c.paper, c.embedded, c.rig, c.verdict] for c in claims]))  # fmt: skip
    lines += _sweep_section(from_sweeps)
    lines += ["", "## How our data differ from the paper's", ""] + [f"- {d}" for d in DATA_DIFFERENCES]
    lines += [
        "",
        "## Verdict rules",
        "",
        "Each rule is a pure function of `retarget_lab.reproduction.rules`, tested "
        "on constructed holds / partly / does-not-hold inputs in tests/test_reproduction_rules.py.",
        "",
    ]
    for c in claims:
        if not c.id.endswith("v"):
            lines += [f"- **{c.id}** — the paper: “{c.quote}”", f"  - rule: {c.rule}"]
    lines += ["- **Pnv**: the same rule as Pn; the shape parameter is the val minimum of the grid, the epoch the val "
              "minimum of the curve.", "", "## Figures", ""]  # fmt: skip
    for name, caption in FIGURE_CAPTIONS.items():
        lines += [f"### {caption}", "", f"![{caption}](figures/{name})", ""]
    lines += ["## Measurements", "", "Every table, one row per seed, is under `data/` (CSV)."]
    return "\n".join(lines) + "\n"


def _sweep_section(from_sweeps: Sequence) -> list[str]:
    """The claims read from the user's finished sweeps (one run per configuration, so no seed range)."""
    if not from_sweeps:
        return []
    lines = ["", "## From the sweeps given", "",
             "Each sweep holds one run per configuration (one seed): its numbers carry the bootstrap interval over "
             "the labelled frames where the trials stored their per-frame errors, and its verdict is the same rule "
             "as the seeded row of that claim.", ""]  # fmt: skip
    lines.append(md_table(["#", "claim", "paper", "sweep", "ours", "verdict", "rule"],
                          [[c.id, c.claim, c.paper, c.sweep, c.shown, f"**{c.verdict}**", c.rule]
                           for c in from_sweeps]))  # fmt: skip
    return lines


def paper_report(
    out: Path,
    quick: bool = False,
    rig: bool = True,
    log: Callable[[str], None] | None = None,
    command: str | None = None,
    seeds: int | None = None,
    sweeps: Sequence[str] = (),
) -> list[Path]:
    """Run every experiment, write report.md, claims.json, measurements and figures into `out`; the claims the
    finished `sweeps` speak to are read from them first (a sweep that lacks what a claim needs is an error
    before anything runs) and shown beside the seeded rows."""
    from retarget_lab.reproduction.sweeps import sweep_claims
    from retarget_lab.rig_session import load_rig_session
    from retarget_lab.synthetic import make_session

    log = log or (lambda s: print(s, file=sys.stderr))
    out = Path(out)
    settings = Settings.make(quick, seeds)
    started = time.perf_counter()
    from_sweeps = sweep_claims(sweeps) if sweeps else []
    for source in sweeps:
        log(f"  read {source}: {sum(c.sweep.startswith(f'`{source}`') for c in from_sweeps)} claims")
    log(f"paper report ({'quick' if quick else 'full'}, seeds {list(settings.seeds)}) -> {out}")
    sessions = [measure_session(lambda seed: make_session(seed=seed), settings, log, "embedded")]
    rig_note = "--no-rig was given" if not rig else ""
    if rig:
        # the packed rig and take (retarget_lab.rig_asset)
        sessions.append(
            measure_session(lambda seed: load_rig_session("ict", "alex_rom_3", seed=seed), settings, log, "rig")
        )
    else:
        log(f"  rig session skipped: {rig_note}")
    claims = build_claims(sessions[0], sessions[1] if len(sessions) > 1 else None, rig_note)
    written = write_figures(sessions, out / "figures")
    for m in sessions:
        for table in ("rbfn", "shapes", "kernels", "networks", "timing", "pca"):
            write_csv(out / "data" / f"{m.name}_{table}.csv", getattr(m, table))
            written.append(out / "data" / f"{m.name}_{table}.csv")
    seconds = time.perf_counter() - started
    claims_json = {
        "quick": quick, "seconds": seconds, "rig_skipped": rig_note or None, "settings": asdict(settings),
        "sessions": {m.name: {"description": m.description, "seconds": m.seconds, "seeds": list(m.seeds)}
                     for m in sessions},
        "claims": [asdict(c) | {"verdict": c.verdict} for c in claims],
        "sweep_claims": [asdict(c) for c in from_sweeps],
    }  # fmt: skip
    write_json(out / "claims.json", claims_json)
    command = command or _command(quick, rig, out, seeds, sweeps)
    text = render_report(claims, sessions, settings, rig_note, seconds, command, from_sweeps)
    atomic_write(out / "report.md", lambda tmp: tmp.write_text(text))
    written += [out / "claims.json", out / "report.md"]
    log(f"paper report done in {seconds:.0f} s")
    return written


def _command(quick: bool, rig: bool, out: Path, seeds: int | None, sweeps: Sequence[str] = ()) -> str:
    return " ".join(["retarget-lab-report --paper", *map(str, sweeps), f"--out {out}", *(["--quick"] if quick else []),
                     *([] if rig else ["--no-rig"]), *([f"--seeds {seeds}"] if seeds else [])])  # fmt: skip


__all__ = [
    "CLAIMS",
    "Claim",
    "Measurements",
    "Settings",
    "build_claims",
    "measure_session",
    "paper_report",
    "plot_epoch_curves",
    "plot_kernel_bars",
]
