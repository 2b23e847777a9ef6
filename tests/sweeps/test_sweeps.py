"""The sweep files in sweeps/, shortened, through the real `retarget-lab -m` with SQLite, then the report."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest
import yaml
from helpers import ROOT, run_cli
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from PIL import Image

from retarget_lab.cli.app import CONF_DIR
from retarget_lab.experiments.search import ann_search_grid, paper_ann_search
from retarget_lab.models.topology import shrink_topologies
from retarget_lab.reports.tables import storage_url
from retarget_lab.sweep.trial import open_storage

SWEEPS = ROOT / "sweeps"
SWEEP_FILES = sorted(p.stem for p in SWEEPS.glob("*.yaml"))
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def sweep(tmp_path: Path, name: str, *overrides: str, sub: str | None = None) -> Path:
    """Run sweeps/<name>.yaml with `overrides` into tmp_path/<sub or name>; returns the sweep dir."""
    out = tmp_path / (sub or name)
    result = run_cli("retarget-lab", "-m", f"+sweeps={name}", f"hydra.sweep.dir={out}", *overrides)
    assert result.returncode == 0, result.stderr[-3000:]
    assert (out / "optuna.db").is_file() or (out / "optuna.journal").is_file()  # ann_search: a journal file
    return out


def report(*sources: Path, out: Path) -> dict[str, pd.DataFrame]:
    """Run the report CLI; returns its tables (read back from Parquet, and checked against the CSVs)."""
    result = run_cli("python", "-m", "retarget_lab.cli.report", *map(str, sources), "--out", str(out))
    assert result.returncode == 0, result.stderr[-3000:]
    tables = {}
    for name in ("trials", "curves", "shape_search"):
        frame = pd.read_parquet(out / f"{name}.parquet")
        if name == "curves":  # Parquet only, unless --curves-csv
            assert not (out / "curves.csv").exists()
        else:
            assert len(pd.read_csv(out / f"{name}.csv")) == len(frame)
        tables[name] = frame
    summary = (out / "summary.md").read_text()
    for link in re.findall(r"\]\((figures/[^)]+\.png)\)", summary):
        assert_png(out / link)
    tables["figures"] = sorted(p.name for p in (out / "figures").glob("*.png"))  # type: ignore[assignment]
    assert len(re.findall(r"\]\(figures/", summary)) == len(tables["figures"])
    return tables


def assert_png(path: Path) -> None:
    assert path.read_bytes()[:8] == PNG_SIGNATURE, path
    with Image.open(path) as image:
        pixels = np.asarray(image.convert("L"), dtype=float)
    assert pixels.shape[0] > 100 and pixels.shape[1] > 100
    assert pixels.std() > 5, f"{path} looks blank"


def study(sweep_dir: Path, name: str) -> optuna.Study:
    return optuna.load_study(study_name=name, storage=open_storage(storage_url(sweep_dir)))


# ---- the files themselves (composition only: fast)


def _compose(*overrides: str, hydra: bool = False):
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides), return_hydra_config=hydra)


@pytest.fixture(autouse=True)
def _sweeps_on_search_path(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RETARGET_LAB_ROOT", str(ROOT))  # conf/config.yaml's searchpath, whatever the cwd


@pytest.mark.parametrize("name", [n for n in SWEEP_FILES if n != "paper_final"])
def test_sweep_file_selects_our_sweeper_with_a_fixed_dir_and_study(name: str) -> None:
    assert (SWEEPS / f"{name}.yaml").read_text().startswith("# @package _global_")
    cfg = _compose(f"+sweeps={name}", "region=upper", hydra=True)
    assert cfg.hydra.sweeper._target_.endswith("RetargetOptunaSweeper")
    assert cfg.hydra.sweep.dir == f"multirun/{name}" + ("_upper" if name == "ann_tpe" else "")
    assert cfg.hydra.sweeper.study_name == name + ("_upper" if name == "ann_tpe" else "")
    assert cfg.hydra.sweeper.params
    assert str(cfg.hydra.mode) == "RunMode.MULTIRUN"  # a sweep even when -m is forgotten


def test_topology_choices_are_the_shrink_list() -> None:
    expected = [list(t) for t in shrink_topologies((25, 25))]
    text = yaml.safe_load((SWEEPS / "ann_tpe.yaml").read_text())["hydra"]["sweeper"]["params"]["model.hidden"]
    assert yaml.safe_load(text.removeprefix("choice(").removesuffix(")").join("[]")) == expected


def test_ann_search_sweep_trains_the_library_search(embedded_session) -> None:
    """sweeps/ann_search.yaml's (region, topology) pairs, built at sweep start from its session (${ann_grid:},
    tests/sweeps/test_sweep_grids.py), are exactly paper_ann_search's networks (each region from its own Huang
    topology shrunk in steps of 5), 86 x 4 variances = 344 jobs on the embedded session."""
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(config_name="config", overrides=["+sweeps=ann_search"], return_hydra_config=True)
    sweeper = OmegaConf.to_container(cfg.hydra.sweeper, resolve=True)  # as Hydra resolves it for the sweeper
    listed = [{"region": v["region"], "hidden": list(v["hidden"])} for v in sweeper["params"]["network"]]
    assert listed == ann_search_grid(embedded_session)
    library = paper_ann_search(embedded_session, epochs=1).networks
    for variance, nets in library.groupby("pca_variance"):
        pairs = [{"region": r, "hidden": [int(h) for h in hid.split("-")]} for r, hid in zip(nets.region, nets.hidden)]
        assert pairs == listed, variance
    assert sweeper["params"]["preprocess.pca_variance"] == "range(0.80, 1.0, 0.05)"
    assert sweeper["n_trials"] == sweeper["n_jobs"] == 4 * len(listed) == len(library) == 344
    # Each job's region and hidden layers follow its pair.
    cfg = _compose("+sweeps=ann_search", "network={region: eyes, hidden: [25, 20]}")
    assert cfg.region == "eyes" and list(cfg.model.hidden) == [25, 20]
    assert (cfg.model.trainer, cfg.model.init) == ("online", "pybrain")


def test_paper_final_is_section_5_4() -> None:
    for model in ("rbfn", "ann"):
        cfg = _compose("+sweeps=paper_final", f"model={model}")
        p = cfg.preprocess
        assert (p.regions, p.standardise, p.pca_variance, p.whiten, list(p.scale)) == (True, True, 0.85, True, [0, 1])
    rbfn, ann = _compose("+sweeps=paper_final").model, _compose("+sweeps=paper_final", "model=ann").model
    assert rbfn.name == "rbfn" and rbfn.kernel == "multiquadric"
    assert ann.hidden is None and ann.activation == "sigmoid" and ann.epochs == 1500 and ann.learning_rate == 0.01
    assert {k: list(v) for k, v in ann.region_hidden.items()} == {"upper": [10, 10], "eyes": [15, 10], "lower": [25]}


@pytest.mark.slow
def test_paper_final_plain_run_from_another_directory(tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = run_cli(
        "retarget-lab", "+sweeps=paper_final", "model=ann", "model.epochs=20", f"hydra.run.dir={out}",
        cwd=tmp_path, env={"RETARGET_LAB_ROOT": str(ROOT)},
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    assert "hidden layers: upper [10, 10], eyes [15, 10], lower [25]" in result.stdout + result.stderr
    assert len(pd.read_parquet(out / "curves.parquet")) == 3 * 3 * 20


# ---- shortened sweeps through the real entry point, then the report


@pytest.mark.slow
def test_preprocessing_rbfn(tmp_path: Path) -> None:
    # 2 of the 6 whitening x scaling points at 85 % with regions: distinct points, so the combination varies
    out = sweep(
        tmp_path,
        "preprocessing_rbfn",
        "preprocess.regions=true",
        "preprocess.pca_variance=0.85",
        "model.shape_width=0.3",
        "hydra.sweeper.n_trials=2",
    )
    tables = report(out, out=tmp_path / "report")
    trials = tables["trials"]
    assert len(trials) == 2 and set(trials["state"]) == {"COMPLETE"}
    assert {"preprocess.whiten", "+sweeps/scale@preprocess", "mse/test/upper", "duration_s", "job_dir"} <= set(
        trials.columns
    )
    scales = dict(unit="[0,1]", symmetric="[-1,1]", none="none")
    assert list(trials["config/preprocess.scale"]) == [scales[s] for s in trials["+sweeps/scale@preprocess"]]
    shapes = tables["shape_search"]
    assert set(shapes["region"]) == {"upper", "eyes", "lower"} and set(shapes["trial"]) == set(trials["number"])
    assert {"shape_parameter.png", "whitening_scaling.png"} <= set(tables["figures"])
    assert "kernels.png" not in tables["figures"]  # one kernel: no chart of kernels


@pytest.mark.slow
def test_preprocessing_ann(tmp_path: Path) -> None:
    out = sweep(
        tmp_path,
        "preprocessing_ann",
        "preprocess.regions=true",
        "preprocess.pca_variance=0.85",
        "model.epochs=30",
        "hydra.sweeper.n_trials=2",
    )
    tables = report(out, out=tmp_path / "report")
    trials, curves = tables["trials"], tables["curves"]
    assert len(trials) == 2 and set(trials["config/model.hidden"]) == {"huang"}
    assert len(curves) == 2 * 3 * 3 * 30 and set(curves["source"]) == {"job"}
    assert curves.groupby(["trial", "region", "split"])["epoch"].max().eq(30).all()
    assert {"curves_best.png", "whitening_scaling.png"} <= set(tables["figures"])


@pytest.mark.slow
def test_rbf_kernels(tmp_path: Path) -> None:
    out = sweep(
        tmp_path,
        "rbf_kernels",
        "model.kernel=choice(multiquadric, linear)",
        "model.select_on=test",
        "preprocess.pca_variance=0.85",
        "model.shape_width=0.3",
    )
    tables = report(out, out=tmp_path / "report")
    trials, shapes = tables["trials"], tables["shape_search"]
    assert sorted(trials["model.kernel"]) == ["linear", "multiquadric"]  # the grid, capped at its 2 points
    assert set(shapes["kernel"]) == {"multiquadric"} and "test" in set(shapes["split"])  # linear: no shape
    assert {"kernels.png", "shape_parameter.png"} <= set(tables["figures"])
    summary = (tmp_path / "report" / "summary.md").read_text()
    assert "## RBF kernels" in summary and "| linear |" in summary


@pytest.mark.slow
def test_ann_search_resumes_and_tanh_compares(tmp_path: Path) -> None:
    short = ["model.epochs=20", "hydra.sweeper.sampler.seed=0"]
    out = sweep(tmp_path, "ann_search", *short, "hydra.sweeper.n_trials=3")
    first = [(t.number, t.params, t.value, t.datetime_complete) for t in study(out, "ann_search").trials]
    sweep(tmp_path, "ann_search", *short, "hydra.sweeper.n_trials=5")
    trials = study(out, "ann_search").trials
    assert len(trials) == 5 and all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    assert [(t.number, t.params, t.value, t.datetime_complete) for t in trials[:3]] == first
    assert len({tuple(sorted(t.params.items())) for t in trials}) == 5  # no grid point twice

    tanh = sweep(tmp_path, "ann_search_tanh", *short, "hydra.sweeper.n_trials=2")
    tables = report(out, tanh, out=tmp_path / "report")
    rows, curves = tables["trials"], tables["curves"]
    assert len(rows) == 7 and sorted(set(rows["study"])) == ["ann_search", "ann_search_tanh"]
    assert {"network", "preprocess.pca_variance"} <= set(rows.columns)  # the swept (region, topology) pair
    assert (rows["config/region"] == rows["network"].str.extract(r"region:'(\w+)'")[0]).all()
    assert set(rows["config/model.trainer"]) == {"online"} and set(rows["config/model.init"]) == {"pybrain"}
    tanh_rows = rows[rows["study"] == "ann_search_tanh"]
    assert set(tanh_rows["config/model.activation"]) == {"tanh"} and set(tanh_rows["config/preprocess.scale"]) == {
        "[-1,1]"
    }
    assert len(curves) == 7 * 1 * 3 * 20  # trials x their one region x splits x epochs
    assert {"curves_best.png", "activation.png"} <= set(tables["figures"])


@pytest.mark.slow
def test_ann_epochs(tmp_path: Path) -> None:
    out = sweep(tmp_path, "ann_epochs", "model.epochs=choice(10, 20)", "region=choice(upper, lower)")
    tables = report(out, out=tmp_path / "report")
    trials, curves = tables["trials"], tables["curves"]
    assert len(trials) == 4 and sorted(trials["config/model.epochs"]) == [10, 10, 20, 20]
    assert len(curves) == 3 * (10 + 10 + 20 + 20)
    assert {"epochs.png", "curves_best.png"} <= set(tables["figures"])
    assert "## Where the test error is lowest over the epochs" in (tmp_path / "report" / "summary.md").read_text()


@pytest.mark.slow
def test_ann_tpe_pruning_cuts_epochs(tmp_path: Path) -> None:
    short = [
        "region=upper",
        "model.epochs=40",
        "model.hidden=choice([10,10], [5])",
        "hydra.sweeper.n_trials=6",
        "hydra.sweeper.sampler.seed=0",
        "trial.report_every=5",
    ]
    plain = sweep(tmp_path, "ann_tpe", *short, "hydra.sweeper.pruner.type=none", sub="plain")
    pruned = sweep(
        tmp_path,
        "ann_tpe",
        *short,
        "hydra.sweeper.pruner.n_startup_trials=2",
        "hydra.sweeper.pruner.n_warmup_steps=10",
        sub="pruned",
    )
    a, b = report(plain, out=tmp_path / "r_plain"), report(pruned, out=tmp_path / "r_pruned")

    def epochs_trained(tables: dict) -> int:
        return int(tables["curves"].groupby("trial")["epoch"].max().sum())

    assert "PRUNED" in set(b["trials"]["state"]) and "PRUNED" not in set(a["trials"]["state"])
    assert list(a["trials"]["model.learning_rate"]) == list(b["trials"]["model.learning_rate"])  # same draws
    assert epochs_trained(b) < epochs_trained(a)
