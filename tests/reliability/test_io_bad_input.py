"""Bad input: each broken file gives one RetargetError line naming the file and the problem; fuzzing the readers
raises nothing else."""

import struct
from pathlib import Path

import ezc3d
import numpy as np
import pandas as pd
import pytest
import yaml
from helpers import small_session
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from retarget_lab.errors import RetargetError
from retarget_lab.io import load_session, read_c3d, read_labels, read_trc, save_session, write_c3d, write_trc


def error(func, *args) -> str:
    with pytest.raises(RetargetError) as err:
        func(*args)
    message = str(err.value)
    assert "\n" not in message
    return message


def raw_c3d(path: Path, labels: list[str], positions: np.ndarray, rate: float = 120.0) -> Path:
    """A C3D written by ezc3d directly, past write_c3d's checks."""
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = labels
    points = np.ones((4, len(labels), len(positions)))
    points[:3] = positions.transpose(2, 1, 0)
    c3d["data"]["points"] = points
    c3d.write(str(path))
    return path


def valid_c3d(path: Path, n_frames: int = 20) -> Path:
    positions = np.random.default_rng(0).normal(0, 100, (n_frames, 3, 3))
    write_c3d(path, ["a", "b", "c"], positions, rate=120.0)
    return path


# ---------------------------------------------------------------------------------------------- C3D
def test_missing_c3d(tmp_path):
    assert error(read_c3d, tmp_path / "nope.c3d") == f"{tmp_path / 'nope.c3d'}: file not found"


def test_empty_c3d(tmp_path):
    (tmp_path / "t.c3d").write_bytes(b"")
    assert error(read_c3d, tmp_path / "t.c3d") == f"{tmp_path / 't.c3d'}: empty file"


def test_non_c3d(tmp_path):
    (tmp_path / "t.c3d").write_text("frame,x,y,z\n" * 100)
    assert error(read_c3d, tmp_path / "t.c3d") == f"{tmp_path / 't.c3d'}: not a C3D file (no C3D header signature)"


def test_truncated_c3d(tmp_path):
    path = valid_c3d(tmp_path / "t.c3d", n_frames=100)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    assert error(read_c3d, path) == f"{path}: truncated C3D file ({len(data) // 2} bytes, the header promises 6336)"


def test_c3d_truncated_in_parameters(tmp_path):
    path = valid_c3d(tmp_path / "t.c3d")
    path.write_bytes(path.read_bytes()[:700])
    assert error(read_c3d, path) == f"{path}: truncated C3D file (700 bytes, the parameter section ends at byte 1536)"


def test_c3d_without_labels(tmp_path):
    path = valid_c3d(tmp_path / "t.c3d")
    data = path.read_bytes()
    path.write_bytes(data.replace(b"LABELS", b"XABELS", 1))  # POINT:LABELS renamed away
    assert error(read_c3d, path) == f"{path}: no point labels (POINT:LABELS is missing or empty)"


def test_c3d_duplicate_labels(tmp_path):
    path = raw_c3d(tmp_path / "t.c3d", ["a", "b", "a", "b", "c"], np.ones((4, 5, 3)))
    assert error(read_c3d, path) == f"{path}: duplicate point labels: a, b"


def test_c3d_non_ascii_label(tmp_path):
    path = raw_c3d(tmp_path / "t.c3d", ["a", "lèvre"], np.ones((4, 2, 3)))
    assert error(read_c3d, path) == f"{path}: non-ASCII point label 'lèvre'"


def test_c3d_zero_frames(tmp_path):
    path = valid_c3d(tmp_path / "t.c3d")
    data = bytearray(path.read_bytes())
    struct.pack_into("<H", data, 8, 0)  # header: last frame 0, before the first frame 1
    path.write_bytes(bytes(data))
    assert error(read_c3d, path) == f"{path}: has no frames"


def test_c3d_all_nan_marker(tmp_path):
    positions = np.ones((6, 3, 3))
    positions[:, 1] = np.nan
    path = raw_c3d(tmp_path / "t.c3d", ["a", "b", "c"], positions)
    assert error(read_c3d, path) == f"{path}: marker 'b' is occluded in every frame"
    assert error(write_c3d, tmp_path / "w.c3d", ["a", "b", "c"], positions, 120.0) == (
        f"{tmp_path / 'w.c3d'}: marker 'b' is occluded in every frame"
    )
    assert not (tmp_path / "w.c3d").exists()


