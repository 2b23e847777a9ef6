"""Claims of the paper read from sweeps a user ran (`retarget-lab-report --paper SWEEP_DIR...`).

A sweep holds one run per configuration (one seed), so its rows stand beside the report's own seeded rows
rather than replacing them: they show what the user's own search says about the same sentence, with the
bootstrap interval over frames of each MSE (when the trials stored their per-frame errors) and, for an ANN
search, how far a selection on the validation frames can be trusted (val-to-test rank correlation per region).

Recognised studies (by what their trials hold, not by name):
- an RBFN kernel study (`+sweeps=rbf_kernels`): RBFN trials over all seven kernels, with the shape parameter
  selected on test and/or val, at PCA variance 0.85 among others -> P12, P13 (and P12v when selected on val);
- an ANN search (`+sweeps=ann_search`): ANN trials each restricted to one region -> P17 and the selection noise;
  with its tanh half (`+sweeps=ann_search_tanh`, given beside it) -> P11 (sigmoid [0,1] versus tanh [-1,1]);
- a preprocessing study (`+sweeps=preprocessing_rbfn`, `+sweeps=preprocessing_ann`): trials over whitening,
  scaling and regions at PCA 0.85 -> P7 (RBFN), P8 (ANN, from the trials' test curves), and with both models
  P2 (regions versus the whole face) and P9 (whitening without scaling);
- an epoch study (`+sweeps=ann_epochs`): ANN trials per region over model.epochs -> P6 (the test MSE against
  the epochs trained) and P14 (at 1500 epochs, when the grid holds it).
A sweep that holds none of these, or a study that lacks what its claims need (a kernel, the 0.85 variance, a
preprocessing variant, the test curves), is an error naming it, before any experiment runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from retarget_lab.errors import RetargetError, few
from retarget_lab.models import KERNELS, SHAPED_KERNELS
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
    shaped = ~_col(at, "model.kernel").isin([k for k in KERNELS if k not in SHAPED_KERNELS])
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
    unit = row.get(f"ci_n/test/{region}")
    over = "blocks of frames" if isinstance(unit, str) and unit.endswith("blocks") else "frames"
    return f"{value:.3g} [{lo:.3g}–{hi:.3g} over {over}]"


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
        out.append(
            SweepClaim(
                f"P12{suffix}",
                f"multiquadric and linear beat the other five kernels (shape on {select_on})",
                "MQ and linear 'performed quite well'",
                where,
                f"mean test MSE over regions: {ranking}",
                R.rule_p12_good_kernels(mean),
                _doc(R.rule_p12_good_kernels),
                {"mean_test": mean},
            )
        )
        if select_on == "test":
            mq = {r: float(best.loc["multiquadric", f"mse/test/{r}"]) for r in REGIONS}
            lin = {r: float(best.loc["linear", f"mse/test/{r}"]) for r in REGIONS}
            shown = (
                f"multiquadric {' / '.join(_interval(best.loc['multiquadric'], r) for r in REGIONS)}; linear "
                f"{' / '.join(_interval(best.loc['linear'], r) for r in REGIONS)}"
            )
            out.append(
                SweepClaim(
                    "P13",
                    "multiquadric and linear give similar errors",
                    "0.077 / 0.043 / 0.01 vs 0.077 / 0.043 / 0.18",
                    where,
                    shown,
                    R.rule_p13_mq_like_linear(mq, lin),
                    _doc(R.rule_p13_mq_like_linear),
                    {"multiquadric": mq, "linear": lin},
                )
            )
    if not out:
        raise RetargetError(source, f"study {study}: no trials with model.select_on test or val for every kernel")
    return out


def search_claims(source: str, study: str, trials: pd.DataFrame) -> list[SweepClaim]:
    variances = pd.to_numeric(_col(trials, "preprocess.pca_variance"), errors="coerce").nunique() or 1
    per_region = {r: int((_col(trials, "region") == r).sum()) for r in REGIONS}
    networks = [round(per_region[r] / variances) for r in REGIONS]
    where = f"`{source}` (study {study}, {len(trials)} complete trials, {variances} PCA variances)"
    shown = (
        f"networks per region and variance: {' / '.join(map(str, networks))}; in all {len(trials)} (the paper: ~360)"
    )
    out = [
        SweepClaim(
            "P17",
            "networks in the ANN search",
            "~30 per region x 3 regions x 4 variances = ~360",
            where,
            shown,
            R.rule_p17_network_count(networks),
            _doc(R.rule_p17_network_count),
            {"per_region": dict(zip(REGIONS, networks)), "trials": len(trials)},
        )
    ]
    ranks = rank_agreement(trials.assign(study=study))
    if len(ranks):
        text = "; ".join(
            f"{r.region}: Spearman {r.spearman:.2f} over {r.trials} trials, test MSE of the val pick "
            f"{r.val_pick_test:.3g} vs best {r.best_test:.3g}"
            for r in ranks.itertuples()
        )
        out.append(
            SweepClaim(
                "sel",
                "selection noise: does the val pick win on test? (the paper selected on 9 test frames)",
                "(not measured)",
                where,
                text,
                "measured",
                "Spearman rank correlation of "
                "the trials' val and test MSE per region; near 0 means a pick on val is a lottery on "
                "test.",
                ranks.to_dict("list"),
            )
        )
    return out


def _doc(rule) -> str:
    return " ".join((rule.__doc__ or "").split())


def sweep_claims(sources: Sequence[str]) -> list[SweepClaim]:
    """Every claim the given sweeps can speak to; an error for a sweep that holds nothing the report reads.
    Claims that pool studies (P11: a sigmoid and a tanh search; P2, P9: an RBFN and an ANN preprocessing study)
    come after every sweep has been read and checked."""
    out: list[SweepClaim] = []
    searches: list[tuple[str, str, pd.DataFrame]] = []
    prep: dict[str, tuple[str, dict[str, pd.Series]]] = {}  # model -> (where, variant -> trial)
    for source in sources:
        tables: SweepTables = load_sweep(source)
        found, read = [], False
        for study, trials in tables.trials.groupby("study", sort=False):
            kernels, search = kernel_trials(trials), ann_region_trials(trials)
            if _col(kernels, "model.kernel").nunique() > 1:
                found += kernel_claims(str(source), str(study), kernels)
            elif is_preprocessing_study(trials):
                model, where, picks, claims = preprocessing_claims(str(source), str(study), trials, tables.curves)
                found += claims
                prep[model] = (where, picks)
                read = True
            elif len(search) and _col(search, "model.epochs").nunique() > 1:
                found += epoch_claims(str(source), str(study), search)
            elif len(search) and _col(search, "region").nunique() > 1:
                found += search_claims(str(source), str(study), search)
                searches.append((str(source), str(study), search))
        if not found and not read:
            raise RetargetError(
                str(source),
                "holds no study the paper report reads: an RBFN kernel study (complete "
                "trials over model.kernel, like +sweeps=rbf_kernels), an ANN search (complete "
                "trials over region, like +sweeps=ann_search), a preprocessing study (over "
                "preprocess.whiten and the scale, like +sweeps=preprocessing_rbfn) or an epoch "
                "study (over model.epochs, like +sweeps=ann_epochs)",
            )
        out += found
    out += activation_claims(searches)
    if {"rbfn", "ann"} <= set(prep):
        out += pooled_preprocessing_claims(prep["rbfn"], prep["ann"])
    return out


# ============================================================================================== preprocessing
# (regions, whiten, scale) of the variants the claims compare, as the trials' config/ columns spell them
PREP_VARIANTS = {
    "paper": ("true", "true", "[0,1]"),  # regions, whitened, scaled to [0, 1]: the paper's preprocessing
    "face": ("false", "true", "[0,1]"),  # the whole face as one region
    "raw": ("true", "false", "none"),  # neither whitened nor scaled (P7, P8)
    "whiten only": ("true", "true", "none"),  # whitened, not scaled (P9)
}


def _prep_key(trials: pd.DataFrame) -> pd.Series:
    parts = [
        _col(trials, k).astype(str).str.lower().str.replace(" ", "")
        for k in ("preprocess.regions", "preprocess.whiten", "preprocess.scale")
    ]
    return parts[0] + "|" + parts[1] + "|" + parts[2]


def is_preprocessing_study(trials: pd.DataFrame) -> bool:
    """Complete trials of one model that differ in whitening or scaling (and not in kernel or epochs)."""
    done = trials[trials["state"] == "COMPLETE"]
    varies = any(_col(done, k).astype(str).nunique() > 1 for k in ("preprocess.whiten", "preprocess.scale"))
    return bool(len(done)) and varies and _col(done, "model.name").nunique() == 1


def check_preprocessing_study(source: str, study: str, trials: pd.DataFrame) -> tuple[str, dict[str, pd.Series]]:
    """(model, variant -> its trial at PCA 0.85: the one with the lowest val MSE when several), after checking
    the study holds every variant of PREP_VARIANTS."""
    done = trials[trials["state"] == "COMPLETE"]
    model = str(_col(done, "model.name").iloc[0])
    variance = pd.to_numeric(_col(done, "preprocess.pca_variance"), errors="coerce")
    at = done[np.isclose(variance, PAPER_VARIANCE)]
    if not len(at):
        found = ", ".join(f"{v:g}" for v in sorted(variance.dropna().unique()))
        raise RetargetError(source, f"study {study}: no trial at PCA variance {PAPER_VARIANCE} (has {found})")
    keys = _prep_key(at)
    picks, missing = {}, []
    for name, (regions, whiten, scale) in PREP_VARIANTS.items():
        mine = at[keys == f"{regions}|{whiten}|{scale}"]
        if not len(mine):
            missing.append(f"regions={regions} whiten={whiten} scale={scale}")
            continue
        criterion = "mse/val/overall" if "mse/val/overall" in mine else "value"
        picks[name] = mine.loc[mine[criterion].idxmin()]
    if missing:
        raise RetargetError(
            source, f"study {study}: the preprocessing claims need {few(missing)} at PCA {PAPER_VARIANCE}"
        )
    return model, picks


def _regions_of(row: pd.Series) -> list[str]:
    return [r for r in REGIONS if pd.notna(row.get(f"mse/test/{r}"))]


def _test_curve(curves: pd.DataFrame, row: pd.Series, region: str) -> np.ndarray:
    mine = curves[
        (curves["study"] == row["study"])
        & (curves["trial"] == row["number"])
        & (curves["region"] == region)
        & (curves["split"] == "test")
    ]
    return mine.sort_values("epoch")["mse"].to_numpy(dtype=float)


def preprocessing_claims(source: str, study: str, trials: pd.DataFrame, curves: pd.DataFrame):
    """(model, where, variant -> trial, claims): P7 for an RBFN study, P8 for an ANN one (from the test
    curves: the trials' final MSE says nothing of the curve staying above 0.1)."""
    model, picks = check_preprocessing_study(source, study, trials)
    where = f"`{source}` (study {study}, PCA {PAPER_VARIANCE}, one run per variant)"
    paper, raw = picks["paper"], picks["raw"]
    regions = _regions_of(paper)
    if model == "rbfn":
        with_ws = {r: float(paper[f"mse/test/{r}"]) for r in regions}
        without = {r: float(raw[f"mse/test/{r}"]) for r in regions}
        shown = (
            f"test MSE with whitening and [0,1] {' / '.join(_interval(paper, r) for r in regions)}; without "
            f"{' / '.join(_interval(raw, r) for r in regions)}"
        )
        claim = SweepClaim(
            "P7",
            "RBFN almost the same without whitening and scaling, the eyes worse",
            "0.072 / 1.75 / 0.022 (from 0.076 / 0.043 / 0.018)",
            where,
            shown,
            R.rule_p7_rbfn_raw(with_ws, without),
            _doc(R.rule_p7_rbfn_raw),
            {"with": with_ws, "without": without},
        )
        return model, where, picks, [claim]
    tests = {name: {r: _test_curve(curves, row, r) for r in regions} for name, row in (("paper", paper), ("raw", raw))}
    short = [f"{name} {r}" for name, per in tests.items() for r, c in per.items() if not len(c)]
    if short:
        raise RetargetError(
            source,
            f"study {study}: P8 reads the trials' test curves; none for {few(short)} "
            "(curves.parquet in their job folders)",
        )
    median = {r: float(np.median(tests["raw"][r])) for r in regions}
    raw_min = {r: float(tests["raw"][r].min()) for r in regions}
    with_min = {r: float(tests["paper"][r].min()) for r in regions}
    shown = (
        f"without whitening and scaling: median over epochs {' / '.join(f'{median[r]:.3g}' for r in regions)}, "
        f"min {' / '.join(f'{raw_min[r]:.3g}' for r in regions)}; with: min "
        f"{' / '.join(f'{with_min[r]:.3g}' for r in regions)} (one run each, over its "
        f"{len(tests['raw'][regions[0]])} epochs; points of a curve, no interval over frames)"
    )
    claim = SweepClaim(
        "P8",
        "ANN test MSE without whitening and scaling increases and stays above 0.1",
        "> 0.1 in all three regions",
        where,
        shown,
        R.rule_p8_ann_raw(median, raw_min, with_min),
        _doc(R.rule_p8_ann_raw),
        {"median": median, "raw_min": raw_min, "with_min": with_min},
    )
    return model, where, picks, [claim]


def _overall(row: pd.Series) -> str:
    return _interval(row, "overall")


def pooled_preprocessing_claims(rbfn: tuple[str, dict], ann: tuple[str, dict]) -> list[SweepClaim]:
    """P2 and P9 from an RBFN and an ANN preprocessing study: each trial's overall test MSE (for the ANN at its
    last epoch: a trial stores no per-region minimum of its overall curve)."""
    (rw, r), (aw, a) = rbfn, ann
    where = f"{rw} and {aw}"
    num = {k: {m: float(v[k]["mse/test/overall"]) for m, v in (("rbfn", r), ("ann", a))} for k in PREP_VARIANTS}
    p2 = (num["paper"]["rbfn"], num["face"]["rbfn"], num["paper"]["ann"], num["face"]["ann"])
    p9 = (num["paper"]["rbfn"], num["whiten only"]["rbfn"], num["paper"]["ann"], num["whiten only"]["ann"])
    shown2 = (
        f"overall test MSE, regions vs face: RBFN {_overall(r['paper'])} vs {_overall(r['face'])}; ANN "
        f"{_overall(a['paper'])} vs {_overall(a['face'])}"
    )
    shown9 = (
        f"overall test MSE, [0,1] vs whitening only: RBFN {_overall(r['paper'])} vs "
        f"{_overall(r['whiten only'])}; ANN (last epoch, not the curve's minimum) {_overall(a['paper'])} vs "
        f"{_overall(a['whiten only'])}"
    )
    return [
        SweepClaim("P2", "regions beat the whole face", "'poor compared to using regions' (no number)", where,
                   shown2, R.rule_p2_regions_better(*p2), _doc(R.rule_p2_regions_better), {"args": p2}),
        SweepClaim("P9", "whitening without scaling: RBFN unaffected, ANN still poor", "no number", where, shown9,
                   R.rule_p9_whiten_no_scale(*p9), _doc(R.rule_p9_whiten_no_scale), {"args": p9}),
    ]  # fmt: skip


# ============================================================================================== epochs, activation
def _best(trials: pd.DataFrame, region: str) -> pd.Series:
    """The trial of `region` with the lowest val MSE (the sweeps' objective), else the lowest objective value."""
    mine = trials[_col(trials, "region") == region]
    column = f"mse/val/{region}"
    criterion = column if column in mine and mine[column].notna().any() else "value"
    return mine.loc[mine[criterion].idxmin()]


def epoch_claims(source: str, study: str, trials: pd.DataFrame) -> list[SweepClaim]:
    """P6 from the test MSE against the epochs trained (one run per epoch count and region: with the same
    initial weights, the run of N epochs is the first N epochs of the longest one); P14 at 1500 epochs."""
    epochs = pd.to_numeric(_col(trials, "model.epochs"), errors="coerce")
    trials = trials.assign(epochs=epochs)
    regions = [r for r in REGIONS if (_col(trials, "region") == r).any()]
    low, min_mse, end_mse, lines = {}, {}, {}, []
    for r in regions:
        rows = trials[_col(trials, "region") == r]
        rows = rows.loc[rows.groupby("epochs")[f"mse/test/{r}"].idxmin()].sort_values("epochs")  # one per count
        if len(rows) < 2:
            raise RetargetError(source, f"study {study}: region {r} has one epoch count; P6 needs several")
        lowest, last = rows.loc[rows[f"mse/test/{r}"].idxmin()], rows.iloc[-1]
        low[r], column = int(lowest["epochs"]), f"mse/test/{r}"
        min_mse[r], end_mse[r] = float(lowest[column]), float(last[column])
        lines.append(f"{r}: lowest {_interval(lowest, r)} at {low[r]}, {_interval(last, r)} at {int(last['epochs'])}")
    where = f"`{source}` (study {study}, epochs {', '.join(str(int(e)) for e in sorted(epochs.dropna().unique()))})"
    out = [
        SweepClaim(
            "P6",
            "ANN test MSE starts rising at ~1000-1500 epochs in every region",
            "minimum at ~1000-1500, rising to 5000",
            where,
            "test MSE against epochs trained: " + "; ".join(lines),
            R.rule_p6_rises(low, min_mse, end_mse),
            _doc(R.rule_p6_rises),
            {"min_epoch": low, "min_mse": min_mse, "end_mse": end_mse},
        )
    ]
    at = trials[np.isclose(trials["epochs"], 1500)]
    if all((_col(at, "region") == r).any() for r in regions):
        rows = {r: _best(at, r) for r in regions}
        values = {r: float(rows[r][f"mse/test/{r}"]) for r in regions}
        shown = "test MSE at 1500 epochs: " + " / ".join(_interval(rows[r], r) for r in regions)
        out.append(
            SweepClaim(
                "P14",
                "final ANN test MSE at 1500 epochs",
                "about 0.04 / 0.03 / 0.01",
                where,
                shown,
                R.rule_p14_ann_scale(values),
                _doc(R.rule_p14_ann_scale),
                {"at_1500": values},
            )
        )
    return out


def activation_claims(searches: list[tuple[str, str, pd.DataFrame]]) -> list[SweepClaim]:
    """P11 from ANN searches given together, one with sigmoid on [0,1] and one with tanh on [-1,1] (the paper's
    pairing, figure 9): per region the test MSE of each one's val pick."""
    if len(searches) < 2:
        return []
    pooled = pd.concat([t for _, _, t in searches], ignore_index=True)
    scale = _col(pooled, "preprocess.scale").astype(str).str.replace(" ", "")
    pairs = _col(pooled, "model.activation").astype(str) + " " + scale
    sig, tanh = pooled[pairs == "sigmoid [0,1]"], pooled[pairs == "tanh [-1,1]"]
    if not len(sig) or not len(tanh):
        return []
    regions = [r for r in REGIONS if (_col(sig, "region") == r).any() and (_col(tanh, "region") == r).any()]
    rows = {name: {r: _best(t, r) for r in regions} for name, t in (("sigmoid", sig), ("tanh", tanh))}
    values = {name: {r: float(rows[name][r][f"mse/test/{r}"]) for r in regions} for name in rows}
    other = sorted(
        {
            c.removeprefix("config/")
            for c in pooled.columns
            if c.startswith("config/")
            and c not in ("config/model.activation", "config/preprocess.scale", "config/region", "config/model.hidden")
            and pooled[c].astype(str).nunique() > 1
        }
    )
    where = ", ".join(f"`{s}` (study {st})" for s, st, _ in searches)
    each = {name: " / ".join(_interval(rows[name][r], r) for r in regions) for name in rows}
    shown = f"test MSE of the val pick per region: sigmoid [0,1] {each['sigmoid']}; tanh [-1,1] {each['tanh']}" + (
        f"; the pooled trials also differ in {', '.join(other)}" if other else ""
    )
    return [
        SweepClaim(
            "P11",
            "sigmoid lower test MSE than tanh",
            "sigmoid [0,1] < tanh [-1,1]",
            where,
            shown,
            R.rule_p11_sigmoid_beats_tanh(values["sigmoid"], values["tanh"]),
            _doc(R.rule_p11_sigmoid_beats_tanh),
            values,
        )
    ]
