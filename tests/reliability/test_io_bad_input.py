"""Bad input the corpus (tests/bad_inputs/cases.yaml, run by test_reliability_inputs.py through the loaders and
the CLI) cannot express, because it breaks a file of a valid session folder: a take that is not there, a write
refused, labels read against a given take list. Each gives one RetargetError line naming the file and the
problem; the fuzzers are in test_reliability_inputs.py."""

import numpy as np
import pytest

from retarget_lab.errors import RetargetError
from retarget_lab.io import read_c3d, read_labels, write_c3d


def error(func, *args) -> str:
    with pytest.raises(RetargetError) as err:
        func(*args)
    message = str(err.value)
    assert "\n" not in message
    return message


# ---------------------------------------------------------------------------------------------- C3D
def test_missing_c3d(tmp_path):
    assert error(read_c3d, tmp_path / "nope.c3d") == f"{tmp_path / 'nope.c3d'}: file not found"


def test_write_c3d_refuses_a_marker_occluded_in_every_frame(tmp_path):
    positions = np.ones((6, 3, 3))
    positions[:, 1] = np.nan
    assert error(write_c3d, tmp_path / "w.c3d", ["a", "b", "c"], positions, 120.0) == (
        f"{tmp_path / 'w.c3d'}: marker 'b' is occluded in every frame"
    )
    assert not (tmp_path / "w.c3d").exists()


# ---------------------------------------------------------------------------------------------- labels CSV
SHAPES = ["jawOpen", "eyeBlinkLeft"]
TAKES = {"happy": 10, "sad": 5}


def test_labels_good_any_column_order_and_clamped(tmp_path):
    path = tmp_path / "labels.csv"
    path.write_text("take,frame,split,eyeBlinkLeft,jawOpen\nhappy,3,train,0.5,1.02\nsad,0,test,-0.01,0.25\n")
    labels = read_labels(path, TAKES, SHAPES)
    assert list(labels.columns) == ["take", "frame", "split", "jawOpen", "eyeBlinkLeft"]
    assert labels["jawOpen"].tolist() == [1.0, 0.25] and labels["eyeBlinkLeft"].tolist() == [0.5, 0.0]
    assert labels["frame"].dtype.kind == "i"