# ---------------------------------------------------------------------------------------------- TRC
def test_trc_ragged_row(tmp_path):
    path = tmp_path / "t.trc"
    write_trc(path, ["a", "b"], np.ones((3, 2, 3)), rate=100.0)
    lines = path.read_text().splitlines()
    lines[7] += "\t9.0"
    path.write_text("\n".join(lines) + "\n")
    assert error(read_trc, path) == f"{path}: line 8: 9 cells, expected 8 (Frame#, Time and 3 per marker for 2 markers)"


def test_trc_not_trc(tmp_path):
    (tmp_path / "t.trc").write_text("hello\n")
    assert error(read_trc, tmp_path / "t.trc").endswith(
        "not a TRC file (line 1 must start with PathFileType, then 4 header lines)"
    )


# ---------------------------------------------------------------------------------------------- labels CSV
SHAPES = ["jawOpen", "eyeBlinkLeft"]
TAKES = {"happy": 10, "sad": 5}


def labels_file(tmp_path: Path, *rows: str, header: str = "take,frame,split,eyeBlinkLeft,jawOpen") -> Path:
    path = tmp_path / "labels.csv"
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def test_labels_good_any_column_order_and_clamped(tmp_path):
    path = labels_file(tmp_path, "happy,3,train,0.5,1.02", "sad,0,test,-0.01,0.25")
    labels = read_labels(path, TAKES, SHAPES)
    assert list(labels.columns) == ["take", "frame", "split", "jawOpen", "eyeBlinkLeft"]
    assert labels["jawOpen"].tolist() == [1.0, 0.25] and labels["eyeBlinkLeft"].tolist() == [0.5, 0.0]
    assert labels["frame"].dtype.kind == "i"


@pytest.mark.parametrize(
    "rows, header, problem",
    [
        (["angry,3,train,0.5,0.5"], None, "line 2: unknown take 'angry'"),
        (
            ["happy,3,train,0.5,0.5", "sad,5,train,0.5,0.5"],
            None,
            "line 3: frame 5 out of range for take 'sad' (5 frames, counted from 0)",
        ),
        (
            ["happy,3,train,0.5,0.5,0.1"],
            "take,frame,split,eyeBlinkLeft,jawOpen,tongueOut",
            "unknown blendshapes: tongueOut",
        ),
        (["happy,3,train,0.5,0.5,0.5"], "take,frame,split,eyeBlinkLeft,jawOpen,jawOpen", "duplicate columns: jawOpen"),
        (["happy,3,train,0.5,wide"], None, "line 2, column 'jawOpen': 'wide' is not a number"),
        (["happy,3,train,NaN,0.5"], None, "line 2, column 'eyeBlinkLeft': 'NaN' is not a finite weight"),
        (["happy,3,train,,0.5"], None, "line 2, column 'eyeBlinkLeft': missing weight"),
        (["happy,3,train,0.5,3.0"], None, "line 2, column 'jawOpen': weight 3 is outside [0, 1]"),
        (["happy,3,holdout,0.5,0.5"], None, "line 2: unknown split 'holdout' (use train, val or test)"),
        (
            ["happy,3,train,0.5,0.5", "happy,3,val,0.1,0.1"],
            None,
            "line 3: frame 3 of take 'happy' is already labelled on line 2",
        ),
        (["happy,3,train,0.5"], None, "line 2: 4 cells, the header has 5"),
        (["happy,3,train,0.5"], "take,frame,split,eyeBlinkLeft", "missing blendshape columns: jawOpen"),
    ],
)
def test_labels_bad(tmp_path, rows, header, problem):
    path = labels_file(tmp_path, *rows, **({"header": header} if header else {}))
    assert error(read_labels, path, TAKES, SHAPES) == f"{path}: {problem}"


# ---------------------------------------------------------------------------------------------- folders
@pytest.fixture
def folder(tmp_path) -> Path:
    return save_session(small_session(), tmp_path / "s")


def edit_layout(folder: Path, edit) -> Path:
    path = folder / "session.yaml"
    layout = yaml.safe_load(path.read_text())
    edit(layout)
    path.write_text(yaml.safe_dump(layout, sort_keys=False))
    return path


