"""Per-frame errors in a run's metrics (the means are the MSEs), the two warnings (shape parameter on the edge
of its grid, epoch minimum at the last epoch), and the sweep report's bootstrap intervals and val-to-test rank
correlation, on a real Optuna storage."""

from __future__ import annotations

import numpy as np
import optuna
import pandas as pd
import pytest

from retarget_lab.cli.app import trial_attrs
from retarget_lab.data.embedded import make_session
from retarget_lab.evaluation.uncertainty import bootstrap_interval
from retarget_lab.experiments.run import add_warnings, grid_edge, run_experiment
from retarget_lab.reports.summary import summary_markdown
from retarget_lab.reports.tables import load_sweep, rank_agreement


def _frame_names(predictions: pd.DataFrame) -> list[str]:
    frames = predictions[["take", "frame"]].drop_duplicates()
    return [f"{t}:{f}" for t, f in zip(frames["take"], frames["frame"], strict=True)]


@pytest.fixture(scope="module")
def rbfn_run():
    return run_experiment(make_session(seed=0), model={"name": "rbfn", "shape_step": 0.2})


@pytest.mark.slow
def test_frame_errors_average_to_the_mse(rbfn_run) -> None:
    m = rbfn_run.metrics
    assert set(m["frame_errors"]) == {"val", "test"}
    for split, table in m["frame_errors"].items():
        assert set(table) == {"upper", "eyes", "lower", "overall"}
        for region, errors in table.items():
            assert len(errors) == m["n_frames"][split]
            assert np.mean(errors) == pytest.approx(m["mse"][split][region], rel=1e-12)
    attrs = trial_attrs(m)
    assert attrs["frame_errors/test/eyes"] == m["frame_errors"]["test"]["eyes"]
    # each frame's take and frame number, beside (not inside) frame_errors, in the same order
    for split, keys in m["frame_keys"].items():
        assert len(keys["take"]) == len(keys["frame"]) == m["n_frames"][split]
        assert attrs[f"frame_keys/{split}/take"] == keys["take"]
        labels = [f"{t}:{f}" for t, f in zip(keys["take"], keys["frame"], strict=True)]
        assert labels == [n for n in rbfn_run.predictions.query("split == @split").pipe(_frame_names)]


def test_shape_on_the_grid_edge_is_warned(rbfn_run, caplog) -> None:
    m = rbfn_run.metrics
    grid = rbfn_run.selection
    for region, chosen in m["shape"].items():
        eps = grid[grid["region"] == region]["epsilon"]
        at_edge = np.isclose(chosen["epsilon"], eps.min()) or np.isclose(chosen["epsilon"], eps.max())
        assert (chosen["at_grid_edge"] is not None) == at_edge
        assert any(f"region {region}: shape parameter" in w for w in m["warnings"]) == at_edge
    selection = pd.DataFrame({"region": "upper", "epsilon": [0.1, 0.2, 0.3]})
    assert grid_edge(0.1, selection, "upper") == "lower"
    assert grid_edge(0.3, selection, "upper") == "upper"
    assert grid_edge(0.2, selection, "upper") is None
    metrics = {"shape": {"upper": {"epsilon": 0.3}}, "objective_split": "val"}
    with caplog.at_level("WARNING"):
        add_warnings(metrics, selection)
    assert metrics["shape"]["upper"]["at_grid_edge"] == "upper" and "upper edge" in caplog.text


def test_epoch_minimum_at_the_last_epoch_is_warned() -> None:
    metrics = {
        "objective_split": "val",
        "ann": {
            "eyes": {"best_val_epoch": 40, "epochs_trained": 40},
            "lower": {"best_val_epoch": 12, "epochs_trained": 40},
        },
    }
    add_warnings(metrics, pd.DataFrame())
    assert metrics["ann"]["eyes"]["min_at_last_epoch"] and not metrics["ann"]["lower"]["min_at_last_epoch"]
    assert metrics["warnings"] == [
        "region eyes: the val MSE is lowest at the last epoch (40); the network was "
        "still improving, more epochs may help"
    ]
    # a real short run: 20 epochs of a small network still improve at the end
    run = run_experiment(make_session(seed=0), model={"name": "ann", "hidden": [5], "epochs": 20}, region="eyes")
    summary = run.metrics["ann"]["eyes"]
    assert summary["min_at_last_epoch"] == (summary["best_val_epoch"] == 20)
    assert summary["min_at_last_epoch"] == any("last epoch" in w for w in run.metrics["warnings"])


