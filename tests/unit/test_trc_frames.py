"""TRC frame numbers are honoured: a frame the file skips is an occluded frame of the take (before, frame 201
of a file without frames 101-200 became frame 100, silently); write and read round trips stay exact."""

from __future__ import annotations

import numpy as np
import pytest

from retarget_lab.errors import RetargetError
from retarget_lab.io import read_trc, write_trc


def _take(n: int = 300, m: int = 4) -> tuple[list[str], np.ndarray]:
    rng = np.random.default_rng(0)
    positions = rng.normal(0, 100, (n, m, 3))
    positions[5, 1] = np.nan
    return [f"M{i}" for i in range(m)], positions


def test_round_trip_is_exact(tmp_path) -> None:
    labels, positions = _take()
    write_trc(tmp_path / "t.trc", labels, positions, 120.0)
    got_labels, got, rate, units = read_trc(tmp_path / "t.trc")
    assert got_labels == labels and rate == 120.0 and units == "mm"
    np.testing.assert_array_equal(got, positions)


def test_frames_missing_from_the_file_are_occluded_frames(tmp_path) -> None:
    labels, positions = _take()
    path = tmp_path / "t.trc"
    write_trc(path, labels, positions, 120.0)
    lines = path.read_text().splitlines()
    data_start = 6  # five header lines, then the blank line write_trc writes
    kept = [line for line in lines[data_start:] if not 101 <= int(line.split("\t")[0]) <= 200]  # Frame# 1-based
    path.write_text("\n".join(lines[:data_start] + kept) + "\n")
    _, got, _, _ = read_trc(path)
    assert got.shape == positions.shape
    assert np.isnan(got[100:200]).all()
    np.testing.assert_array_equal(got[200:], positions[200:])  # file frame 201 is still take frame 200
    np.testing.assert_array_equal(got[:100], positions[:100])


def test_a_file_that_starts_later_counts_from_its_first_frame(tmp_path) -> None:
    labels, positions = _take(20)
    path = tmp_path / "t.trc"
    write_trc(path, labels, positions, 120.0)
    lines = path.read_text().splitlines()
    lines[6:] = [f"{int(line.split(chr(9))[0]) + 1000}\t" + line.split("\t", 1)[1] for line in lines[6:]]
    path.write_text("\n".join(lines) + "\n")
    np.testing.assert_array_equal(read_trc(path)[1], positions)


def _edit(path, line: int, cell: int, value: str) -> None:
    """Set one tab-separated cell of the file (lines count from 1)."""
    lines = path.read_text().splitlines()
    cells = lines[line - 1].split("\t")
    cells[cell] = value
    lines[line - 1] = "\t".join(cells)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("rows, last", [(10, 999_999_999), (10, 3_000_000), (10, 101), (200, 2001)])
def test_a_frame_span_far_beyond_the_rows_is_refused(tmp_path, rows: int, last: int) -> None:
    """Rule: the span may be at most GAP_FACTOR (10) x the rows (before, 10 rows numbered up to 3 000 000 were
    placed in a 5 GB array, then a MemoryError traceback)."""
    labels, positions = _take(rows)
    path = tmp_path / "t.trc"
    write_trc(path, labels, positions, 120.0)
    _edit(path, 6 + rows, 0, str(last))
    problem = (
        f"frame numbers 1..{last} span {last} frames but the file holds {rows} rows; at most 10 x the rows "
        "(frames the file skips are occluded ones)"
    )
    with pytest.raises(RetargetError) as err:
        read_trc(path)
    assert err.value.problem == problem


@pytest.mark.parametrize("rows", [10, 200])
def test_a_span_of_10_x_the_rows_is_still_read(tmp_path, rows: int) -> None:
    labels, positions = _take(rows)
    path = tmp_path / "t.trc"
    write_trc(path, labels, positions, 120.0)
    _edit(path, 6 + rows, 0, str(10 * rows))
    got = read_trc(path)[1]
    assert got.shape == (10 * rows, *positions.shape[1:])
    np.testing.assert_array_equal(got[-1], positions[-1])


@pytest.mark.parametrize(
    "text", ["8_4", "+5", " 5", "5 ", "\u0665", "0x10", "5.0", "-3", "1e3", "\uff15", "", "9" * 5000, "1" * 19]
)
def test_a_frame_number_python_reads_but_a_trc_does_not_is_refused(tmp_path, text: str) -> None:
    """int() reads '8_4' as 84, '+5', ' 5' as 5 and Arabic-Indic or full-width digits as digits."""
    labels, positions = _take(20)
    path = tmp_path / "t.trc"
    write_trc(path, labels, positions, 120.0)
    _edit(path, 10, 0, text)
    with pytest.raises(RetargetError) as err:
        read_trc(path)
    shown = text if len(text) <= 24 else text[:20] + "..."  # a cell of 5000 digits is quoted short
    assert err.value.problem == f"line 10: Frame# {shown!r} is not a whole number"


@pytest.mark.parametrize("text", ["1_0", "\u0665", "1\u066b5", "0x10"])
def test_a_coordinate_python_reads_but_a_trc_does_not_is_refused(tmp_path, text: str) -> None:
    labels, positions = _take(20)
    path = tmp_path / "t.trc"
    write_trc(path, labels, positions, 120.0)
    _edit(path, 9, 4, text)
    with pytest.raises(RetargetError) as err:
        read_trc(path)
    assert err.value.problem == f"line 9: {text.strip()!r} is not a number"


@pytest.mark.parametrize("text", ["1e-300", "0", "-120", "inf", "nan", "1e300", "0.5", "100001", "1_20"])
def test_an_absurd_data_rate_is_refused(tmp_path, text: str) -> None:
    labels, positions = _take(20)
    path = tmp_path / "t.trc"
    write_trc(path, labels, positions, 120.0)
    _edit(path, 3, 0, text)
    with pytest.raises(RetargetError) as err:
        read_trc(path)
    if text == "1_20":
        assert err.value.problem == "line 3: DataRate is missing or not a number"
    else:
        assert err.value.problem == (
            f"line 3: DataRate {text}: frame rate must be between 1 and 100000 Hz, got {float(text)!r}"
        )
    assert str(err.value).startswith(f"{path}: ")


@pytest.mark.parametrize("text", ["1", "59.94", "120", "100000"])
def test_a_plausible_data_rate_is_read(tmp_path, text: str) -> None:
    labels, positions = _take(20)
    path = tmp_path / "t.trc"
    write_trc(path, labels, positions, 120.0)
    _edit(path, 3, 0, text)
    assert read_trc(path)[2] == float(text)


def test_a_10_row_file_numbered_to_3_million_costs_nothing(tmp_path) -> None:
    """The issue's input, in a fresh process capped at 0.3 GiB more than its imports (it took 5.1 GB)."""
    from capped import run_capped

    labels, positions = _take(10)
    path = tmp_path / "t.trc"
    write_trc(path, labels, positions, 120.0)
    _edit(path, 16, 0, "3000000")
    code = f"try:\n    read_trc({str(path)!r})\nexcept RetargetError as err:\n    print(err)\n"
    setup = "from retarget_lab.errors import RetargetError\nfrom retarget_lab.io import read_trc\n"
    proc = run_capped(code, memory_gb=0.3, seconds=20, setup=setup)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith(f"{path}: frame numbers 1..3000000 span 3000000 frames but the file holds 10 rows")
