"""`retarget-lab-report --paper SWEEP_DIR...`: the claims a user's finished sweeps speak to (a real RBFN kernel
study and a real ANN search, both tiny), with the same rules as the seeded rows; a sweep that lacks what a claim
needs is a one-line error before any experiment runs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers import run_cli

from retarget_lab.errors import RetargetError
from retarget_lab.reproduction import rules as R
from retarget_lab.reproduction.sweeps import check_preprocessing_study, sweep_claims

PREP = [
    "preprocess.regions=choice(true, false)",
    "preprocess.whiten=choice(true, false)",
    "+sweeps/scale@preprocess=choice(unit, none)",
]
NETWORKS = ", ".join(
    f"{{region: {r}, hidden: {h}}}" for r in ("upper", "eyes", "lower") for h in ("[5]", "[10]", "[10,5]")
)


RUNS = {  # name: the sweep's overrides
    "kernels": ["+sweeps=rbf_kernels", "preprocess.pca_variance=choice(0.85)", "hydra.sweeper.n_trials=14",
                "model.shape_step=0.2"],
    "missing": ["+sweeps=rbf_kernels", "preprocess.pca_variance=choice(0.85)", "hydra.sweeper.n_trials=4",
                "model.kernel=choice(multiquadric, linear)", "model.shape_step=0.2"],
    "search": ["+sweeps=ann_search", "preprocess.pca_variance=choice(0.85)", f"network=choice({NETWORKS})",
               "hydra.sweeper.n_trials=9", "hydra.sweeper.n_jobs=9", "model.epochs=30", "trial.report_every=10"],
    "tanh": ["+sweeps=ann_search_tanh", "preprocess.pca_variance=choice(0.85)", f"network=choice({NETWORKS})",
             "hydra.sweeper.n_trials=9", "hydra.sweeper.n_jobs=9", "model.epochs=30", "trial.report_every=10"],
    # the four variants the preprocessing claims compare (and 4 more): 8 of the 48 jobs
    "prep_rbfn": ["+sweeps=preprocessing_rbfn", "preprocess.pca_variance=choice(0.85)", *PREP,
                  "hydra.sweeper.n_trials=8", "model.shape_search=false"],
    "prep_ann": ["+sweeps=preprocessing_ann", "preprocess.pca_variance=choice(0.85)", *PREP,
                 "hydra.sweeper.n_trials=8", "hydra.sweeper.n_jobs=8", "model.epochs=30",
                 "trial.report_every=10"],
    "epochs": ["+sweeps=ann_epochs", "model.epochs=choice(500, 1500)", "hydra.sweeper.n_trials=6",
               "hydra.sweeper.n_jobs=6", "trial.report_every=100"],
}  # fmt: skip


pytestmark = pytest.mark.slow  # every test reads the five real sweeps of the fixture below


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("paper_sweeps")
    out = {}
    for name, args in RUNS.items():
        out[name] = root / name
        done = run_cli("retarget-lab", *args, f"hydra.sweep.dir={out[name]}", cwd=root)
        assert done.returncode == 0, done.stderr[-2000:]
        out[f"{name}.console"] = done.stdout + done.stderr
    return out


def test_claims_from_a_kernel_study_and_an_ann_search(sweeps) -> None:
    claims = {c.id: c for c in sweep_claims([str(sweeps["kernels"]), str(sweeps["search"])])}
    assert set(claims) == {"P12", "P12v", "P13", "P17", "sel"}
    p12 = claims["P12"]
    assert set(p12.values["mean_test"]) == {
        "multiquadric",
        "inverse",
        "gaussian",
        "linear",
        "cubic",
        "quintic",
        "thin_plate",
    }
    assert p12.verdict == R.rule_p12_good_kernels(p12.values["mean_test"])
    p13 = claims["P13"]
    assert p13.verdict == R.rule_p13_mq_like_linear(p13.values["multiquadric"], p13.values["linear"])
    assert "over frames]" in p13.shown  # the bootstrap interval of each MSE over the 9 test frames
    assert claims["P17"].values["per_region"] == {"upper": 3, "eyes": 3, "lower": 3}
    assert claims["P17"].verdict == R.NOT  # 3 networks per region is not ~30
    assert "Spearman" in claims["sel"].shown and set(claims["sel"].values["region"]) == {"upper", "eyes", "lower"}


def test_a_sweep_without_what_the_claims_need_is_an_error(sweeps, tmp_path) -> None:
    with pytest.raises(RetargetError, match="missing inverse, gaussian, cubic"):
        sweep_claims([str(sweeps["missing"])])
    # the CLI: one line, exit 2, before any experiment runs (nothing is written)
    out = tmp_path / "report"
    done = run_cli("retarget-lab-report", "--paper", str(sweeps["missing"]), "--out", str(out), "--quick")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip().startswith(f"error: {sweeps['missing']}: study rbf_kernels: the kernel claims need")
    assert not (out / "report.md").exists()
    done = run_cli("retarget-lab-report", "--paper", str(tmp_path / "nowhere"), "--out", str(out))
    assert done.returncode == 2 and "no such sweep directory" in done.stderr


def test_the_report_section_of_the_sweeps(sweeps) -> None:
    from retarget_lab.reproduction.render import _sweep_section

    claims = sweep_claims([str(sweeps["kernels"])])
    text = "\n".join(_sweep_section(claims))
    assert "## From the sweeps given" in text
    for c in claims:
        assert f"| {c.id} | {c.claim} |" in text and f"**{c.verdict}**" in text


def test_claims_from_preprocessing_epoch_and_activation_sweeps(sweeps) -> None:
    names = ("prep_rbfn", "prep_ann", "epochs", "search", "tanh")
    claims = {c.id: c for c in sweep_claims([str(sweeps[n]) for n in names])}
    assert {"P7", "P8", "P2", "P9", "P6", "P14", "P11"} <= set(claims)
    p7 = claims["P7"]
    assert p7.verdict == R.rule_p7_rbfn_raw(p7.values["with"], p7.values["without"])
    assert p7.shown.count("over frames]") == 6  # each MSE of the one run carries its interval over the frames
    p8 = claims["P8"].values
    assert claims["P8"].verdict == R.rule_p8_ann_raw(p8["median"], p8["raw_min"], p8["with_min"])
    assert "over its 30 epochs" in claims["P8"].shown
    assert claims["P2"].verdict == R.rule_p2_regions_better(*claims["P2"].values["args"])
    rbfn_with, rbfn_whiten, ann_with, ann_whiten = claims["P9"].values["args"]
    assert rbfn_with == claims["P2"].values["args"][0] and ann_with == claims["P2"].values["args"][2]
    assert claims["P9"].verdict == R.rule_p9_whiten_no_scale(rbfn_with, rbfn_whiten, ann_with, ann_whiten)
    p6 = claims["P6"].values
    assert set(p6["min_epoch"].values()) <= {500, 1500}
    assert claims["P6"].verdict == R.rule_p6_rises(p6["min_epoch"], p6["min_mse"], p6["end_mse"])
    assert claims["P14"].verdict == R.rule_p14_ann_scale(claims["P14"].values["at_1500"])
    assert set(claims["P14"].values["at_1500"]) == {"upper", "eyes", "lower"}
    p11 = claims["P11"]
    assert p11.verdict == R.rule_p11_sigmoid_beats_tanh(p11.values["sigmoid"], p11.values["tanh"])
    assert "study ann_search_tanh" in p11.sweep and "over frames]" in p11.shown
    # one search alone says nothing of sigmoid versus tanh; one preprocessing model alone nothing of P2 / P9
    alone = {c.id for c in sweep_claims([str(sweeps["search"]), str(sweeps["prep_rbfn"])])}
    assert not {"P11", "P2", "P9", "P8"} & alone and "P7" in alone


def test_a_preprocessing_study_without_a_variant_is_an_error(sweeps) -> None:
    from retarget_lab.reports.tables import load_sweep

    trials = load_sweep(sweeps["prep_rbfn"]).trials
    whitened = trials[trials["config/preprocess.whiten"].astype(str).str.lower() == "true"]
    with pytest.raises(RetargetError, match="need regions=true whiten=false scale=none at PCA 0.85"):
        check_preprocessing_study("sweep", "preprocessing_rbfn", whitened)


def test_a_sweep_keeps_its_runs_warnings_off_the_console(sweeps) -> None:
    """The RBFN's shape parameter lands on its grid's edge in some jobs of the kernel study: each such job's log
    and metrics.json hold the warning, the console only the count on its last line."""
    logs = "".join(p.read_text() for p in sweeps["kernels"].glob("*/app.log"))
    assert "edge of its grid" in logs
    warned = [json.loads(p.read_text())["warnings"] for p in sweeps["kernels"].glob("*/metrics.json")]
    console = sweeps["kernels.console"]
    counted = [part for part in console.splitlines()[-1].split(" | ") if " with warnings (" in part]
    assert len(counted) == 1 and counted[0].endswith("with warnings (their metrics.json, job logs)")
    assert sum(bool(w) for w in warned) == int(counted[0].split()[0])
    assert "edge of its grid" not in console


def test_sweep_figures_carry_the_bootstrap_intervals(sweeps, tmp_path) -> None:
    """The kernel figure's error bars are each picked trial's interval over the test frames, on its own bar."""
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    from retarget_lab.reports import figures as F
    from retarget_lab.reports.tables import load_sweep

    tables = load_sweep(sweeps["kernels"])
    table = F.kernel_table(tables.trials)
    lo, hi = F.kernel_intervals(tables.trials, table)
    assert lo.notna().all().all() and (lo <= table).all().all() and (table <= hi).all().all()
    ax = Figure().subplots()
    F._bars(ax, table)
    F._bar_intervals(ax, table, lo, hi)
    bars = [(p.get_x() + p.get_width() / 2, p.get_height()) for p in ax.patches]
    segments = [s for c in ax.collections if isinstance(c, LineCollection) for s in c.get_segments()]
    assert len(segments) == len(bars) == table.size
    for (x, height), seg in zip(bars, segments):  # bars and bars' intervals drawn column by column, in order
        assert seg[0][0] == pytest.approx(x) and seg[0][1] <= height <= seg[1][1]
    assert {(round(s[0][1], 12), round(s[1][1], 12)) for s in segments} == {
        (round(lo.loc[k, c], 12), round(hi.loc[k, c], 12)) for c in table.columns for k in table.index
    }
    paths = F.write_figures(tables, tmp_path)
    assert tmp_path / "kernels.png" in paths