def _study(tmp_path, rows, attrs=None):
    """A sweep directory with an optuna.db whose trials carry the attrs a job stores (and `attrs` besides)."""
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    study = optuna.create_study(study_name="s", storage=f"sqlite:///{sweep / 'optuna.db'}")
    for val, test in rows:
        t = study.ask()
        for key, value in (attrs or {}).items():
            t.set_user_attr(key, value)
        t.set_user_attr("mse/val/eyes", float(np.mean(val)))
        t.set_user_attr("mse/test/eyes", float(np.mean(test)))
        t.set_user_attr("frame_errors/val/eyes", list(val))
        t.set_user_attr("frame_errors/test/eyes", list(test))
        if len(val) and val[0] > 1.5:
            t.set_user_attr("warnings", ["region eyes: the val MSE is lowest at the last epoch (40); ..."])
        study.tell(t, float(np.mean(val)))
    return sweep


@pytest.mark.slow
def test_sweep_report_intervals_and_rank_correlation(tmp_path) -> None:
    rng = np.random.default_rng(0)
    rows = [(rng.uniform(0, 2 * k, 9), rng.uniform(0, 2 * (6 - k), 9)) for k in range(1, 6)]  # val up, test down
    tables = load_sweep(_study(tmp_path, rows))
    t = tables.trials.sort_values("number")
    for (_, test), (_, row) in zip(rows, t.iterrows()):
        assert (row["mse_lo/test/eyes"], row["mse_hi/test/eyes"]) == bootstrap_interval(test)
        assert row["mse_lo/val/eyes"] <= row["mse/val/eyes"] <= row["mse_hi/val/eyes"]
        assert row["n_frames/test"] == 9
    ranks = rank_agreement(tables.trials)
    assert list(ranks["region"]) == ["eyes"] and ranks["trials"].iloc[0] == 5
    expected = pd.Series([np.mean(v) for v, _ in rows]).corr(pd.Series([np.mean(t) for _, t in rows]), "spearman")
    assert ranks["spearman"].iloc[0] == pytest.approx(expected)
    text = summary_markdown(tables)
    # trials that stored no frame keys (as before they were): single frames, and the report says so
    assert "Does selecting on val pick what is best on test?" in text and "(9 frames, no keys)" in text
    assert set(t["ci_unit/test/eyes"]) == {"bootstrap over 9 frames, as if independent: no take/frame keys stored"}
    warned = int(tables.trials["warnings"].notna().sum())
    assert warned == sum(v[0] > 1.5 for v, _ in rows) > 0
    assert f"- lowest at the last epoch: {warned} of 5 trials" in text


@pytest.mark.slow
def test_sweep_report_resamples_blocks_where_the_trial_stored_keys(tmp_path) -> None:
    rng = np.random.default_rng(1)
    level = rng.exponential(0.02, 3).repeat(27)  # three runs of 27 neighbouring frames, each at its own level
    test = level * rng.uniform(0.7, 1.3, 81)
    frames = [1000 * k + 32 * i for k in range(3) for i in range(27)]
    keys = {"frame_keys/test/take": ["rom"] * 81, "frame_keys/test/frame": frames}
    sweep = _study(tmp_path, [(rng.uniform(0, 1, 9), test)], keys)
    row = load_sweep(sweep).trials.iloc[0]
    expected = bootstrap_interval(test, ["rom"] * 81, frames)
    assert expected.block > 1
    assert (row["mse_lo/test/eyes"], row["mse_hi/test/eyes"]) == tuple(expected)
    assert row["ci_unit/test/eyes"] == expected.unit and row["ci_n/test/eyes"] == f"{expected.n_segments} blocks"
    assert row["ci_n/val/eyes"] == "9 frames, no keys"  # val stored no keys: single frames, and said
