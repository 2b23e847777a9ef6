"""The reproduction report: every quantitative claim of Costigan, Prasad and McDonnell (2014, sections 5-6) beside
what this project measures on the embedded session and on the real-rig session.

`paper_report(out)` RUNS the experiments with the library (no sweep needed): `run_experiment` for the RBFN with
and without regions / whitening / scaling, each with the shape parameter selected on the test frames (the
paper) and on the validation frames (honest); `rbf_kernel_study` for the seven kernels; `train_population` for
the ANN curves of the final topologies (10-10 / 15-10 / 25) and of Huang's, sigmoid vs tanh, [0, 1] vs [-1, 1],
with and without whitening and scaling, up to 5000 epochs; and the wall time of one RBFN fit against one ANN
fit. It writes report.md, claims.json, measurements CSVs and figures/*.png into `out`, all atomically.

`retarget-lab-report --paper [--out DIR] [--quick] [--no-rig]` is the command (reports/cli.py).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from threadpoolctl import threadpool_limits

from retarget_lab.experiment import run_experiment
from retarget_lab.models import KERNELS, huang_topology
from retarget_lab.models.population import NetSpec, train_population
from retarget_lab.results import atomic_write, write_csv, write_json
from retarget_lab.search import encode_session, rbf_kernel_study
from retarget_lab.session import CaptureSession

REGIONS = ("upper", "eyes", "lower")
FINAL_TOPOLOGIES = {"upper": (10, 10), "eyes": (15, 10), "lower": (25,)}  # section 5.3 / 5.4
FINAL_EPOCHS = 1500
PAPER_RBFN = {"face": 0.045, "upper": 0.076, "eyes": 0.043, "lower": 0.018}  # section 5.1, test MSE
PAPER_RBFN_RAW = {"upper": 0.072, "eyes": 1.75, "lower": 0.022}  # section 5.1, no whitening or scaling
PAPER_ANN_1500 = {"upper": 0.04, "eyes": 0.03, "lower": 0.01}  # section 5.3, figure 12
GOOD_KERNELS = ("multiquadric", "linear")
EPOCH_WINDOW = (750, 2000)  # "around 1000-1500 epochs", with some slack
RISE = 1.05  # "rises after": the last epoch's test MSE at least 5 % above the minimum
BARELY = (1 / 1.5, 1.5)  # "barely changes": within a factor 1.5
SPEED_RATIO = 10.0  # "seconds versus minutes": the ANN at least 10x slower
SCALE_FACTOR = 2.0  # "about 0.04 / 0.03 / 0.01": within a factor 2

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
    "Huang, no whitening, no scaling": ({"whiten": False, "scale": None}, "sigmoid", "huang"),
}
DPI = 110
SPLIT_STYLE = {"train": ("tab:blue", "-"), "val": ("tab:green", ":"), "test": ("tab:red", "-")}


@dataclass(frozen=True)
class Settings:
    """How big the runs are: the full report (the paper's grids) or `quick` (for tests)."""

    quick: bool = False
    curve_epochs: int = 5000  # length of the ANN curves (the paper trained up to 5000)
    fit_epochs: int = FINAL_EPOCHS  # the single ANN fit that is timed
    shape_step: float = 0.01  # the paper's shape grid step
    variances: tuple[float, ...] = (0.80, 0.85, 0.90, 0.95)

    @classmethod
    def make(cls, quick: bool) -> Settings:
        if quick:
            return cls(quick=True, curve_epochs=2000, fit_epochs=200, shape_step=0.1, variances=(0.85,))
        return cls()


@dataclass
class Measurements:
    """Everything measured on one session (tables in weight-unit MSE)."""

    name: str
    description: str
    rbfn: pd.DataFrame  # variant, select_on, split, region, mse
    kernels: pd.DataFrame  # rbf_kernel_study's table
    networks: pd.DataFrame  # variant, region, hidden, activation, n_outputs
    curves: pd.DataFrame  # variant, region, split, epoch, mse
    timing: dict
    shapes_per_region: dict[str, int]
    counts: dict[str, int]
    seconds: float = 0.0


@dataclass
class Claim:
    id: str
    claim: str
    paper: str
    embedded: str
    rig: str
    verdict_embedded: str
    verdict_rig: str
    rule: str

    @property
    def verdict(self) -> str:
        return f"embedded: **{self.verdict_embedded}**; rig: **{self.verdict_rig}**"


# ============================================================================================== running
def measure_session(session: CaptureSession, settings: Settings, log: Callable[[str], None] = print) -> Measurements:
    """Run every experiment of the report on one session, BLAS single-threaded: these are tiny matrices, and
    threaded BLAS on a busy 2-core machine made the RBFN runs ten times slower (and the timings noise)."""
    with threadpool_limits(limits=1):
        return _measure(session, settings, log)


def _measure(session: CaptureSession, settings: Settings, log: Callable[[str], None]) -> Measurements:
    started = time.perf_counter()
    name = session.name
    rbfn, timing = _run_rbfn(session, settings)
    log(f"  {name}: RBFN variants done ({time.perf_counter() - started:.1f} s)")
    kernels = rbf_kernel_study(session, variances=settings.variances, step=settings.shape_step)
    log(f"  {name}: kernel study done ({time.perf_counter() - started:.1f} s)")
    networks, curves, population = _run_ann(session, settings)
    timing.update(population)
    log(f"  {name}: ANN population done ({time.perf_counter() - started:.1f} s)")
    ann = run_experiment(
        session,
        model={"name": "ann", "hidden": None, "region_hidden": {r: list(h) for r, h in FINAL_TOPOLOGIES.items()},
               "epochs": settings.fit_epochs},
    )  # fmt: skip
    timing["ann_fit_s"] = float(ann.metrics["fit_seconds"])
    timing["ann_fit_epochs"] = settings.fit_epochs
    timing["ann_fit_test"] = {r: float(ann.metrics["mse"]["test"][r]) for r in REGIONS}
    log(f"  {name}: single ANN fit done ({time.perf_counter() - started:.1f} s)")
    counts = {s: int((session.labels["split"] == s).sum()) for s in ("train", "val", "test")}
    return Measurements(
        name=name,
        description=f"{counts['train']} train, {counts['val']} val, {counts['test']} test frames, "
        f"{len(session.marker_names)} markers, {len(session.shape_names)} blendshapes",
        rbfn=rbfn,
        kernels=kernels,
        networks=networks,
        curves=curves,
        timing=timing,
        shapes_per_region={r: len(session.shapes_in(r)) for r in session.regions},
        counts=counts,
        seconds=time.perf_counter() - started,
    )


def _run_rbfn(session: CaptureSession, settings: Settings) -> tuple[pd.DataFrame, dict]:
    rows, timing = [], {}
    for variant, preprocess in RBFN_VARIANTS.items():
        for select_on in ("test", "val"):
            model = {"name": "rbfn", "select_on": select_on, "shape_step": settings.shape_step}
            result = run_experiment(session, model=model, preprocess=preprocess)
            for split, table in result.metrics["mse"].items():
                rows += [dict(variant=variant, select_on=select_on, split=split, region=r, mse=v) for r, v in
                         table.items()]  # fmt: skip
            for r, v in result.metrics["baseline_mse"]["test"].items():
                rows.append(dict(variant=variant, select_on=select_on, split="baseline_test", region=r, mse=v))
            if variant == "paper" and select_on == "val":
                timing["rbfn_search_s"] = float(result.metrics["fit_seconds"])
                timing["rbfn_grid_points"] = int(result.selection.groupby(["region", "split"]).size().max())
    fixed = run_experiment(session, model={"name": "rbfn", "shape_search": False})  # scipy's default shape
    timing["rbfn_fit_s"] = float(fixed.metrics["fit_seconds"])
    return pd.DataFrame(rows), timing


def _run_ann(session: CaptureSession, settings: Settings) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """Every ANN variant x region as one population (each network is the one ANNRegressor would train)."""
    specs, X, Y, evals, rows, gains, encoded = [], [], [], {"val": ([], []), "test": ([], [])}, [], [], {}
    for variant, (preprocess, activation, topology) in ANN_VARIANTS.items():
        key = json.dumps(preprocess, sort_keys=True)
        if key not in encoded:
            encoded[key] = encode_session(session, 0.85, preprocess)
        rt, data = encoded[key]
        for region in REGIONS:
            x, y = data["train"][region]
            hidden = FINAL_TOPOLOGIES[region] if topology == "final" else huang_topology(y.shape[1], len(x))
            specs.append(NetSpec.paper(hidden, activation=activation))  # the paper's preset, as model=ann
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
        for split, curve in curves.items():
            curve = np.asarray(curve, dtype=float) / gain**2
            parts.append(pd.DataFrame({"variant": row["variant"], "region": row["region"], "split": split,
                                       "epoch": np.arange(1, len(curve) + 1), "mse": curve}))  # fmt: skip
    population = {"population_s": seconds, "population_networks": len(specs),
                  "population_epochs": settings.curve_epochs}  # fmt: skip
    return pd.DataFrame(rows), pd.concat(parts, ignore_index=True), population


# ============================================================================================== claims
def _fmt(x: float | None, digits: int = 3) -> str:
    if x is None or not np.isfinite(x):
        return "n/a"
    if x == 0:
        return "0"
    if abs(x) >= 100 or abs(x) < 10 ** (-digits - 1):
        return f"{x:.2g}"
    return f"{x:.{max(digits, 1 - int(math.floor(math.log10(abs(x)))) + 1)}f}".rstrip("0").rstrip(".")


def _triple(values: Mapping[str, float], regions: Sequence[str] = REGIONS) -> str:
    return " / ".join(_fmt(values[r]) for r in regions)


def _count_verdict(n_ok: int, n: int) -> str:
    return "holds" if n_ok == n else ("partly" if n_ok else "does not hold")


def rbfn_mse(m: Measurements, variant: str, select_on: str, split: str = "test") -> dict[str, float]:
    t = m.rbfn[(m.rbfn["variant"] == variant) & (m.rbfn["select_on"] == select_on) & (m.rbfn["split"] == split)]
    return dict(zip(t["region"], t["mse"]))


def curve(m: Measurements, variant: str, region: str, split: str) -> np.ndarray:
    c = m.curves
    return c[(c["variant"] == variant) & (c["region"] == region) & (c["split"] == split)]["mse"].to_numpy()


def _overall(m: Measurements, per_region: Mapping[str, float]) -> float:
    """Shape-weighted mean of per-region MSEs (equal frame counts): the overall MSE of the three networks."""
    w = np.array([m.shapes_per_region[r] for r in REGIONS], dtype=float)
    return float(np.dot(w, [per_region[r] for r in REGIONS]) / w.sum())


def kernel_table(m: Measurements, select_on: str, variance: float = 0.85) -> pd.DataFrame:
    """Test MSE per kernel (rows) and region (columns) at one PCA variance, the shape parameter chosen on
    `select_on`, plus the mean over regions."""
    k = m.kernels[np.isclose(m.kernels["pca_variance"], variance)]
    out = {}
    for (kernel, region), g in k.groupby(["kernel", "region"], sort=False):
        crit = g[f"{select_on}_mse"].to_numpy()
        out[(kernel, region)] = float(g["test_mse"].to_numpy()[int(np.argmin(crit))]) if len(g) else np.nan
    table = pd.Series(out).unstack()[list(REGIONS)].reindex(list(KERNELS))
    table["mean"] = table[list(REGIONS)].mean(axis=1)
    return table


def ann_epoch_stats(m: Measurements, variant: str, select_on: str) -> dict[str, dict]:
    """Per region: the epoch chosen on `select_on` (its minimum), the test MSE there, at 1500 and at the end."""
    out = {}
    for r in REGIONS:
        test = curve(m, variant, r, "test")
        crit = curve(m, variant, r, select_on)
        best = int(np.argmin(crit))
        at = min(FINAL_EPOCHS, len(test)) - 1
        out[r] = dict(epoch=best + 1, test=float(test[best]), test_min=float(test.min()), at_1500=float(test[at]),
                      end=float(test[-1]), end_epoch=len(test), crit=float(crit[best]),
                      crit_end=float(crit[-1]))  # fmt: skip
    return out


# one function per claim: (value text, verdict) for one session
def claim_regions(m: Measurements, select_on: str) -> tuple[str, str]:
    regions = rbfn_mse(m, "paper", select_on)
    face = rbfn_mse(m, "no_regions", select_on)["overall"]
    order = regions["upper"] > regions["eyes"] > regions["lower"]
    better = regions["overall"] <= face
    text = (f"whole face {_fmt(face)}; regions {_triple(regions)} (overall {_fmt(regions['overall'])}); "
            f"order {'matches' if order else 'differs'}, regions {'≤' if better else '>'} whole face")  # fmt: skip
    return text, _count_verdict(int(order) + int(better), 2)


def claim_kernels(m: Measurements, select_on: str) -> tuple[str, str]:
    table = kernel_table(m, select_on)["mean"]
    others = table.drop(list(GOOD_KERNELS))
    best_other = others.idxmin()
    beats = [k for k in GOOD_KERNELS if table[k] < others.min()]
    text = (f"mean test MSE: multiquadric {_fmt(table['multiquadric'])}, linear {_fmt(table['linear'])}; "
            f"best other: {best_other} {_fmt(others.min())}; ranking: {', '.join(table.sort_values().index)}")
    return text, _count_verdict(len(beats), len(GOOD_KERNELS))


def claim_epochs(m: Measurements, select_on: str) -> tuple[str, str]:
    stats = ann_epoch_stats(m, "sigmoid [0,1]", select_on)
    # "rises after" on the curve that chose the epoch (test for the paper's selection, val for ours)
    lo, hi = EPOCH_WINDOW
    ok = [lo <= s["epoch"] <= hi and s["crit_end"] >= RISE * s["crit"] for s in stats.values()]
    end = stats["upper"]["end_epoch"]
    there, last = _triple({r: s["test"] for r, s in stats.items()}), _triple({r: s["end"] for r, s in stats.items()})
    epochs = " / ".join(str(s["epoch"]) for s in stats.values())
    text = f"{select_on} minimum at epoch {epochs}; test MSE there {there}, at {end}: {last}"
    return text, _count_verdict(sum(ok), len(ok))


def claim_ann_values(m: Measurements, select_on: str) -> tuple[str, str]:
    stats = ann_epoch_stats(m, "sigmoid [0,1]", "val")
    if select_on == "test":  # the paper's number: test MSE at its chosen 1500 epochs
        values = {r: s["at_1500"] for r, s in stats.items()}
        where = f"at {min(FINAL_EPOCHS, stats['upper']['end_epoch'])}"
    else:
        values, where = {r: s["test"] for r, s in stats.items()}, "at the val-selected epoch"
    ok = [1 / SCALE_FACTOR <= values[r] / PAPER_ANN_1500[r] <= SCALE_FACTOR for r in REGIONS]
    return f"{_triple(values)} ({where})", _count_verdict(sum(ok), len(ok))


def claim_raw(m: Measurements, select_on: str) -> tuple[str, str]:
    ann = {}
    for r in REGIONS:
        ann[r] = float(curve(m, "Huang, no whitening, no scaling", r, "test").min())
    final_raw = {r: float(curve(m, "no whitening, no scaling", r, "test").min()) for r in REGIONS}
    final = {r: float(curve(m, "sigmoid [0,1]", r, "test").min()) for r in REGIONS}
    paper = rbfn_mse(m, "paper", select_on)["overall"]
    raw = rbfn_mse(m, "no_whiten_no_scale", select_on)["overall"]
    ann_ok = all(v > 0.1 for v in ann.values())
    rbfn_ok = BARELY[0] <= raw / paper <= BARELY[1]
    text = (f"ANN (Huang) min test MSE without: {_triple(ann)}; final topologies without: {_triple(final_raw)} "
            f"(with: {_triple(final)}); RBFN overall {_fmt(paper)} → {_fmt(raw)} (x{raw / paper:.2f})")
    return text, _count_verdict(int(ann_ok) + int(rbfn_ok), 2)


def claim_activation(m: Measurements) -> tuple[str, str]:
    sig = ann_epoch_stats(m, "sigmoid [0,1]", "test")
    tanh = ann_epoch_stats(m, "tanh [-1,1]", "test")
    wins = [sig[r]["at_1500"] < tanh[r]["at_1500"] for r in REGIONS]
    o_sig = _overall(m, {r: s["at_1500"] for r, s in sig.items()})
    o_tanh = _overall(m, {r: s["at_1500"] for r, s in tanh.items()})
    text = (f"test MSE at {min(FINAL_EPOCHS, sig['upper']['end_epoch'])} epochs: sigmoid [0,1] "
            f"{_triple({r: s['at_1500'] for r, s in sig.items()})} (overall {_fmt(o_sig)}), tanh [-1,1] "
            f"{_triple({r: s['at_1500'] for r, s in tanh.items()})} (overall {_fmt(o_tanh)})")
    verdict = "holds" if all(wins) else ("partly" if o_sig < o_tanh or any(wins) else "does not hold")
    return text, verdict


def claim_scaling(m: Measurements) -> tuple[str, str]:
    parts, ok = [], 0
    for activation in ("sigmoid", "tanh"):
        o = {}
        for scale in ("[0,1]", "[-1,1]"):
            stats = ann_epoch_stats(m, f"{activation} {scale}", "test")
            o[scale] = _overall(m, {r: s["at_1500"] for r, s in stats.items()})
        ok += o["[0,1]"] < o["[-1,1]"]
        parts.append(f"{activation}: [0,1] {_fmt(o['[0,1]'])} vs [-1,1] {_fmt(o['[-1,1]'])}")
    return "overall test MSE at 1500 epochs, " + "; ".join(parts), _count_verdict(ok, 2)


def claim_timing(m: Measurements) -> tuple[str, str]:
    t = m.timing
    ratio = t["ann_fit_s"] / t["rbfn_fit_s"]
    text = (f"RBFN fit {_fmt(t['rbfn_fit_s'], 2)} s ({_fmt(t['rbfn_search_s'], 2)} s with the shape search "
            f"over {t['rbfn_grid_points']} values); one ANN (3 regions, {t['ann_fit_epochs']} epochs) "
            f"{_fmt(t['ann_fit_s'], 2)} s = {ratio:.0f}x; {t['population_networks']} ANNs x "
            f"{t['population_epochs']} epochs as one population {_fmt(t['population_s'], 2)} s")
    return text, "holds" if ratio >= SPEED_RATIO else "does not hold"


CLAIMS: list[tuple[str, str, str, Callable | None, str]] = [
    # id, claim, paper's number, function(m, select_on) or (m), rule
    ("1", "RBFN testing MSE per region, with and without regions (5.1, fig. 5)",
     "whole face 0.045; regions 0.076 / 0.043 / 0.018 (upper / eyes / lower)", claim_regions,
     "holds if our per-region order is the paper's (upper > eyes > lower) and the regional RBFN's overall test "
     "MSE is not above the whole-face one; partly if one of the two. Absolute values: not comparable (other data)."),
    ("2", "multiquadric and linear kernels beat inverse, gaussian, cubic, quintic, thin plate (5.2, fig. 10)",
     "MQ 0.077 / 0.043 / 0.01, linear 0.077 / 0.043 / 0.18; the others 'do not match at all'", claim_kernels,
     "at 85 % variance, mean test MSE over regions: holds if both multiquadric and linear are below every one of "
     "the other five; partly if one is."),
    ("3a", "ANN test error reaches its minimum around 1000-1500 epochs and rises after (5.1, 5.3, fig. 6, 12)",
     "minimum at ~1000-1500, rising to 5000", claim_epochs,
     f"final topologies, sigmoid, [0,1]: holds if in every region the minimum lies in epochs {EPOCH_WINDOW[0]}-"
     f"{EPOCH_WINDOW[1]} and the last epoch's MSE is >= {RISE:g}x the minimum (on the curve that selects: test "
     "in 3a, val in 7.3a); partly if in some regions."),
    ("3b", "ANN test error at 1500 epochs for 10-10 / 15-10 / 25 (5.3, fig. 12)", "about 0.04 / 0.03 / 0.01",
     claim_ann_values, f"holds if every region is within a factor {SCALE_FACTOR:g} of the paper's value; partly if "
     "some are. Same units (weights in [0, 1]) but other data: a comparison of scale, not of results."),
    ("4", "without whitening and scaling the ANN's testing error stays above 0.1 while the RBFN's barely "
     "changes (5.1, fig. 7)", "ANN > 0.1 in all regions; RBFN 0.072 / 1.75 / 0.022 (the eyes changed a lot)",
     claim_raw, f"ANN (Huang's topology, as in 5.1): its minimum test MSE over all epochs > 0.1 in every region; "
     f"RBFN: overall test MSE changes by less than a factor {BARELY[1]:g}. Holds if both, partly if one."),
    ("5a", "sigmoid beats tanh (5.1, 5.3, fig. 9)", "sigmoid [0,1] lower than tanh [-1,1]; tanh 'unacceptable'",
     None, "final topologies at 1500 epochs, each activation on its paper range: holds if sigmoid is lower in "
     "every region; partly if in the overall or some regions."),
    ("5b", "[0,1] scaling beats [-1,1] (5.1)", "lowest testing errors with [0,1]", None,
     "overall test MSE at 1500 epochs of the final topologies: holds if [0,1] is lower for both sigmoid and "
     "tanh; partly if for one."),
    ("6", "the RBFN trains in seconds, an ANN in minutes (6)", "RBFN 'only seconds'; one ANN 'over a minute', "
     "'several minutes'", None, f"holds if one ANN fit takes >= {SPEED_RATIO:g}x one RBFN fit. Absolute times: "
     "not comparable (2014 PyBrain vs numpy/torch here)."),
]
VAL_CLAIMS = ("1", "2", "3a", "3b", "4")


def build_claims(emb: Measurements, rig: Measurements | None, rig_note: str) -> list[Claim]:
    """The report's rows: every claim with the paper's selection on test, then those the selection affects
    again with selection on the validation frames."""

    def evaluate(fn, m, select_on):
        if m is None:
            return f"skipped: {rig_note}", "skipped"
        if fn is claim_activation or fn is claim_scaling or fn is claim_timing:
            return fn(m)
        return fn(m, select_on)

    fns = {"5a": claim_activation, "5b": claim_scaling, "6": claim_timing}
    rows = []
    for select_on in ("test", "val"):
        for cid, text, paper, fn, rule in CLAIMS:
            fn = fn or fns[cid]
            if select_on == "val" and cid not in VAL_CLAIMS:
                continue
            e, ve = evaluate(fn, emb, select_on)
            r, vr = evaluate(fn, rig, select_on)
            if select_on == "val":
                cid, text = f"7.{cid}", f"{text} — selected on validation frames"
                paper = "(paper selected on test)"
            rows.append(Claim(cid, text, paper, e, r, ve, vr, rule))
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
    axes[0].legend(fontsize=7)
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
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")


def write_figures(sessions: list[Measurements], out: Path) -> list[Path]:
    paths = []
    n = len(sessions)
    # RBFN regions (fig. 5)
    fig, axes = _new(1, n, (5.5 * n, 3.6))
    for ax, m in zip(axes[0], sessions):
        labels = [*REGIONS, "face"]
        series = {
            f"ours, shape on {sel}": {**rbfn_mse(m, "paper", sel), "face": rbfn_mse(m, "no_regions", sel)["overall"]}
            for sel in ("test", "val")
        } | {
            "mean predictor": {**rbfn_mse(m, "paper", "val", "baseline_test"),
                               "face": rbfn_mse(m, "no_regions", "val", "baseline_test")["overall"]},
            "paper": PAPER_RBFN,
        }  # fmt: skip
        x = np.arange(len(labels))
        for i, (name, values) in enumerate(series.items()):
            ax.bar(x + 0.2 * i - 0.3, [values[r] for r in labels], 0.2, label=name)
        ax.set_xticks(x, labels)
        ax.set_yscale("log")
        ax.set_ylabel("test MSE")
        ax.set_title(f"RBFN with / without regions: {m.name}", fontsize=10)
        ax.legend(fontsize=7)
    paths.append(save_figure(fig, out / "rbfn_regions.png"))
    # kernels (fig. 10)
    fig, axes = _new(2, n, (6 * n, 7))
    for j, m in enumerate(sessions):
        for i, select_on in enumerate(("test", "val")):
            plot_kernel_bars(kernel_table(m, select_on)[list(REGIONS)], axes[i][j],
                             f"{m.name}: kernels, shape selected on {select_on}")  # fmt: skip
    paths.append(save_figure(fig, out / "kernels.png"))
    # ANN curves of the final topologies (fig. 6, 12)
    fig, axes = _new(n, 3, (13, 3.5 * n))
    for i, m in enumerate(sessions):
        c = m.curves[m.curves["variant"] == "sigmoid [0,1]"]
        plot_epoch_curves(c, {r: rbfn_mse(m, "paper", "val")[r] for r in REGIONS}, title=f"{m.name}: ",
                          paper=PAPER_ANN_1500, axes=axes[i])  # fmt: skip
    paths.append(save_figure(fig, out / "ann_curves.png"))
    # test curves of the variants (fig. 7, 9)
    for name, variants in (
        ("whitening_scaling.png", ["Huang", "Huang, no whitening, no scaling", "sigmoid [0,1]",
                                   "no whitening, no scaling", "whitening, no scaling"]),
        ("activation.png", ["sigmoid [0,1]", "tanh [-1,1]", "sigmoid [-1,1]", "tanh [0,1]"]),
    ):  # fmt: skip
        fig, axes = _new(n, 3, (13, 3.5 * n))
        for i, m in enumerate(sessions):
            for ax, r in zip(axes[i], REGIONS):
                for v in variants:
                    ax.plot(np.arange(1, len(curve(m, v, r, "test")) + 1), curve(m, v, r, "test"), lw=1, label=v)
                if name.startswith("whitening"):
                    ax.axhline(0.1, color="black", ls="--", lw=0.8, label="0.1 (paper)")
                ax.set_yscale("log")
                ax.set_title(f"{m.name}: {r} (test MSE)", fontsize=10)
                ax.set_xlabel("epoch")
                ax.grid(alpha=0.3)
            axes[i][0].legend(fontsize=6)
        paths.append(save_figure(fig, out / name))
    # timing
    fig, axes = _new(1, 1, (6, 3.2))
    ax = axes[0][0]
    keys = [("rbfn_fit_s", "RBFN fit"), ("rbfn_search_s", "RBFN + shape search"), ("ann_fit_s", "one ANN fit")]
    x = np.arange(len(keys))
    for i, m in enumerate(sessions):
        ax.bar(x + 0.35 * i - 0.175 * (n - 1), [m.timing[k] for k, _ in keys], 0.35, label=m.name)
    ax.set_xticks(x, [label for _, label in keys])
    ax.set_yscale("log")
    ax.set_ylabel("seconds")
    ax.legend(fontsize=8)
    ax.set_title("Training time (wall clock, this machine)", fontsize=10)
    paths.append(save_figure(fig, out / "timing.png"))
    return paths


# ============================================================================================== report
DATA_DIFFERENCES = [
    "**The data are not the paper's.** The paper used one actor's optical capture (59 markers, 33 hand-labelled "
    "FACS poses) and a hand-rigged character. Ours: (a) the *embedded* session, a simulated capture generated by "
    "`retarget_lab.synthetic` with the same marker count, regions and 33 FACS training poses, labels derived from "
    "the AUs plus labelling noise; (b) the *rig* session, the ICT-FaceKit head driven by a real Live Link Face "
    "take, with simulated markers (52 face + 6 rigid), 40 training poses chosen far apart in weight space. "
    "Absolute MSEs therefore measure different problems; orderings and trends are what we compare.",
    "**Test and validation frames.** The paper's test set is its testing clips (size not given). The embedded "
    "session labels 9 test and 9 validation frames in the dialogue clips; the rig session 80 test and 40 val "
    "frames from held-out blocks of the take. With 9 frames, differences below ~20 % are noise.",
    "**Selection.** The paper chose shape parameters, topologies and epochs on the test frames. Rows 1-6 do the "
    "same (so they are optimistic, like the paper's); rows 7.x repeat the selection-dependent claims with the "
    "choice made on the validation frames.",
    "**Models.** RBFNs use scipy's `Rbf` formulas (the paper used scipy too); ANNs are the paper's preset: PyBrain's "
    "per-sample backprop (one SGD step per sample at learning rate 0.01, a fresh sample order every epoch), N(0, 1) "
    "initial weights, float64, one seed; checked against PyBrain itself to 1e-10 (tests/test_pybrain_equivalence.py). "
    "The curves are the MSE after each epoch; PyBrain's `train()` returns 0.5 x the MSE seen during the pass. "
    "Whitening before a [0,1] range scaling changes nothing (the scaling undoes the per-"
    "component variance), so 'whitening and scaling' reduces to 'scaling' in our pipeline.",
    "**Timing.** Wall clock on this machine; the paper's 2014 Python/PyBrain times are not comparable in "
    "absolute terms, only the RBFN/ANN ratio is.",
]


def md_table(headers: Sequence[str], rows: Sequence[Sequence]) -> str:
    def cell(v) -> str:
        text = _fmt(v) if isinstance(v, (float, np.floating)) else str(v)
        return text.replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def _details(sessions: list[Measurements]) -> list[str]:
    out = []
    out += ["## RBFN per region (claims 1, 4)", "", "Test MSE (weight units); mean = the mean training pose.", ""]
    rows = []
    for m in sessions:
        for variant in RBFN_VARIANTS:
            for select_on in ("test", "val"):
                v = rbfn_mse(m, variant, select_on)
                rows.append([m.name, variant, select_on, *(v.get(r, np.nan) for r in (*REGIONS, "overall")),
                             rbfn_mse(m, variant, select_on, "baseline_test")["overall"]])  # fmt: skip
    out += [md_table(["session", "preprocessing", "shape on", *REGIONS, "overall", "mean pred."], rows), ""]
    out += ["![RBFN regions](figures/rbfn_regions.png)", ""]
    out += ["## Kernels (claim 2)", ""]
    for m in sessions:
        for select_on in ("test", "val"):
            t = kernel_table(m, select_on)
            out += [f"{m.name}, 85 % variance, shape selected on {select_on}:", ""]
            out += [md_table(["kernel", *REGIONS, "mean"], [[k, *row] for k, row in t.iterrows()]), ""]
        if m.kernels["pca_variance"].nunique() > 1:
            rows = []
            for v in sorted(m.kernels["pca_variance"].unique()):
                t = kernel_table(m, "val", v)["mean"].sort_values()
                rows.append([f"{v:.2f}", ", ".join(f"{k} {_fmt(x)}" for k, x in t.items())])
            out += [f"{m.name}, every PCA variance (shape on val), kernels by mean test MSE:", ""]
            out += [md_table(["PCA variance", "ranking"], rows), ""]
    out += ["![kernels](figures/kernels.png)", ""]
    out += ["## ANN curves (claims 3, 4, 5)", ""]
    rows = []
    for m in sessions:
        for variant in ANN_VARIANTS:
            hidden = m.networks[m.networks["variant"] == variant]["hidden"].tolist()
            t = ann_epoch_stats(m, variant, "test")
            v = ann_epoch_stats(m, variant, "val")
            rows.append([m.name, variant, " / ".join(hidden), _triple({r: s["at_1500"] for r, s in t.items()}),
                         _triple({r: s["test_min"] for r, s in t.items()}),
                         " / ".join(str(s["epoch"]) for s in t.values()),
                         " / ".join(str(s["epoch"]) for s in v.values()),
                         _triple({r: s["test"] for r, s in v.items()}),
                         _triple({r: s["end"] for r, s in t.items()})])  # fmt: skip
    end = sessions[0].timing["population_epochs"]
    out += [md_table(["session", "ANN", "hidden (u / e / l)", "test @1500", "min test", "epoch of min test",
                      "epoch of min val", "test @ val epoch", f"test @{end}"], rows), ""]  # fmt: skip
    out += ["![ANN curves](figures/ann_curves.png)", "", "![whitening and scaling](figures/whitening_scaling.png)",
            "", "![activation](figures/activation.png)", ""]  # fmt: skip
    out += ["## Timing (claim 6)", ""]
    rows = [[m.name, m.timing["rbfn_fit_s"], m.timing["rbfn_search_s"], m.timing["ann_fit_s"],
             m.timing["ann_fit_epochs"], m.timing["population_s"], m.timing["population_networks"]] for m in sessions]
    out += [md_table(["session", "RBFN fit (s)", "RBFN + shape search (s)", "one ANN (s)", "ANN epochs",
                      "ANN population (s)", "networks"], rows), ""]  # fmt: skip
    out += ["The single ANN is `ANNRegressor` (per-sample, compiled), the three regions one after the other; the "
            "population trains every ANN of this report at once (`train_population`).", "",
            "![timing](figures/timing.png)", ""]  # fmt: skip
    return out


def render_report(claims: list[Claim], sessions: list[Measurements], settings: Settings, rig_note: str,
                  seconds: float, command: str) -> str:  # fmt: skip
    lines = ["# Reproduction report: Costigan, Prasad & McDonnell 2014, *Facial retargeting using neural networks*",
             ""]  # fmt: skip
    mode = "**quick** (shortened: fewer epochs, coarser shape grid, 85 % only — not for conclusions)" if (
        settings.quick) else "full"
    variances = ", ".join(f"{v:.2f}" for v in settings.variances)
    lines += [f"- command: `{command}`", f"- mode: {mode}; ANN curves to {settings.curve_epochs} epochs, shape "
              f"grid step {settings.shape_step}, kernel study at PCA {variances}",
              f"- run time: {seconds:.0f} s on {os.cpu_count()} CPU cores ({platform.machine()}, Python "
              f"{platform.python_version()}), {_dt.datetime.now().isoformat(timespec='seconds')}"]  # fmt: skip
    for m in sessions:
        lines.append(f"- {m.name}: {m.description} (measured in {m.seconds:.0f} s)")
    if rig_note:
        lines.append(f"- rig session: **skipped** — {rig_note}")
    lines += ["", "## Claims", "",
              "MSE is in weight units (blendshape weights in [0, 1]); `a / b / c` = upper / eyes / lower. Rows 1-6 "
              "select shape parameters and epochs on the test frames, as the paper did; rows 7.x repeat the "
              "selection-dependent claims with the selection on the validation frames.", ""]  # fmt: skip
    lines.append(md_table(["#", "claim", "paper", "embedded", "rig", "verdict"],
                          [[c.id, c.claim, c.paper, c.embedded, c.rig, c.verdict] for c in claims]))  # fmt: skip
    lines += ["", "## How our data differ from the paper's", ""] + [f"- {d}" for d in DATA_DIFFERENCES]
    lines += ["", "## Verdict rules", ""]
    lines += [f"- **{cid}**: {rule}" for cid, _, _, _, rule in CLAIMS]
    lines += ["- **7.x**: the same rule as the claim it repeats; the shape parameter is the val-minimum of the "
              "grid, the epoch the val-minimum of the curve.", ""]  # fmt: skip
    lines += _details(sessions)
    return "\n".join(lines) + "\n"


def paper_report(
    out: Path,
    quick: bool = False,
    rig: bool = True,
    log: Callable[[str], None] | None = None,
    command: str | None = None,
) -> list[Path]:
    """Run every experiment, write report.md, claims.json, measurements and figures into `out`."""
    from retarget_lab.rig_session import load_rig_session
    from retarget_lab.synthetic import make_session

    log = log or (lambda s: print(s, file=sys.stderr))
    out = Path(out)
    settings = Settings.make(quick)
    started = time.perf_counter()
    log(f"paper report ({'quick' if quick else 'full'}) -> {out}")
    sessions = [measure_session(make_session(seed=0), settings, log)]
    rig_note = ""
    if not rig:
        rig_note = "--no-rig was given"
    else:
        t = time.perf_counter()
        session = load_rig_session("ict", "alex_rom_3", seed=0)  # the packed rig and take (retarget_lab.rig_asset)
        log(f"  rig session built from the packed ICT-FaceKit rig and take ({time.perf_counter() - t:.1f} s)")
        sessions.append(measure_session(session, settings, log))
    rig_m = sessions[1] if len(sessions) > 1 else None
    if rig_note:
        log(f"  rig session skipped: {rig_note}")
    claims = build_claims(sessions[0], rig_m, rig_note)
    figures = write_figures(sessions, out / "figures")
    written = list(figures)
    for m in sessions:
        for table in ("rbfn", "kernels", "networks"):
            write_csv(out / "data" / f"{m.name}_{table}.csv", getattr(m, table))
            written.append(out / "data" / f"{m.name}_{table}.csv")
    seconds = time.perf_counter() - started
    claims_json = {
        "quick": quick, "seconds": seconds, "rig_skipped": rig_note or None, "settings": asdict(settings),
        "sessions": {m.name: {"description": m.description, "timing": m.timing, "seconds": m.seconds}
                     for m in sessions},
        "claims": [asdict(c) | {"verdict": c.verdict} for c in claims],
    }  # fmt: skip
    write_json(out / "claims.json", claims_json)
    text = render_report(claims, sessions, settings, rig_note, seconds, command or _command(quick, rig, out))
    atomic_write(out / "report.md", lambda tmp: tmp.write_text(text))
    written += [out / "claims.json", out / "report.md"]
    log(f"paper report done in {seconds:.0f} s")
    return written


def _command(quick: bool, rig: bool, out: Path) -> str:
    return " ".join(["retarget-lab-report --paper", f"--out {out}", *(["--quick"] if quick else []),
                     *([] if rig else ["--no-rig"])])  # fmt: skip


__all__ = ["Claim", "Measurements", "Settings", "build_claims", "measure_session", "paper_report",
           "plot_epoch_curves", "plot_kernel_bars"]
