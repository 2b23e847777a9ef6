"""Labelled frames with a missing marker: one rule for both models and every split. Such a frame is left out
of every metric and of the mean baseline alike, counted (n_labelled vs n_frames) and named (unstable_frames) in
metrics.json and the run's summary; a split left with no frame is an error that names it."""

from __future__ import annotations

import numpy as np
import pytest

from retarget_lab.cli.app import frame_counts
from retarget_lab.data.embedded import make_session
from retarget_lab.errors import RetargetError
from retarget_lab.evaluation.mse import mean_baseline, region_mse
from retarget_lab.experiments.run import run_experiment

MODELS = {"rbfn": {"name": "rbfn"}, "ann": {"name": "ann", "hidden": [5], "epochs": 20}}


def _occlude(session, split: str, k: int, marker: str = "Chin") -> list[str]:
    """Make `marker` missing in the first k labelled frames of `split`; their names."""
    rows = session.labels[session.labels["split"] == split].head(k)
    j = session.marker_names.index(marker)
    for take, frame in zip(rows["take"], rows["frame"]):
        session.takes[take][frame, j] = np.nan
    return [f"{t}:{f}" for t, f in zip(rows["take"], rows["frame"])]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["rbfn", "ann"])
def test_a_test_frame_with_a_missing_marker_is_left_out_of_every_metric(name: str) -> None:
    session = make_session(seed=0)
    names = _occlude(session, "test", 1) + []
    train_names = _occlude(session, "train", 1, marker="LBrowInner")
    result = run_experiment(session, model=MODELS[name])
    m = result.metrics
    assert m["n_labelled"] == {"train": 33, "val": 9, "test": 9}
    assert m["n_frames"] == {"train": 32, "val": 9, "test": 8}
    assert m["unstable_frames"] == {"train": train_names, "val": [], "test": names}
    # the model and the baseline are measured on the same 8 frames, all finite
    frames, weights, ok = session.complete_labelled("test")
    train_w = session.complete_labelled("train")[1][session.complete_labelled("train")[2]]
    base = region_mse(mean_baseline(train_w, int(ok.sum())), weights[ok], session.layout)
    assert m["baseline_mse"]["test"] == pytest.approx(base, rel=1e-12)
    pred = result.retargeter.predict(frames[ok])
    assert m["mse"]["test"]["overall"] == pytest.approx(region_mse(pred, weights[ok], session.layout)["overall"])
    assert np.isfinite(list(m["mse"]["test"].values())).all()
    rows = result.predictions[result.predictions["split"] == "test"]
    assert set(rows["take"] + ":" + rows["frame"].astype(str)).isdisjoint(names)
    assert len(rows) == 8 * session.labels.shape[1] - 8 * 3
    assert frame_counts(m) == (
        f"32 of 33 train, 9 val, 8 of 9 test frames; 1 train frame unstable: {train_names[0]}; "
        f"1 test frame unstable: {names[0]}"
    )


@pytest.mark.parametrize("name", ["rbfn", "ann"])
def test_a_split_left_empty_is_an_error_naming_it(name: str) -> None:
    session = make_session(seed=0)
    names = _occlude(session, "test", 9)
    with pytest.raises(RetargetError) as err:
        run_experiment(session, model=MODELS[name])
    assert str(err.value) == (
        f"data: no 'test' frame left: all 9 labelled test frames have missing markers "
        f"({', '.join(names[:3])} and 6 more)"
    )
