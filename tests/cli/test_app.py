"""The `retarget-lab` command end to end, as a newcomer runs it."""

import json

import pytest
from helpers import run_cli


def _metrics(run_dir):
    return json.loads((run_dir / "metrics.json").read_text())


def _run(tmp_path, *overrides):
    proc = run_cli("retarget-lab", f"hydra.run.dir={tmp_path}", *overrides)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc, _metrics(tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("model", ["rbfn", "ann"])
def test_default_run_beats_mean_baseline_in_every_region(tmp_path, model):
    proc, m = _run(tmp_path, f"model={model}")
    for region in ["upper", "eyes", "lower", "overall"]:
        assert m["mse"]["test"][region] < m["baseline_mse"]["test"][region], (region, m["mse"]["test"])
    assert set(m["pca_components"]) == {"upper", "eyes", "lower"}
    for name in ["metrics.json", "predictions.csv", "config.json"]:
        assert (tmp_path / name).is_file()
    if model == "ann":
        import pandas as pd

        curves = pd.read_parquet(tmp_path / "curves.parquet")
        assert set(curves.columns) == {"epoch", "region", "split", "mse"}
        assert set(curves["split"]) == {"train", "val", "test"}
        assert curves["epoch"].max() == 1500
    else:
        assert all(v["selected_on"] == "val" and not v["optimistic"] for v in m["shape"].values())
    assert "objective (val MSE)" in proc.stdout + proc.stderr
    # every val / test MSE printed with its 95 % bootstrap interval, which holds the MSE, naming what it resampled:
    # the embedded session's labelled frames are few and far apart in six takes, so they count as independent
    for split in ("val", "test"):
        line = next(x for x in (proc.stdout + proc.stderr).splitlines() if x.startswith(f"{split} MSE 95 % CI"))
        assert f"(bootstrap over {m['n_frames'][split]} independent frames of 6 takes)" in line
        assert len(m["frame_keys"][split]["take"]) == len(m["frame_keys"][split]["frame"]) == m["n_frames"][split]
        for region in ["upper", "eyes", "lower", "overall"]:
            lo, hi = map(float, line.split(f"{region} [", 1)[1].split("]", 1)[0].split(", "))
            assert lo <= m["mse"][split][region] <= hi and lo < hi, (split, region, line)


@pytest.mark.slow
def test_same_seed_gives_identical_metrics(tmp_path):
    a = _run(tmp_path / "a", "model=ann", "model.epochs=200")[1]
    b = _run(tmp_path / "b", "model=ann", "model.epochs=200")[1]
    a.pop("fit_seconds"), b.pop("fit_seconds")
    assert a == b


@pytest.mark.slow
def test_paper_selection_on_test_is_marked_optimistic(tmp_path):
    m = _run(tmp_path, "model.select_on=test")[1]
    assert all(v["optimistic"] for v in m["shape"].values())


@pytest.mark.parametrize(
    "overrides, where",
    [
        # two option checks in the fast tier (about 1.2 s of CPU each, the app's start); the rest with the slow
        # tests (the corpus, tests/bad_inputs/cases.yaml, checks the other options' messages too)
        (["model.kernel=foo"], "model.kernel"),
        (["model=ann", "model.epochs=-3"], "model.epochs"),
        *(
            pytest.param(overrides, where, marks=pytest.mark.slow)
            for overrides, where in [
                (["preprocess.pca_variance=1.5"], "preprocess.pca_variance"),
                (["preprocess.pca_variance=0"], "preprocess.pca_variance"),
                (["preprocess.pca_components=100"], "preprocess.pca_components"),
                (["model=ann", "model.learning_rate=0"], "model.learning_rate"),
                (["model=ann", "model.activation=relu6"], "model.activation"),
                (["preprocess.scale=[1,0]"], "preprocess.scale"),
                (["data._target_=broken_sessions.nan_in_every_training_frame"], "data: no 'train' frame left"),
                (["data._target_=broken_sessions.region_without_markers"], "region 'chin_only'"),
                (["data._target_=broken_sessions.empty_marker_set"], "marker set is empty"),
                (["data.noise_mm=-1"], "data.noise_mm"),
            ]
        ),
    ],
)
def test_bad_input_is_one_line_exit_2(tmp_path, overrides, where):
    proc = run_cli("retarget-lab", f"hydra.run.dir={tmp_path}", *overrides)
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert where in lines[0]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "metrics.json").exists()
