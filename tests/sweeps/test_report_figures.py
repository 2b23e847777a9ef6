"""The sweep report's figures say what every mark is: read from the matplotlib objects of synthetic sweeps
(tables built here, no runs), so each check is fast and exact."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from retarget_lab.reports import figures as F
from retarget_lab.reports.summary import summary_markdown
from retarget_lab.reports.tables import SHAPE_COLUMNS, SweepTables

REGIONS = ("upper", "lower")


def _trials(rows: list[dict]) -> pd.DataFrame:
    """COMPLETE trials of study "s" numbered in order; each row gives its config/* and mse/* columns."""
    out = []
    for i, row in enumerate(rows):
        out.append({"study": "s", "number": i, "state": "COMPLETE", "config/objective": "val", **row})
        out[-1].setdefault("value", row.get("mse/val/upper", 0.0))
    return pd.DataFrame(out)


def _tables(trials, curves=None, shapes=None) -> SweepTables:
    curves = curves if curves is not None else pd.DataFrame(columns=["study", "trial", "region", "split", "epoch"])
    shapes = shapes if shapes is not None else pd.DataFrame(columns=SHAPE_COLUMNS)
    return SweepTables(trials=trials, curves=curves, shape_search=shapes, studies=["s"])


def _errors(kernel_scores: dict[str, float]) -> list[dict]:
    return [
        {
            "config/model.name": "rbfn",
            "config/model.kernel": k,
            **{
                f"mse/{split}/{r}": v * (2 if split == "test" else 1) * (i + 1)
                for i, r in enumerate(REGIONS)
                for split in ("val", "test")
            },
        }  # fmt: skip
        for k, v in kernel_scores.items()
    ]


def _legend(ax) -> list[str]:
    legend = ax.get_legend()
    return [t.get_text() for t in legend.get_texts()] if legend else []


@pytest.mark.parametrize("scores", [{"inverse": 0.3, "gaussian": 0.1, "linear": 0.2}, {"a": 2.0, "z": 1.0}])
def test_kernel_bars_are_sorted_by_value(scores) -> None:
    tables = _tables(_trials(_errors(scores)))
    ax = F.figure_kernels(tables).axes[0]
    ticks = [t.get_text() for t in ax.get_xticklabels()]
    assert ticks == sorted(scores, key=scores.get)  # lowest first, not alphabetical
    assert list(F.kernel_table(tables.trials).index) == ticks  # the summary's table in the same order
    assert _legend(ax) == list(REGIONS) and ax.get_yscale() == "log"


def test_no_chart_for_a_parameter_that_was_not_swept() -> None:
    one_kernel = _tables(_trials(_errors({"multiquadric": 0.1}) * 2))
    assert F.figure_kernels(one_kernel) is None
    rows = [{**r, "config/preprocess.whiten": True, "config/preprocess.scale": "unit"} for r in _errors({"g": 1})]
    assert F.figure_whitening_scaling(_tables(_trials(rows * 2))) is None
    assert F.figure_activation(_tables(_trials(rows))) is None
    # scale swept, whitening not: the bars are named by scale alone
    swept = [{**rows[0], "config/preprocess.scale": s, "mse/test/upper": v} for s, v in (("unit", 3), ("none", 2))]
    ax = F.figure_whitening_scaling(_tables(_trials(swept))).axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["scale=none", "scale=unit"]  # by value


def _prep_rows(tie: float) -> list[dict]:
    """Four whiten x scale variants; with scaling, whitened and not differ by `tie` (relative)."""
    rows = []
    for whiten in (True, False):
        for scale, base in (("unit", 0.01), ("none", 0.05 if whiten else 0.5)):
            v = base * (1 + tie) if (whiten and scale == "unit") else base
            row = {"config/model.name": "rbfn", "config/preprocess.whiten": whiten, "config/preprocess.scale": scale}
            rows.append(
                {**row, **{f"mse/{s}/{r}": v * (1 + i) for i, r in enumerate(REGIONS) for s in ("val", "test")}}
            )
    return rows


def test_whitening_undone_by_scaling_is_said_on_the_figure_and_in_the_summary(tmp_path) -> None:
    tables = _tables(_trials(_prep_rows(5e-16)))
    fig = F.figure_whitening_scaling(tables)
    title = fig.get_suptitle()
    assert "identical: whitening is undone by per-component scaling" in title
    note = title.split("\n")[-1]
    assert "whiten=False, scale=unit = whiten=True, scale=unit" in note and "scale=none" not in note
    paths = F.write_figures(tables, tmp_path / "figures")
    summary = summary_markdown(tables, [p.relative_to(tmp_path) for p in paths])
    line = next(x for x in summary.splitlines() if "(figures/whitening_scaling.png)" in x)
    assert "identical: whitening is undone by per-component scaling" in line


@pytest.mark.parametrize("tie", [1e-9, 1e-4])
def test_settings_that_differ_get_no_identical_note(tie) -> None:
    tables = _tables(_trials(_prep_rows(tie)))
    assert "identical" not in F.figure_whitening_scaling(tables).get_suptitle()
    assert F.figure_notes(tables) == {}


def test_a_tie_without_scaling_is_not_blamed_on_scaling() -> None:
    rows = [{**r, "config/preprocess.scale": "none"} for r in _prep_rows(0.0) if r["config/preprocess.scale"] == "none"]
    for r in rows:  # whitening without scaling happens to tie: say identical, not why
        r.update({k: 0.2 for k in r if k.startswith("mse/")})
    note = F.identical_note(_trials(rows), F.WHITEN_SCALE)
    assert note.startswith("identical (") and "undone" not in note


def _shape_tables(select_on: str) -> SweepTables:
    """Two kernels' searches over a grid from 0.01 to 2.5: val lowest at 0.05, test at 1.0."""
    grid = np.round(np.arange(0.01, 2.5, 0.02), 4)
    rows = []
    for trial, kernel in enumerate(("multiquadric", "gaussian")):
        for split, best in (("val", 0.05), ("test", 1.0)):
            mse = 0.01 * (trial + 1) * (1 + (np.log(grid) - np.log(best)) ** 2)
            rows += [dict(study="s", trial=trial, kernel=kernel, region="upper", epsilon=e, split=split, mse=m)
                     for e, m in zip(grid, mse)]  # fmt: skip
    trials = _trials([{"config/model.name": "rbfn", "config/model.kernel": k, "config/model.select_on": select_on,
                       "mse/val/upper": 0.1, "mse/test/upper": 0.2} for k in ("multiquadric", "gaussian")])  # fmt: skip
    return _tables(trials, shapes=pd.DataFrame(rows, columns=SHAPE_COLUMNS))


def test_shape_parameter_marks_the_val_choice_and_names_the_test_minimum() -> None:
    ax = F.figure_shape_parameter(_shape_tables("val")).axes[0]
    labels = _legend(ax)
    assert "epsilon chosen on val (at its test MSE)" in labels and "test minimum (not a selection)" in labels
    assert {"multiquadric (#0) test, chosen on val", "multiquadric val", "gaussian (#1) test, chosen on val"} <= set(
        labels
    )
    assert "gaussian val" in labels
    assert ax.get_xscale() == "log"
    dots = [ln for ln in ax.lines if ln.get_label() == "_chosen"]
    crosses = [ln for ln in ax.lines if ln.get_label() == "_test minimum"]
    assert [float(d.get_xdata()[0]) for d in dots] == [0.05, 0.05]  # where val is lowest, not test
    assert [float(c.get_xdata()[0]) for c in crosses] == pytest.approx([1.0, 1.0], abs=0.011)
    assert "chosen on val" in ax.figure.get_suptitle() and "best" not in ax.figure.get_suptitle()


def test_shape_parameter_chosen_on_test_has_no_separate_minimum() -> None:
    ax = F.figure_shape_parameter(_shape_tables("test")).axes[0]
    assert "epsilon chosen on test (at its test MSE)" in _legend(ax)
    assert not [ln for ln in ax.lines if ln.get_label() == "_test minimum"]


def test_linear_axis_for_a_grid_far_from_zero() -> None:
    assert not F._log_spaced_or_near_zero(pd.Series(np.arange(3.0, 7.0, 0.01)))
    assert F._log_spaced_or_near_zero(pd.Series(np.geomspace(1e-3, 1, 20)))


def test_curves_best_names_the_val_epoch_and_the_test_minimum() -> None:
    epochs = np.arange(1, 101)
    val = 0.1 + (epochs - 30) ** 2 * 1e-5  # lowest at 30
    test = 0.2 + (epochs - 70) ** 2 * 1e-5  # lowest at 70
    train = 0.3 / epochs
    curves = pd.DataFrame(
        [dict(study="s", trial=0, region="upper", split=s, epoch=e, mse=m, source="job")
         for s, ys in (("train", train), ("val", val), ("test", test)) for e, m in zip(epochs, ys)]
    )  # fmt: skip
    trials = _trials([{"config/model.name": "ann", "config/model.hidden": "[5]", "mse/val/upper": val[-1],
                       "mse/test/upper": test[-1]}])  # fmt: skip
    fig = F.figure_best_curves(_tables(trials, curves))
    ax = fig.axes[0]
    assert _legend(ax) == ["test MSE", "train MSE", "val MSE", "lowest val MSE (epoch 30)",
                           "test minimum (epoch 70; not a selection)"]  # fmt: skip
    vline = next(ln for ln in ax.lines if ln.get_label().startswith("lowest val"))
    assert list(vline.get_xdata()) == [30, 30]
    assert ax.get_yscale() == "log" and "lowest final val MSE" in fig.get_suptitle()