def test_yaml_unknown_marker(folder):
    path = edit_layout(folder, lambda y: y["markers"].update(Ghost="top"))
    assert error(load_session, folder) == f"{path}: marker 'Ghost' is in no take"


def test_yaml_empty_region(folder):
    path = edit_layout(folder, lambda y: y["shapes"].update(frown="chin"))
    assert error(load_session, folder) == f"{path}: region 'chin' has blendshapes but no markers"
    path = edit_layout(folder, lambda y: y["shapes"].update(frown="top", smile="top"))
    assert error(load_session, folder) == f"{path}: region 'bottom' has markers but no blendshapes"


def test_take_missing_a_marker(folder):
    take = folder / "takes" / "a_take.c3d"
    labels, positions, rate, _ = read_c3d(take)
    write_c3d(take, labels[:3] + labels[4:], np.delete(positions, 3, axis=1), rate)
    assert error(load_session, folder) == f"{take}: missing marker 'mk3' named in session.yaml"


def test_fewer_than_three_rigid_markers(folder):
    path = edit_layout(folder, lambda y: y["markers"].update(mk2="top"))
    assert error(load_session, folder) == (
        f"{path}: needs at least 3 markers in region 'rigid' for stabilisation, has 2"
    )


def test_yaml_unknown_key(folder):
    path = edit_layout(folder, lambda y: y.update(fps=120))
    assert error(load_session, folder).startswith(f"{path}: unknown key 'fps'")


def test_labels_in_folder_name_the_csv(folder):
    labels = pd.read_csv(folder / "labels.csv")
    labels.loc[0, "take"] = "missing_take"
    labels.to_csv(folder / "labels.csv", index=False)
    assert error(load_session, folder) == f"{folder / 'labels.csv'}: line 2: unknown take 'missing_take'"


def test_missing_folder(tmp_path):
    assert error(load_session, tmp_path / "nope") == f"{tmp_path / 'nope'}: session folder not found"


# ---------------------------------------------------------------------------------------------- fuzz
FUZZ = settings(
    max_examples=100, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@pytest.fixture(scope="module")
def samples(tmp_path_factory) -> dict[str, bytes]:
    root = tmp_path_factory.mktemp("samples")
    positions = np.random.default_rng(0).normal(0, 100, (8, 3, 3))
    positions[2, 1] = np.nan
    write_c3d(root / "t.c3d", ["a", "b", "c"], positions, 120.0)
    write_trc(root / "t.trc", ["a", "b", "c"], positions, 120.0)
    labels_file(root, "happy,3,train,0.5,0.5", "sad,1,val,0.1,0.9")
    return {s: (root / f"t.{s}" if s != "csv" else root / "labels.csv").read_bytes() for s in ("c3d", "trc", "csv")}


def readers():
    return {"c3d": read_c3d, "trc": read_trc, "csv": lambda p: read_labels(p, TAKES, SHAPES)}


def mutate(data: bytes, edits: list[tuple[int, int]], cut: int | None) -> bytes:
    out = bytearray(data)
    for pos, value in edits:
        out[pos % len(out)] = value
    return bytes(out[:cut] if cut is not None else out)


@FUZZ
@given(kind=st.sampled_from(["c3d", "trc", "csv"]), data=st.binary(max_size=2048))
def test_fuzz_random_bytes(tmp_path, kind, data):
    path = tmp_path / f"fuzz.{kind}"
    path.write_bytes(data)
    try:
        readers()[kind](path)
    except RetargetError:
        pass


@FUZZ
@given(
    kind=st.sampled_from(["c3d", "trc", "csv"]),
    edits=st.lists(st.tuples(st.integers(0, 4000), st.integers(0, 255)), min_size=1, max_size=8),
    cut=st.none() | st.integers(0, 4000),
)
def test_fuzz_mutated_files(tmp_path, samples, kind, edits, cut):
    path = tmp_path / f"fuzz.{kind}"
    path.write_bytes(mutate(samples[kind], edits, cut))
    try:
        readers()[kind](path)
    except RetargetError:
        pass


def test_c3d_shorter_than_header(tmp_path):
    path = valid_c3d(tmp_path / "t.c3d")
    path.write_bytes(path.read_bytes()[:300])
    assert error(read_c3d, path) == f"{path}: truncated C3D file (300 bytes, shorter than the 512-byte header)"
