import numpy as np
import pytest
from scipy import stats

from retarget_lab.evaluation.mse import region_mse
from retarget_lab.evaluation.uncertainty import bootstrap_interval, expanded_alpha, frame_errors, median_range
from retarget_lab.pipeline.session import Layout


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
    assert bootstrap_interval(few).unit == "bootstrap over 9 frames, as if independent: no take/frame keys stored"


def test_the_interval_is_the_expanded_percentile_of_the_resampled_means():
    # Hesterberg 2015: a/2 = Phi(-sqrt(n/(n-1)) t_{0.025, n-1}); n = 9: t_{0.025,8} = 2.3060, x sqrt(9/8) = 2.4459
    assert expanded_alpha(9) / 2 == pytest.approx(0.007225, abs=1e-6)
    assert expanded_alpha(10**6) / 2 == pytest.approx(0.025, abs=1e-5)  # many units: the plain percentile
    assert expanded_alpha(1) == expanded_alpha(0) == 0.0
    rng = np.random.default_rng(0)
    few = rng.exponential(0.02, 9)
    means = few[np.random.default_rng(0).integers(0, 9, size=(2000, 9))].mean(axis=1)  # the same draws
    half = stats.norm.cdf(-np.sqrt(9 / 8) * stats.t.ppf(0.975, 8))
    np.testing.assert_allclose(bootstrap_interval(few), np.quantile(means, [half, 1 - half]), rtol=1e-12)
    plain = np.quantile(means, [0.025, 0.975])
    lo, hi = bootstrap_interval(few)
    assert lo < plain[0] and hi > plain[1]  # wider than the plain percentile interval, on both sides
    # n = 2: a/2 is 1.7e-72, the extremes of the resampled means, which 2000 draws of 2 frames reach
    assert expanded_alpha(2) / 2 < 1e-70 and bootstrap_interval(np.array([1.0, 3.0])) == (1.0, 3.0)
    # n = 3: a/2 is 6.8e-8, the extremes but for 1.4e-4 of the gap to the next resampled mean
    three = np.array([1.0, 2.0, 6.0])
    assert bootstrap_interval(three) == pytest.approx((1.0, 6.0), abs=1e-3)


def _correlated(rng: np.random.Generator, runs: int = 3, per_run: int = 27) -> tuple[np.ndarray, list, np.ndarray]:
    """Errors of `runs` runs of evenly spaced frames of one take, each run at its own level (slow drift), as the
    rig session's test blocks: neighbours alike, runs apart."""
    level = rng.exponential(0.02, runs).repeat(per_run)
    errors = level * rng.uniform(0.7, 1.3, runs * per_run)
    frames = np.concatenate([1000 * k + 32 * np.arange(per_run) for k in range(runs)])
    return errors, ["take"] * len(errors), frames


def test_independent_frames_resample_one_by_one_and_say_so():
    rng = np.random.default_rng(3)
    errors = rng.exponential(0.02, 9)
    takes = ["a", "b", "c", "a", "b", "c", "d", "e", "f"]
    frames = [100, 200, 300, 800, 900, 1000, 50, 60, 70]
    interval = bootstrap_interval(errors, takes, frames)
    assert tuple(interval) == bootstrap_interval(errors)  # too few neighbour pairs: the frames' own bootstrap
    assert interval.unit == "bootstrap over 9 independent frames of 6 takes" and interval.short == "9 frames"


def test_correlated_neighbours_are_resampled_in_blocks():
    rng = np.random.default_rng(4)
    errors, takes, frames = _correlated(rng)
    interval = bootstrap_interval(errors, takes, frames)
    iid = bootstrap_interval(errors)
    assert interval.block > 1 and interval.n_segments < len(errors) and interval.short.endswith("blocks")
    assert interval.unit.startswith(f"block bootstrap over {interval.n_segments} segments of 1 take, blocks of ")
    assert interval[0] <= errors.mean() <= interval[1]
    assert interval[1] - interval[0] > 2 * (iid[1] - iid[0])  # the frames' own bootstrap was far too narrow
    # the order the frames come in does not matter, only their take and frame number
    order = rng.permutation(len(errors))
    shuffled = bootstrap_interval(errors[order], [takes[i] for i in order], frames[order])
    assert (shuffled.block, shuffled.n_segments) == (interval.block, interval.n_segments)


def test_one_correlated_run_gives_no_interval():
    rng = np.random.default_rng(5)
    # one slow drift: correlated at lag 1, and too few pairs (MIN_PAIRS) to see the correlation end
    errors = 0.01 + 0.001 * np.arange(11) + rng.normal(0, 1e-4, 11)
    interval = bootstrap_interval(errors, ["t"] * 11, np.arange(11) * 10)
    assert all(np.isnan(interval)) and interval.n_segments == 1


def test_no_finite_frame_gives_no_interval_with_keys_too():
    assert all(np.isnan(bootstrap_interval(np.array([np.nan, np.nan]), ["a", "a"], [1, 2])))


def test_keys_must_match_the_errors():
    with pytest.raises(ValueError, match="differ in length"):
        bootstrap_interval(np.ones(3), ["a", "a"], [1, 2])


def test_median_range():
    assert median_range(np.array([3.0, 1.0, np.nan, 2.0])) == (2.0, 1.0, 3.0)
    assert all(np.isnan(median_range(np.array([]))))
