"""C3D and TRC takes: round trips of labels, rate, units, values and NaN gaps."""

import numpy as np
import pytest

from retarget_lab.io import read_c3d, read_trc, write_c3d, write_trc
from retarget_lab.io.c3d import _check_structure

FLOAT32 = 2.0**-24  # the relative precision of C3D float storage


def _take(n_frames: int = 40, n_markers: int = 5, seed: int = 0) -> tuple[list[str], np.ndarray]:
    rng = np.random.default_rng(seed)
    positions = rng.normal(0.0, 300.0, (n_frames, n_markers, 3))
    positions[3:9, 1] = np.nan  # a gap
    positions[0, 4] = np.nan  # a single occluded sample
    positions[-1, 0] = np.nan
    return [f"M{i:02d}" for i in range(n_markers)], positions


def test_c3d_round_trip(tmp_path):
    labels, positions = _take()
    write_c3d(tmp_path / "take.c3d", labels, positions, rate=120.0)
    got_labels, got, rate, units = read_c3d(tmp_path / "take.c3d")
    assert got_labels == labels and rate == 120.0 and units == "mm"
    assert got.dtype == np.float64 and got.shape == positions.shape
    np.testing.assert_array_equal(np.isnan(got), np.isnan(positions))
    np.testing.assert_allclose(got, positions, rtol=FLOAT32, atol=0)  # NaN == NaN here


def test_c3d_occlusion_is_written_as_negative_residual(tmp_path):
    import ezc3d

    labels, positions = _take()
    write_c3d(tmp_path / "take.c3d", labels, positions, rate=100.0, units="cm")
    c3d = ezc3d.c3d(str(tmp_path / "take.c3d"))
    residuals = c3d["data"]["meta_points"]["residuals"][0]  # (M, T)
    assert (residuals[1, 3:9] == -1).all() and residuals[0, 0] == 0
    assert read_c3d(tmp_path / "take.c3d")[2:] == (100.0, "cm")


def test_partly_nan_sample_is_occluded(tmp_path):
    labels, positions = _take()
    positions[10, 2, 0] = np.nan  # C3D has no partial points: the whole sample becomes occluded
    write_c3d(tmp_path / "take.c3d", labels, positions, rate=120.0)
    assert np.isnan(read_c3d(tmp_path / "take.c3d")[1][10, 2]).all()


def test_c3d_many_markers_and_odd_rate(tmp_path):
    """More than 255 markers spill into POINT:LABELS2; nothing assumes a marker count or rate."""
    labels = [f"marker_{i:03d}" for i in range(300)]
    positions = np.random.default_rng(1).uniform(-1, 1, (3, 300, 3))
    write_c3d(tmp_path / "big.c3d", labels, positions, rate=59.94)
    got_labels, got, rate, _ = read_c3d(tmp_path / "big.c3d")
    assert got_labels == labels
    assert rate == pytest.approx(59.94, rel=1e-6)
    np.testing.assert_allclose(got, positions, rtol=FLOAT32)


def test_c3d_write_is_atomic(tmp_path):
    labels, positions = _take()
    write_c3d(tmp_path / "take.c3d", labels, positions, rate=120.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["take.c3d"]  # no temporary left behind


def test_valid_c3d_passes_structure_check(tmp_path):
    labels, positions = _take()
    write_c3d(tmp_path / "take.c3d", labels, positions, rate=120.0)
    assert _check_structure(tmp_path / "take.c3d") == ""


def test_trc_round_trip(tmp_path):
    labels, positions = _take()
    write_trc(tmp_path / "take.trc", labels, positions, rate=60.0, units="m")
    got_labels, got, rate, units = read_trc(tmp_path / "take.trc")
    assert (got_labels, rate, units) == (labels, 60.0, "m")
    np.testing.assert_array_equal(got, positions)  # text written with repr: exact


def test_trc_reads_the_usual_layout(tmp_path):
    text = (
        "PathFileType\t4\t(X/Y/Z)\twalk.trc\n"
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
        "100.00\t100.00\t2\t2\tmm\t100.00\t1\t2\n"
        "Frame#\tTime\tRASI\t\t\tLASI\t\t\n"
        "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n"
        "\n"
        "1\t0.000\t1.0\t2.0\t3.0\t4.0\t5.0\t6.0\n"
        "2\t0.010\t1.5\t2.5\t3.5\t\t\t\n"
    )
    (tmp_path / "walk.trc").write_text(text)
    labels, positions, rate, units = read_trc(tmp_path / "walk.trc")
    assert labels == ["RASI", "LASI"] and rate == 100.0 and units == "mm"
    np.testing.assert_array_equal(positions[0], [[1, 2, 3], [4, 5, 6]])
    assert np.isnan(positions[1, 1]).all() and not np.isnan(positions[1, 0]).any()


def test_read_take_by_suffix(tmp_path):
    from retarget_lab.errors import RetargetError
    from retarget_lab.io import read_take

    labels, positions = _take()
    write_trc(tmp_path / "t.TRC", labels, positions, rate=50.0)
    assert read_take(tmp_path / "t.TRC")[0] == labels
    with pytest.raises(RetargetError, match="unknown take format"):
        read_take(tmp_path / "t.csv")


@pytest.mark.parametrize("frames", [9, 11, 1000, 32767])
def test_a_point_frames_parameter_that_disagrees_with_the_header_is_refused(tmp_path, frames: int) -> None:
    """POINT:FRAMES above the header's count made ezc3d read the last block's padding as extra frames (16 for a
    10-frame take), silently; below it, it dropped frames."""
    import struct

    from retarget_lab.errors import RetargetError
    from retarget_lab.io import read_c3d, write_c3d

    path = tmp_path / "t.c3d"
    write_c3d(path, ["a", "b", "c", "d"], np.random.default_rng(0).normal(0, 100, (10, 4, 3)), 120.0)
    data = bytearray(path.read_bytes())
    at = data.find(b"FRAMES", 512)
    assert struct.unpack_from("<bBh", data, at + 8) == (2, 0, 10)  # type int16, a scalar, 10 frames
    struct.pack_into("<h", data, at + 10, frames)
    path.write_bytes(bytes(data))
    with pytest.raises(RetargetError) as err:
        read_c3d(path)
    assert err.value.problem.startswith("POINT:FRAMES disagrees with the header's 10 frames (ezc3d read ")
