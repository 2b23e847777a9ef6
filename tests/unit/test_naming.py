"""Blendshape naming conventions, weight-table mapping with split halves, Live Link Face CSVs."""

import numpy as np
import pandas as pd
import pytest

from retarget_lab.errors import RetargetError
from retarget_lab.io.live_link import read_livelinkface, read_livelinkface_rotations
from retarget_lab.pipeline.naming import (
    ARKIT_52,
    convert,
    detect_convention,
    map_weights,
    to_arkit,
    to_camel,
    to_ict,
)
from retarget_lab.pipeline.shapes import ARKIT_SHAPES

ICT_53 = [to_ict(s) for s in ARKIT_SHAPES if s not in ("browInnerUp", "cheekPuff")] + [
    "browInnerUp_L",
    "browInnerUp_R",
    "cheekPuff_L",
    "cheekPuff_R",
]


@pytest.mark.parametrize(
    "camel, arkit, ict",
    [
        ("eyeBlinkLeft", "EyeBlinkLeft", "eyeBlink_L"),
        ("mouthSmileRight", "MouthSmileRight", "mouthSmile_R"),
        ("jawOpen", "JawOpen", "jawOpen"),
        ("jawLeft", "JawLeft", "jawLeft"),  # a single shape (the jaw moves left), not a half
        ("mouthRight", "MouthRight", "mouthRight"),
        ("browInnerUp", "BrowInnerUp", "browInnerUp"),
    ],
)
def test_conversions(camel, arkit, ict):
    for name in (camel, arkit, ict):
        assert (to_camel(name), to_arkit(name), to_ict(name)) == (camel, arkit, ict)


def test_detect_convention():
    assert detect_convention(ARKIT_SHAPES) == "camel"
    assert detect_convention(convert(ARKIT_SHAPES, "arkit")) == "arkit"
    assert detect_convention(ICT_53) == "ict"
    with pytest.raises(RetargetError, match="mixes CamelCase and lowerCamel"):
        detect_convention(["jawOpen", "EyeBlinkLeft"])


def test_ict_set_has_53_shapes_and_roundtrips_names():
    assert len(set(ICT_53)) == 53
    assert sorted(convert(convert(ARKIT_SHAPES, "ict"), "camel")) == sorted(ARKIT_SHAPES)


def test_map_single_to_halves_and_back():
    rng = np.random.default_rng(0)
    arkit = pd.DataFrame(rng.uniform(0, 1, (4, 51)), columns=ARKIT_SHAPES)
    ict = map_weights(arkit, ICT_53)
    assert list(ict.columns) == ICT_53
    np.testing.assert_array_equal(ict["browInnerUp_L"], arkit["browInnerUp"])
    np.testing.assert_array_equal(ict["cheekPuff_R"], arkit["cheekPuff"])
    np.testing.assert_array_equal(ict["eyeBlink_L"], arkit["eyeBlinkLeft"])
    np.testing.assert_array_equal(ict["jawLeft"], arkit["jawLeft"])
    back = map_weights(ict, ARKIT_SHAPES)
    pd.testing.assert_frame_equal(back, arkit)

    ict.loc[:, "browInnerUp_R"] = 0.0
    np.testing.assert_allclose(map_weights(ict, ["browInnerUp"])["browInnerUp"], arkit["browInnerUp"] / 2)


def test_map_missing_shape_is_an_error_or_filled():
    ict = pd.DataFrame(np.ones((2, 53)), columns=ICT_53)
    with pytest.raises(RetargetError, match="no source for blendshapes: tongueOut"):
        map_weights(ict, ARKIT_52)
    assert (map_weights(ict, ARKIT_52, fill=0.0)["tongueOut"] == 0).all()


def _llf(path, rows, header=None):
    header = header or ["Timecode", "BlendShapeCount", "JawOpen", "EyeBlinkLeft", "HeadYaw"]
    path.write_text("\n".join([",".join(header), *(",".join(map(str, r)) for r in rows)]) + "\n")
    return path


def test_livelinkface_by_name_clamped(tmp_path):
    path = _llf(tmp_path / "take.csv", [
        ["01:00:00:00.000", 61, 0.5, 1.003, 0.1],
        ["01:00:00:30.000", 61, -0.001, 0.2, 0.2],
        ["01:00:01:00.500", 61, 0.25, 0.0, 0.3],
    ])  # fmt: skip
    times, weights = read_livelinkface(path)
    np.testing.assert_allclose(times, [0.0, 0.5, 1.0 + 0.5 / 60])
    assert list(weights.columns) == ["eyeBlinkLeft", "jawOpen"]  # ARKit order, not the file's
    assert weights.to_numpy().min() == 0.0 and weights.to_numpy().max() == 1.0
    np.testing.assert_allclose(read_livelinkface_rotations(path)["HeadYaw"], [0.1, 0.2, 0.3])
    with pytest.raises(RetargetError, match="out of range at 30 fps"):  # frame 30 does not exist at 30 fps
        read_livelinkface(path, fps=30)


@pytest.mark.parametrize(
    "row, message",
    [
        (["01:00:00:00.000", 61, "abc", 0.1, 0], "line 2, column 'JawOpen': 'abc' is not a number"),
        (["01:00:00:00.000", 61, "nan", 0.1, 0], "line 2, column 'JawOpen': 'nan' is not a finite number"),
        (["1:00:00", 61, 0.5, 0.1, 0], "line 2: timecode '1:00:00' is not HH:MM:SS:FF.fff"),
        (["01:00:00:75.000", 61, 0.5, 0.1, 0], "line 2: timecode '01:00:00:75.000' is out of range at 60 fps"),
        (["01:00:00:00.000", 61, 0.5], "line 2: 3 cells, the header has 5"),
    ],
)
def test_livelinkface_bad_input(tmp_path, row, message):
    path = _llf(tmp_path / "bad.csv", [row])
    with pytest.raises(RetargetError) as err:
        read_livelinkface(path)
    assert str(err.value) == f"{path}: {message}"


def test_livelinkface_not_llf(tmp_path):
    path = _llf(tmp_path / "other.csv", [[1, 2]], header=["a", "b"])
    with pytest.raises(RetargetError, match="not a Live Link Face CSV"):
        read_livelinkface(path)


def test_real_livelinkface_file(shared_data):
    path = shared_data / "livelinkface" / "alex_rom_3.csv"
    times, weights = read_livelinkface(path)
    assert weights.shape == (4030, 52) and list(weights.columns) == ARKIT_52
    assert weights.to_numpy().min() >= 0.0 and weights.to_numpy().max() <= 1.0
    steps = np.diff(times)
    assert times[0] == 0.0 and (steps > 0).all()
    assert np.median(steps) == pytest.approx(1 / 30, rel=0.01)  # a 30 Hz take on a 60 fps timecode
    assert (read_livelinkface_rotations(path)[["HeadYaw", "HeadPitch", "HeadRoll"]] == 0).all().all()
    ict = map_weights(weights, ICT_53)  # onto the shared ICT-FaceKit rig's names; tongueOut dropped
    np.testing.assert_array_equal(ict["cheekPuff_L"], weights["cheekPuff"])
