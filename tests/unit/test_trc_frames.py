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


def test_a_huge_jump_in_frame_numbers_is_refused(tmp_path, monkeypatch) -> None:
    labels, positions = _take(10)
    path = tmp_path / "t.trc"
    write_trc(path, labels, positions, 120.0)
    lines = path.read_text().splitlines()
    lines[-1] = "999999999\t" + lines[-1].split("\t", 1)[1]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(RetargetError, match=r"frame numbers 1\.\.999999999 span 999999999 frames, too many to hold"):
        read_trc(path)
