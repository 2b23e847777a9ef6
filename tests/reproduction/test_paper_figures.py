"""The paper report's figures 5, 7, 8 and 9 say what every mark is, read from the matplotlib objects drawn from a
synthetic Measurements (tables built here with known minima; no runs), so each check is fast and exact."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from retarget_lab.reproduction import figures as F
from retarget_lab.reproduction.runs import ACTIVATION_COMBOS, REGIONS, Measurements

SEEDS = (0, 1)
EPOCHS = 1600
VAL_BEST, TEST_BEST = {0: 0.05, 1: 0.08}, {0: 1.0, 1: 0.6}  # per seed: where each split's grid curve is lowest
CURVE_VARIANTS = ("Huang", "Huang, no whitening, no scaling", "Huang, whitening, no scaling", *ACTIVATION_COMBOS)


def _grid_rows() -> tuple[list[dict], list[dict]]:
    selection, shapes = [], []
    for seed in SEEDS:
        grid = np.geomspace(0.01 * (seed + 1), 3.0 + seed, 60)  # each seed its own grid
        for variant, regions in (("paper", REGIONS), ("no_regions", ("face",))):
            for region in regions:
                for split, best in (("val", VAL_BEST[seed]), ("test", TEST_BEST[seed])):
                    mse = 0.01 * (1 + (np.log(grid) - np.log(best)) ** 2)
                    selection += [dict(seed=seed, variant=variant, region=region, epsilon=e, split=split, mse=v)
                                  for e, v in zip(grid, mse)]  # fmt: skip
                    pick = float(grid[int(np.argmin(mse))])
                    shapes.append(dict(seed=seed, variant=variant, select_on=split, region=region, epsilon=pick))
    return selection, shapes


def _curve(split: str, v: int, seed: int) -> np.ndarray:
    """Test lowest at epoch 400 (its minimum 0.01) and rising to 0.03 by 1500: at 1500 is not the minimum."""
    epoch = np.arange(1, EPOCHS + 1)
    base = {"train": 0.002, "val": 0.005, "test": 0.01}[split] * (1 + v) * (1 + 0.1 * seed)
    return base * (1 + ((epoch - 400) / 550.0) ** 2)


def measurements() -> Measurements:
    selection, shapes = _grid_rows()
    curves = [
        pd.DataFrame(
            dict(seed=s, variant=var, region=r, split=sp, epoch=np.arange(1, EPOCHS + 1), mse=_curve(sp, v, s))
        )  # fmt: skip
        for s in SEEDS
        for v, var in enumerate(CURVE_VARIANTS)
        for r in REGIONS
        for sp in ("train", "val", "test")
    ]
    rbfn = [
        dict(seed=s, variant=v, select_on="test", split="test", region=r, mse=0.01 * (i + 1))
        for s in SEEDS
        for i, v in enumerate(("paper", "no_whiten_no_scale", "whiten_no_scale"))
        for r in REGIONS
    ]
    empty = pd.DataFrame()
    return Measurements(
        name="synthetic", description="", rbfn=pd.DataFrame(rbfn), shapes=pd.DataFrame(shapes),
        selection=pd.DataFrame(selection), kernels=empty, curves=pd.concat(curves, ignore_index=True),
        networks=empty, timing=empty, pca=empty, warnings=empty, shapes_per_region={r: 1 for r in REGIONS},
        counts={}, networks_per_region={}, seeds=SEEDS,
    )  # fmt: skip


@pytest.fixture(scope="module")
def m() -> Measurements:
    return measurements()


def _labels(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_fig5_marks_each_seeds_choice_on_the_line_it_draws(m) -> None:
    fig = F.figure5([m])
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    for name in ("RBFN test MSE, each seed (its own grid)", "ε chosen on val, each seed (on its test line, at its "
                 "test MSE)", "median of the seeds' choices on val", "median of the seeds' choices on test",
                 F.SEEDS_BAND):  # fmt: skip
        assert name in labels
    for ax in fig.axes:
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
        assert ax.get_xlabel() == "shape parameter ε (scaled [0,1] input units, log)"
        seeds = [ln for ln in ax.lines if ln.get_color() == "tab:red" and ln.get_linewidth() == 0.6]
        dots = next(ln for ln in ax.lines if ln.get_label().startswith("ε chosen on val"))
        crosses = next(ln for ln in ax.lines if ln.get_label().startswith("ε chosen on test"))
        assert len(seeds) == len(SEEDS)
        for i, seed in enumerate(SEEDS):  # each mark at a point of its own seed's drawn line
            for marks, best in ((dots, VAL_BEST[seed]), (crosses, TEST_BEST[seed])):
                x, y = marks.get_xdata()[i], marks.get_ydata()[i]
                assert x == pytest.approx(best, rel=0.1)
                assert y == pytest.approx(np.interp(x, seeds[i].get_xdata(), seeds[i].get_ydata()))
        median = next(ln for ln in ax.lines if ln.get_label() == "median of the seeds' choices on val")
        assert median.get_xdata()[0] == pytest.approx(np.median(dots.get_xdata()))
        assert "median choice on val" in ax.get_title()


def test_fig8_ann_bars_are_the_1500_epoch_numbers_not_test_minima(m) -> None:
    ax = F.figure8([m]).axes[0]
    heights = sorted({round(p.get_height(), 12) for p in ax.patches})
    at_1500 = {round(float(np.median([_curve("test", v, s)[1499] for s in SEEDS])), 12) for v in range(3)}
    minima = {round(float(np.median([_curve("test", v, s).min() for s in SEEDS])), 12) for v in range(3)}
    assert set(heights) == at_1500 and not set(heights) & minima
    assert "at 1500 epochs" in ax.get_title()
    assert {F.WHISKER, "0.1 (paper)", *F.PREPROCESSING_LABELS} <= set(_labels(ax))


@pytest.mark.parametrize(
    "lines, splits",
    [(F.FIG7_LINES, ("test", "val", "train")), (F.FIG9_LINES, ("test", "val"))],
    ids=["fig7", "fig9"],
)
def test_figs_7_and_9_draw_val_beside_test_each_named(m, lines, splits) -> None:
    fig = F.curve_grid([m], "title", lines)
    legend = fig.axes[-1]
    labels = _labels(legend)
    variants = {label.rsplit(", ", 1)[0] for *_, label in lines}
    assert len(variants) >= 3
    for variant in variants:
        for split in splits:
            assert f"{variant}, {split} (median)" in labels
    assert F.SEEDS_BAND in labels and "1000-1500 epochs (paper's optimum)" in labels
    for ax in fig.axes:  # every line drawn carries a name (matplotlib's unnamed ones start with "_")
        assert all(not ln.get_label().startswith("_") for ln in ax.lines)
        assert ax.get_yscale() == "log"
