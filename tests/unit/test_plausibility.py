"""Plausibility in retargeting (retarget_lab.pipeline.plausibility): marker data unlike the training frames never turns
into confident weights. Implausible samples are missing (gap-filled or flagged implausible_<region>); a take in
other units, or with swapped labels, is refused with one line; the default threshold never trips on real
motion (the embedded clips of two actors, the rig session)."""

from __future__ import annotations

import numpy as np
import pytest

from retarget_lab.data.embedded import make_session
from retarget_lab.errors import RetargetError
from retarget_lab.experiments.run import run_experiment
from retarget_lab.inference.retarget import retarget_take
from retarget_lab.io.model_files import load_retargeter, save_retargeter
from retarget_lab.pipeline.plausibility import DEFAULT_THRESHOLD


def fitted(session):
    return run_experiment(session, model={"name": "rbfn", "shape_search": False}).retargeter


@pytest.fixture(scope="module")
def rt(embedded_session):
    return fitted(embedded_session)


def _no_implausible(rt, session) -> int:
    frames = 0
    for name, positions in session.takes.items():
        result = retarget_take(rt, positions, list(session.marker_names), session.rate, name=name)
        flags = [k for k, v in result.flags.items() if k.startswith("implausible_") and v.any()]
        assert not flags, (name, flags)
        frames += len(positions)
    return frames


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_the_default_never_trips_on_the_embedded_clips(seed: int, embedded_session) -> None:
    session = embedded_session if seed == 0 else make_session(seed=seed)
    rt = fitted(session)
    assert _no_implausible(rt, session) > 7000  # every frame of the 7 takes


@pytest.mark.slow
def test_the_default_never_trips_on_the_rig_session(shared_data) -> None:
    from retarget_lab.data.rig_session import load_rig_session

    session = load_rig_session(shared_data / "ict-facekit", shared_data / "livelinkface" / "alex_rom_3.csv")
    assert _no_implausible(fitted(session), session) > 1000


def _glitch(session, frames: slice, marker: str, value) -> tuple[np.ndarray, list[str]]:
    positions, labels = session.takes["monologue"].copy(), list(session.marker_names)
    positions[frames, labels.index(marker)] = value
    return positions, labels


@pytest.mark.slow
@pytest.mark.parametrize("value", [1e30, 0.0, -5e3])
def test_a_long_glitch_is_flagged_not_retargeted(rt, embedded_session, value) -> None:
    """A marker at 1e30, at (0, 0, 0) or far off for 100 frames: its region is NaN and flagged there (before,
    1e30 gave jawOpen = 1.0 and a dozen shapes pinned at 1.0), the rest of the face is as without it."""
    positions, labels = _glitch(embedded_session, slice(200, 300), "Chin", value)
    result = retarget_take(rt, positions, labels, embedded_session.rate)
    clean = retarget_take(rt, embedded_session.takes["monologue"], labels, embedded_session.rate)
    lower = rt.region_shapes_["lower"]
    assert np.isnan(result.weights[200:300][:, lower]).all()
    flag = "missing_lower" if value == 0.0 else "implausible_lower"  # (0, 0, 0) is an exporter's lost marker
    assert result.flags[flag][200:300].all()
    assert not result.flags["implausible_lower"][:200].any() and not result.flags["implausible_lower"][300:].any()
    upper = rt.region_shapes_["upper"]
    np.testing.assert_allclose(result.weights[:, upper], clean.weights[:, upper], atol=1e-9)


def test_a_short_glitch_is_gap_filled(rt, embedded_session) -> None:
    positions, labels = _glitch(embedded_session, slice(400, 403), "Chin", 1e30)
    result = retarget_take(rt, positions, labels, embedded_session.rate)
    clean = retarget_take(rt, embedded_session.takes["monologue"], labels, embedded_session.rate)
    assert not result.flags["implausible_lower"].any() and result.filled[400:403].any()
    np.testing.assert_allclose(result.weights[400:403], clean.weights[400:403], atol=0.05)


def test_a_take_in_other_units_is_refused(rt, embedded_session) -> None:
    positions, labels = embedded_session.takes["happy"] / 10, list(embedded_session.marker_names)  # cm, said mm
    with pytest.raises(RetargetError) as err:
        retarget_take(rt, positions, labels, embedded_session.rate, name="happy.c3d")
    assert str(err.value) == (
        "happy.c3d: the rigid markers are 0.1 times as far apart as in the model's training data: the take is not "
        "in the declared units ('mm') or not this marker set"
    )


def test_swapped_labels_are_refused(rt, embedded_session) -> None:
    positions, labels = embedded_session.takes["happy"], list(embedded_session.marker_names)
    i, j = labels.index("Chin"), labels.index("LBrowInner")
    labels[i], labels[j] = labels[j], labels[i]
    with pytest.raises(RetargetError) as err:
        retarget_take(rt, positions, labels, embedded_session.rate, name="happy.c3d")
    assert str(err.value) == (
        "happy.c3d: markers far from where the model puts them in most frames: LBrowInner (100%), Chin (96%); "
        "are the labels swapped or wrong?"
    )


def test_the_threshold_is_configurable_and_saved_with_the_model(rt, embedded_session, tmp_path) -> None:
    positions, labels = _glitch(embedded_session, slice(200, 300), "Chin", 1e30)
    off = retarget_take(rt, positions, labels, embedded_session.rate, plausibility=None)
    assert not any(off.flags[f"implausible_{r}"].any() for r in rt.regions)
    with pytest.raises(RetargetError, match="^plausibility: must be a number > 0"):
        retarget_take(rt, positions, labels, embedded_session.rate, plausibility=0)
    loaded = load_retargeter(save_retargeter(rt, tmp_path / "model"))
    np.testing.assert_array_equal(loaded.marker_spread_, rt.marker_spread_)
    again = retarget_take(loaded, positions, labels, embedded_session.rate, plausibility=DEFAULT_THRESHOLD)
    assert again.flags["implausible_lower"][200:300].all()


@pytest.mark.slow
@pytest.mark.parametrize("value", [1e30, 0.0])
def test_an_implausible_labelled_frame_is_left_out_of_every_metric(value) -> None:
    """A val frame with the Chin at 1e30 (or an exporter's (0, 0, 0)) used to count in the MSE as a confident
    wrong prediction; now it is left out of every metric and the baseline, and named, like a missing marker."""
    session = make_session(seed=0)
    row = session.labels[session.labels["split"] == "val"].iloc[2]
    session.takes[row["take"]][row["frame"], session.marker_names.index("Chin")] = value
    m = run_experiment(session, model={"name": "rbfn", "shape_search": False}).metrics
    assert m["n_frames"]["val"] == 8 and m["n_labelled"]["val"] == 9
    assert m["unstable_frames"]["val"] == [f"{row['take']}:{row['frame']}"]
    clean = run_experiment(make_session(seed=0), model={"name": "rbfn", "shape_search": False}).metrics
    assert m["mse"]["val"]["overall"] < 2 * clean["mse"]["val"]["overall"]  # no garbage frame in the mean
