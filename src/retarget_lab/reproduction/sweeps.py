"""Claims of the paper read from sweeps a user ran (`retarget-lab-report --paper SWEEP_DIR...`).

A sweep holds one run per configuration (one seed), so its rows stand beside the report's own seeded rows
rather than replacing them: they show what the user's own search says about the same sentence, with the
bootstrap interval over frames of each MSE (when the trials stored their per-frame errors) and, for an ANN
search, how far a selection on the validation frames can be trusted (val-to-test rank correlation per region).

Recognised studies (by what their trials hold, not by name):
- an RBFN kernel study (`+sweeps=rbf_kernels`): RBFN trials over all seven kernels, with the shape parameter
  selected on test and/or val, at PCA variance 0.85 among others -> P12, P13 (and P12v when selected on val);
- an ANN search (`+sweeps=ann_search`): ANN trials each restricted to one region -> P17 and the selection noise.
A sweep that holds neither, or a kernel study that lacks a kernel or the 0.85 variance, is an error naming it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from retarget_lab.errors import RetargetError, few
from retarget_lab.models import KERNELS
from retarget_lab.reports.tables import SweepTables, load_sweep, rank_agreement
from retarget_lab.reproduction import rules as R

REGIONS = ("upper", "eyes", "lower")
PAPER_VARIANCE = 0.85


@dataclass
class SweepClaim:
    id: str
    claim: str
    paper: str
    sweep: str  # where: the sweep directory and study
    shown: str  # our numbers
    verdict: str
    rule: str
    values: dict = field(default_factory=dict)


def _col(trials: pd.DataFrame, key: str) -> pd.Series:
    return trials.get(f"config/{key}", pd.Series([None] * len(trials), index=trials.index))


def kernel_trials(trials: pd.DataFrame) -> pd.DataFrame:
    return trials[(trials["state"] == "COMPLETE") & (_col(trials, "model.name") == "rbfn")]


def ann_region_trials(trials: pd.DataFrame) -> pd.DataFrame:
    done = trials[(trials["state"] == "COMPLETE") & (_col(trials, "model.name") == "ann")]
    return done[_col(done, "region").isin(REGIONS)]


def check_kernel_study(source: str, study: str, trials: pd.DataFrame) -> pd.DataFrame:
    """The trials at PCA 0.85 of a kernel study, after checking it covers what P12 / P13 need."""
    kernels = set(_col(trials, "model.kernel").dropna().astype(str))
    missing = [k for k in KERNELS if k not in kernels]
    if missing:
        raise RetargetError(source, f"study {study}: the kernel claims need all seven kernels; missing {few(missing)}")
    variance = pd.to_numeric(_col(trials, "preprocess.pca_variance"), errors="coerce")
    at = trials[np.isclose(variance, PAPER_VARIANCE)]
    if not len(at):
        found = ", ".join(f"{v:g}" for v in sorted(variance.dropna().unique()))
        raise RetargetError(source, f"study {study}: no trial at PCA variance {PAPER_VARIANCE} (has {found})")
    absent = [c for r in REGIONS for c in (f"mse/test/{r}",) if c not in at.columns]
    if absent:
        raise RetargetError(source, f"study {study}: trials lack {few(absent)} (not a per-region run)")
    return at


def kernel_mse(at: pd.DataFrame, select_on: str) -> pd.DataFrame | None:
    """Test MSE per kernel (rows) and region (columns) of the trials whose shape was selected on `select_on`
    (kernels without a shape parameter: any trial), the best trial per kernel on that split."""
    sel = _col(at, "model.select_on").astype(str)
    shaped = ~_col(at, "model.kernel").isin(["linear", "cubic", "quintic", "thin_plate"])
    mine = at[(sel == select_on) | ~shaped]
    if set(mine["config/model.kernel"]) != set(KERNELS):
        return None
    criterion = f"mse/{select_on}/overall" if f"mse/{select_on}/overall" in mine else "value"
    best = mine.loc[mine.groupby("config/model.kernel")[criterion].idxmin()].set_index("config/model.kernel")
    return best.reindex(list(KERNELS))


def _interval(row: pd.Series, region: str) -> str:
    value = row[f"mse/test/{region}"]
    lo, hi = row.get(f"mse_lo/test/{region}"), row.get(f"mse_hi/test/{region}")
    if lo is None or pd.isna(lo):
        return f"{value:.3g}"
    return f"{value:.3g} [{lo:.3g}–{hi:.3g} over frames]"


def kernel_claims(source: str, study: str, trials: pd.DataFrame) -> list[SweepClaim]:
    at = check_kernel_study(source, study, trials)
    where = f"`{source}` (study {study}, PCA {PAPER_VARIANCE}, one run per kernel)"
    out = []
    for select_on in ("test", "val"):
        best = kernel_mse(at, select_on)
        if best is None:
            continue
        suffix = "" if select_on == "test" else "v"
        mean = best[[f"mse/test/{r}" for r in REGIONS]].mean(axis=1).to_dict()
        ranking = ", ".join(f"{k} {v:.3g}" for k, v in sorted(mean.items(), key=lambda kv: kv[1]))
        out.append(SweepClaim(f"P12{suffix}", f"multiquadric and linear beat the other five kernels (shape on "
                              f"{select_on})", "MQ and linear 'performed quite well'", where,
                              f"mean test MSE over regions: {ranking}", R.rule_p12_good_kernels(mean),
                              _doc(R.rule_p12_good_kernels), {"mean_test": mean}))  # fmt: skip
        if select_on == "test":
            mq = {r: float(best.loc["multiquadric", f"mse/test/{r}"]) for r in REGIONS}
            lin = {r: float(best.loc["linear", f"mse/test/{r}"]) for r in REGIONS}
            shown = (f"multiquadric {' / '.join(_interval(best.loc['multiquadric'], r) for r in REGIONS)}; linear "
                     f"{' / '.join(_interval(best.loc['linear'], r) for r in REGIONS)}")  # fmt: skip
            out.append(SweepClaim("P13", "multiquadric and linear give similar errors", "0.077 / 0.043 / 0.01 vs "
                                  "0.077 / 0.043 / 0.18", where, shown, R.rule_p13_mq_like_linear(mq, lin),
                                  _doc(R.rule_p13_mq_like_linear), {"multiquadric": mq, "linear": lin}))  # fmt: skip
    if not out:
        raise RetargetError(source, f"study {study}: no trials with model.select_on test or val for every kernel")
    return out


def search_claims(source: str, study: str, trials: pd.DataFrame) -> list[SweepClaim]:
    variances = pd.to_numeric(_col(trials, "preprocess.pca_variance"), errors="coerce").nunique() or 1
    per_region = {r: int((_col(trials, "region") == r).sum()) for r in REGIONS}
    networks = [round(per_region[r] / variances) for r in REGIONS]
    where = f"`{source}` (study {study}, {len(trials)} complete trials, {variances} PCA variances)"
    shown = (f"networks per region and variance: {' / '.join(map(str, networks))}; in all {len(trials)} "
             f"(the paper: ~360)")  # fmt: skip
    out = [SweepClaim("P17", "networks in the ANN search", "~30 per region x 3 regions x 4 variances = ~360", where,
                      shown, R.rule_p17_network_count(networks), _doc(R.rule_p17_network_count),
                      {"per_region": dict(zip(REGIONS, networks)), "trials": len(trials)})]  # fmt: skip
    ranks = rank_agreement(trials.assign(study=study))
    if len(ranks):
        text = "; ".join(f"{r.region}: Spearman {r.spearman:.2f} over {r.trials} trials, test MSE of the val pick "
                         f"{r.val_pick_test:.3g} vs best {r.best_test:.3g}" for r in ranks.itertuples())  # fmt: skip
        out.append(SweepClaim("sel", "selection noise: does the val pick win on test? (the paper selected on 9 test "
                              "frames)", "(not measured)", where, text, "measured", "Spearman rank correlation of "
                              "the trials' val and test MSE per region; near 0 means a pick on val is a lottery on "
                              "test.", ranks.to_dict("list")))  # fmt: skip
    return out


def _doc(rule) -> str:
    return " ".join((rule.__doc__ or "").split())


def sweep_claims(sources: Sequence[str]) -> list[SweepClaim]:
    """Every claim the given sweeps can speak to; an error for a sweep that holds nothing the report reads."""
    out: list[SweepClaim] = []
    for source in sources:
        tables: SweepTables = load_sweep(source)
        found = []
        for study, trials in tables.trials.groupby("study", sort=False):
            kernels, search = kernel_trials(trials), ann_region_trials(trials)
            if _col(kernels, "model.kernel").nunique() > 1:
                found += kernel_claims(str(source), str(study), kernels)
            elif len(search) and _col(search, "region").nunique() > 1:
                found += search_claims(str(source), str(study), search)
        if not found:
            raise RetargetError(str(source), "holds no study the paper report reads: an RBFN kernel study (complete "
                                "trials over model.kernel, like +sweeps=rbf_kernels) or an ANN search (complete "
                                "trials over region, like +sweeps=ann_search)")  # fmt: skip
        out += found
    return out
