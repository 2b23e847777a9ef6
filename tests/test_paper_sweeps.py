"""`retarget-lab-report --paper SWEEP_DIR...`: the claims a user's finished sweeps speak to (a real RBFN kernel
study and a real ANN search, both tiny), with the same rules as the seeded rows; a sweep that lacks what a claim
needs is a one-line error before any experiment runs."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import run_cli

from retarget_lab.errors import RetargetError
from retarget_lab.reproduction import rules as R
from retarget_lab.reproduction.sweeps import sweep_claims

NETWORKS = ", ".join(
    f"{{region: {r}, hidden: {h}}}" for r in ("upper", "eyes", "lower") for h in ("[5]", "[10]", "[10,5]")
)


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("paper_sweeps")
    runs = {
        "kernels": ["+sweeps=rbf_kernels", "preprocess.pca_variance=choice(0.85)", "hydra.sweeper.n_trials=14",
                    "model.shape_step=0.2"],
        "missing": ["+sweeps=rbf_kernels", "preprocess.pca_variance=choice(0.85)", "hydra.sweeper.n_trials=4",
                    "model.kernel=choice(multiquadric, linear)", "model.shape_step=0.2"],
        "search": ["+sweeps=ann_search", "preprocess.pca_variance=choice(0.85)", f"network=choice({NETWORKS})",
                   "hydra.sweeper.n_trials=9", "hydra.sweeper.n_jobs=9", "model.epochs=30", "trial.report_every=10"],
    }  # fmt: skip
    out = {}
    for name, args in runs.items():
        out[name] = root / name
        done = run_cli("retarget-lab", *args, f"hydra.sweep.dir={out[name]}", cwd=root)
        assert done.returncode == 0, done.stderr[-2000:]
    return out


def test_claims_from_a_kernel_study_and_an_ann_search(sweeps) -> None:
    claims = {c.id: c for c in sweep_claims([str(sweeps["kernels"]), str(sweeps["search"])])}
    assert set(claims) == {"P12", "P12v", "P13", "P17", "sel"}
    p12 = claims["P12"]
    assert set(p12.values["mean_test"]) == {"multiquadric", "inverse", "gaussian", "linear", "cubic", "quintic",
                                            "thin_plate"}  # fmt: skip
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
