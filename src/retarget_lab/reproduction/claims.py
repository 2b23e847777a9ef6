"""The report's claims: each one's numbers per seed (`c_pN`), their median [min-max] and the verdict of its rule
(`retarget_lab.reproduction.rules`) on the medians and on each seed."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from retarget_lab.models import KERNELS
from retarget_lab.reproduction import rules as R
from retarget_lab.reproduction.runs import (
    ACTIVATION_COMBOS,
    REGIONS,
    Measurements,
    paper_variance,
)


# ============================================================================================== formatting
def fmt_value(x: float | None, digits: int = 3) -> str:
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
    return " / ".join(fmt_value(values[r]) for r in regions)


def md_table(headers: Sequence[str], rows: Sequence[Sequence]) -> str:
    def cell(v) -> str:
        text = fmt_value(v) if isinstance(v, (float, np.floating)) else str(v)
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
    return dict(
        epoch=best + 1,
        test=float(test[best]),
        test_min=float(test.min()),
        crit=float(crit[best]),
        at_1500=float(test[min(R.PAPER_FINAL_EPOCHS, len(test)) - 1]),
        end=float(test[-1]),
        crit_end=float(crit[-1]),
        test_median=float(np.median(test)),
        train_min=float(train.min()),
    )


def ann_at(m: Measurements, seed: int, variant: str, select_on: str, key: str) -> dict[str, float]:
    regions = ["face"] if "no regions" in variant else REGIONS
    return {r: epoch_stats(m, seed, variant, r, select_on)[key] for r in regions}


def ann_chosen(m: Measurements, seed: int, variant: str, select_on: str) -> dict[str, float]:
    """The paper's number (test selection: the test MSE at its chosen 1500 epochs) or ours (val selection: the
    test MSE at the epoch of the val minimum)."""
    return ann_at(m, seed, variant, select_on, "at_1500" if select_on == "test" else "test")


def kernel_table(m: Measurements, seed: int, select_on: str, variance: float | None = None) -> pd.DataFrame:
    """Test MSE per kernel (rows) and region (columns) at one PCA variance, the shape parameter chosen on
    `select_on`, plus the mean over regions; at the preset's variance (conf/preprocess/paper.yaml) by default."""
    variance = paper_variance() if variance is None else variance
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
    return args, {
        "train": args[0],
        "test": {**{r: test[r] for r in REGIONS}, "face": rbfn_mse(m, seed, "no_regions", sel)["overall"]},
    }


def c_p2(m, seed, sel):
    rbfn_r = rbfn_mse(m, seed, "paper", sel)["overall"]
    rbfn_f = rbfn_mse(m, seed, "no_regions", sel)["overall"]
    ann_r = overall(m, ann_at(m, seed, "Huang", sel, "test"))
    ann_f = ann_at(m, seed, "Huang, no regions", sel, "test")["face"]
    return (rbfn_r, rbfn_f, ann_r, ann_f), {
        "RBFN regions": rbfn_r,
        "RBFN face": rbfn_f,
        "ANN regions": ann_r,
        "ANN face": ann_f,
    }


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
    return (epochs, at_min, end), {
        f"{sel} minimum at epoch": epochs,
        f"{sel} MSE there": at_min,
        f"at epoch {m.curves['epoch'].max()}": end,
    }


def c_p7(m, seed, sel):
    w = {r: rbfn_mse(m, seed, "paper", sel)[r] for r in REGIONS}
    raw = {r: rbfn_mse(m, seed, "no_whiten_no_scale", sel)[r] for r in REGIONS}
    return (w, raw), {"with": w, "without": raw}


def c_p8(m, seed, sel):
    med = ann_at(m, seed, "Huang, no whitening, no scaling", sel, "test_median")
    raw_min = ann_at(m, seed, "Huang, no whitening, no scaling", sel, "test_min")
    with_min = ann_at(m, seed, "Huang", sel, "test_min")
    return (med, raw_min, with_min), {
        "without: median over epochs": med,
        "without: min": raw_min,
        "with: min": with_min,
    }


def c_p9(m, seed, sel):
    rw = rbfn_mse(m, seed, "paper", sel)["overall"]
    rn = rbfn_mse(m, seed, "whiten_no_scale", sel)["overall"]
    aw = overall(m, ann_at(m, seed, "Huang", sel, "test_min"))
    an = overall(m, ann_at(m, seed, "Huang, whitening, no scaling", sel, "test_min"))
    return (rw, rn, aw, an), {
        "RBFN with scaling": rw,
        "RBFN whitening only": rn,
        "ANN with scaling (min)": aw,
        "ANN whitening only (min)": an,
    }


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
    """One ANN fit against the RBFN fit *with its shape-parameter search* (`rbfn_search_s`: the paper's RBFN
    'to the final standard'); the fit at a fixed shape (`rbfn_fit_s`) is shown beside it, not judged."""
    t = _timing(m, seed)
    return (t["ann_fit_s"], t["rbfn_search_s"]), {
        "one ANN fit (s)": t["ann_fit_s"],
        "RBFN fit with shape search (s)": t["rbfn_search_s"],
        "ratio": t["ann_fit_s"] / t["rbfn_search_s"],
        "RBFN fit at one shape (s)": t["rbfn_fit_s"],
    }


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
        "P16",
        "RBFN trains in seconds, an ANN in minutes (6)",
        "seconds (with the shape search) vs 'several minutes'",
        c_p16,
        R.rule_p16_speed,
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
        """Both sessions' verdicts, each with the rule's reason (why "partly" / "does not hold") after it."""
        return (
            f"embedded: {verdict_text(self.verdict_embedded)} ({self.seeds_embedded}); rig: "
            f"{verdict_text(self.verdict_rig)} ({self.seeds_rig})"
        )


def verdict_text(verdict: str) -> str:
    reason = R.reason_of(verdict)
    return f"**{verdict}** — {reason}" if reason else f"**{verdict}**"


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
        return fmt_value(med)
    return f"{fmt_value(med)} [{fmt_value(lo)}–{fmt_value(hi)}]"


def build_claims(emb: Measurements, rig: Measurements | None, rig_note: str) -> list[Claim]:
    """The report's rows: every claim with the paper's selection on test, then those the selection affects
    again with the selection on the validation frames (ids P2v, ...)."""
    rows = []
    for select_on in ("test", "val"):
        for spec in CLAIMS:
            if select_on == "val" and not spec.on_val:
                continue
            e = evaluate_claim(spec, emb, select_on)
            r = (
                evaluate_claim(spec, rig, select_on)
                if rig is not None
                else (f"skipped: {rig_note}", "skipped", "-", {})
            )
            cid, title, paper = spec.id, spec.title, spec.paper
            if select_on == "val":
                cid, title, paper = f"{cid}v", f"{title} — selected on validation frames", "(paper selected on test)"
            rule = " ".join((spec.rule.__doc__ or "").split())
            rows.append(
                Claim(
                    cid,
                    title,
                    R.QUOTES[spec.id],
                    paper,
                    e[0],
                    r[0],
                    e[1],
                    r[1],
                    e[2],
                    r[2],
                    rule,
                    {"embedded": e[3], "rig": r[3]},
                )
            )
    return rows
