import numpy as np

from retarget_lab.data.session import Layout
from retarget_lab.evaluation.mse import region_mse
from retarget_lab.evaluation.uncertainty import bootstrap_interval, frame_errors, median_range


def _layout() -> Layout:
    return Layout(
        marker_names=("a", "b"),
        rigid_markers=(),
        marker_regions={"a": "upper", "b": "lower"},
        shape_names=("s0", "s1", "s2"),
        shape_regions={"s0": "upper", "s1": "lower", "s2": "lower"},
    )


def test_frame_errors_average_to_region_mse():
    rng = np.random.default_rng(1)
    truth = rng.random((9, 3))
    predicted = truth + rng.normal(0, 0.1, (9, 3))
    predicted[4, 1] = np.nan
    layout = _layout()
    per_frame = frame_errors(predicted, truth, layout)
    assert np.isnan(per_frame["lower"][4]) and np.isnan(per_frame["overall"][4])
    # region_mse drops a frame with any NaN prediction from every region, frame_errors only from the regions
    # the NaN touches; on the frames both keep they agree
    kept = np.isfinite(predicted).all(axis=1)
    mse = region_mse(predicted[kept], truth[kept], layout)
    for region in ("overall", "upper", "lower"):
        assert np.isclose(per_frame[region][kept].mean(), mse[region])
    assert np.isfinite(per_frame["upper"][4])


def test_bootstrap_interval_brackets_the_mean_and_narrows_with_frames():
    rng = np.random.default_rng(0)
    few = rng.exponential(0.02, 9)
    many = rng.exponential(0.02, 900)
    lo, hi = bootstrap_interval(few)
    assert lo < few.mean() < hi
    lo_m, hi_m = bootstrap_interval(many)
    assert (hi_m - lo_m) < (hi - lo) / 3
    assert bootstrap_interval(few) == bootstrap_interval(few)  # seeded
    assert bootstrap_interval(np.array([0.5])) == (0.5, 0.5)
    assert all(np.isnan(bootstrap_interval(np.array([np.nan]))))


def test_median_range():
    assert median_range(np.array([3.0, 1.0, np.nan, 2.0])) == (2.0, 1.0, 3.0)
    assert all(np.isnan(median_range(np.array([]))))
