"""Bounded resources for every input: each hostile input below runs in a fresh process under a memory cap and a
time cap (tests/capped.py) and must end in one RetargetError line. Before, each of them ran for minutes,
reached gigabytes or blocked forever."""

from __future__ import annotations

import json
import os
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from capped import run_capped

from retarget_lab.io import save_session
from retarget_lab.io.model_files import save_retargeter

SETUP = (
    "from retarget_lab.errors import RetargetError\n"
    "from retarget_lab.io import load_session\n"
    "from retarget_lab.io.model_files import load_retargeter\n"
)
LOAD = "try:\n    {call}\n    print('loaded')\nexcept RetargetError as err:\n    print(err)\n"


def capped_load(call: str, memory_gb: float = 0.5, seconds: float = 60) -> str:
    proc = run_capped(LOAD.format(call=call), memory_gb=memory_gb, seconds=seconds, setup=SETUP)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.splitlines()
    assert len(lines) == 1, proc.stdout[-2000:]
    return lines[0]


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    from helpers import compact_session

    return save_session(compact_session(), tmp_path_factory.mktemp("bounded") / "session")


@pytest.fixture
def copy(folder, tmp_path) -> Path:
    return Path(shutil.copytree(folder, tmp_path / "s"))


@pytest.mark.slow
@pytest.mark.parametrize("extra", [100_000, 60])
def test_labels_with_many_extra_columns_is_bounded_and_names_a_few(copy, extra: int) -> None:
    """100 000 extra columns are refused by the file's size before it is read (they used to run for more than
    90 s); a few dozen still reach the header check, which names three of them."""
    labels = copy / "labels.csv"
    lines = labels.read_text().splitlines()
    lines[0] += ",x" * extra
    lines[1:] = [row + ",0" * extra for row in lines[1:]]
    labels.write_text("\n".join(lines) + "\n")
    message = capped_load(f"load_session({str(copy)!r})", memory_gb=0.3, seconds=10)
    what = "a labels file (take, frame, split and the session's 51 blendshapes, a row per frame)"
    if extra > 1000:
        assert message.startswith(f"{labels}: is {labels.stat().st_size} bytes; {what} of 338 rows fits in ")
        return
    assert message == f"{labels}: duplicate columns: x"
    lines[0] = lines[0].split(",x")[0] + "".join(f",u{i}" for i in range(extra))
    labels.write_text("\n".join(lines) + "\n")
    message = capped_load(f"load_session({str(copy)!r})", seconds=30)
    assert message == f"{labels}: unknown blendshapes: u0, u1, u2 and {extra - 3} more"


@pytest.mark.parametrize("more", [1, 10_000])
def test_labels_with_more_rows_than_frames_is_refused(copy, more: int) -> None:
    from retarget_lab.errors import RetargetError
    from retarget_lab.io import load_session

    labels = copy / "labels.csv"
    lines = labels.read_text().splitlines()
    frames = 338  # the takes' frames: each can be labelled once
    lines += [lines[1]] * (frames - len(lines) + 1 + more)
    labels.write_text("\n".join(lines) + "\n")
    with pytest.raises(RetargetError) as err:
        load_session(copy)
    what = "a labels file (take, frame, split and the session's 51 blendshapes, a row per frame)"
    assert str(err.value).startswith(f"{labels}: ")
    assert err.value.problem.startswith(f"is {labels.stat().st_size} bytes; {what} of {frames} rows fits in ") or (
        err.value.problem == f"has more than {frames} rows; {what} has at most {frames}"
    )


@pytest.mark.slow
def test_a_yaml_alias_bomb_is_refused(copy) -> None:
    layout = copy / "session.yaml"
    bomb = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    bomb += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 10)]
    layout.write_text(layout.read_text() + "meta:\n" + "\n".join("  " + b for b in bomb) + "\n")
    message = capped_load(f"load_session({str(copy)!r})", memory_gb=0.5, seconds=20)
    line = layout.read_text().splitlines().index("  " + bomb[0]) + 1
    assert message == f"{layout}: anchors and aliases (&name, *name) are not allowed (line {line})"


def test_duplicate_keys_in_session_yaml_are_refused(copy) -> None:
    layout = copy / "session.yaml"
    text = layout.read_text()
    layout.write_text(text + "rate: 60.0\n")
    with pytest.raises(Exception) as err:
        from retarget_lab.io import load_session

        load_session(copy)
    n = len(text.splitlines()) + 1
    assert str(err.value) == f"{layout}: duplicate key 'rate' (line {n})"


def assert_fifo_and_device_refused(folder, path) -> None:
    """`path` in session `folder` as a FIFO, then as a link to /dev/zero: one line at once, not a hang or a read
    without end."""
    path.unlink()
    os.mkfifo(path)
    message = capped_load(f"load_session({str(folder)!r})", seconds=20)
    assert message == f"{path}: not a regular file (a FIFO, socket or device); refused"
    path.unlink()
    path.symlink_to("/dev/zero")
    assert capped_load(f"load_session({str(folder)!r})", seconds=20) == message


@pytest.mark.slow
@pytest.mark.parametrize("name", ["labels.csv", "session.yaml", "takes/neutral.c3d"])
def test_a_fifo_or_a_device_is_refused_at_once(copy, name: str) -> None:
    assert_fifo_and_device_refused(copy, copy / name)


@pytest.fixture(scope="module")
def model(tmp_path_factory, embedded_session) -> Path:
    from retarget_lab.experiments.run import run_experiment

    rt = run_experiment(embedded_session, model={"name": "rbfn", "shape_search": False}).retargeter
    return save_retargeter(rt, tmp_path_factory.mktemp("model") / "model")


@pytest.mark.slow
def test_an_undeclared_npz_member_is_never_decompressed(model, tmp_path) -> None:
    """A ~1 MB arrays.npz with an undeclared 1 GiB member: refused from the archive's listing."""
    folder = Path(shutil.copytree(model, tmp_path / "m"))
    with zipfile.ZipFile(folder / "arrays.npz", "a", compression=zipfile.ZIP_DEFLATED) as z:
        with z.open("junk.npy", "w", force_zip64=True) as f:
            np.lib.format.write_array_header_1_0(f, {"descr": "|u1", "fortran_order": False, "shape": (1 << 30,)})
            block = bytes(1 << 24)
            for _ in range(64):
                f.write(block)
    assert (folder / "arrays.npz").stat().st_size < 8 << 20
    message = capped_load(f"load_retargeter({str(folder)!r})", memory_gb=0.5, seconds=30)
    assert message == f"{folder / 'arrays.npz'}: holds arrays model.json does not declare: junk"


@pytest.mark.slow
def test_a_declared_member_larger_than_declared_is_refused(model, tmp_path) -> None:
    folder = Path(shutil.copytree(model, tmp_path / "m"))
    manifest = json.loads((folder / "model.json").read_text())
    name = next(iter(manifest["arrays"]))
    with np.load(folder / "arrays.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays[name] = np.zeros(10_000_000)
    np.savez_compressed(folder / "arrays.npz", **arrays)
    message = capped_load(f"load_retargeter({str(folder)!r})", seconds=30)
    assert message.startswith(f"{folder / 'arrays.npz'}: array {name!r} is ") and "more than its declared" in message


@pytest.mark.slow
def test_deeply_nested_model_json_is_one_line(model, tmp_path) -> None:
    folder = Path(shutil.copytree(model, tmp_path / "m"))
    (folder / "model.json").write_text("[" * 1_000_000 + "]" * 1_000_000)
    message = capped_load(f"load_retargeter({str(folder)!r})", seconds=30)
    assert message == f"{folder / 'model.json'}: not a model file (JSON nested too deeply)"


# ---------------------------------------------------------------------------------------------- truth/<take>.csv
def _with_truth(folder: Path) -> tuple[Path, list[str], int]:
    """Give the folder's first take a truth file (zeros); (its path, the shape names, the take's frame count)."""
    from retarget_lab.io import load_session

    session = load_session(folder)
    take, n = next((t, len(a)) for t, a in session.takes.items())
    path = folder / "truth" / f"{take}.csv"
    path.parent.mkdir(exist_ok=True)
    rows = ["frame," + ",".join(session.shape_names)]
    rows += [f"{f}," + ",".join(["0"] * len(session.shape_names)) for f in range(n)]
    path.write_text("\n".join(rows) + "\n")
    assert len(load_session(folder).meta["truth"][take]) == n
    return path, session.shape_names, n


@pytest.mark.slow
def test_a_truth_fifo_or_device_is_refused_at_once(copy) -> None:
    """Before, a FIFO as truth/<take>.csv hung the run and a link to /dev/zero read 22 GB."""
    path, _, _ = _with_truth(copy)
    assert_fifo_and_device_refused(copy, path)


@pytest.mark.slow
@pytest.mark.parametrize("extra", [100_000, 2_000])
def test_a_truth_file_far_wider_than_its_shapes_is_refused_unparsed(copy, extra: int) -> None:
    """Before, 100 000 columns cost 24 s and 2.9 GB; the width is bounded by the session's blendshapes."""
    path, shapes, n = _with_truth(copy)
    lines = path.read_text().splitlines()
    lines[0] += "".join(f",u{i}" for i in range(extra))
    lines[1:] = [row + ",0" * extra for row in lines[1:]]
    path.write_text("\n".join(lines) + "\n")
    message = capped_load(f"load_session({str(copy)!r})", memory_gb=0.3, seconds=10)
    assert message.startswith(f"{path}: ")
    what = f"a truth file (frame, split and the session's {len(shapes)} blendshapes, a row per frame)"
    if extra == 2_000:  # within the byte bound: refused by its width, before a row is parsed
        assert message == f"{path}: has {len(shapes) + 1 + extra} columns; {what} has {len(shapes) + 2}"
    else:  # refused by its size alone, before it is read
        assert message.startswith(f"{path}: is {path.stat().st_size} bytes; {what} of {n} rows fits in ")


def test_a_truth_file_a_little_wider_names_the_columns(copy) -> None:
    from retarget_lab.errors import RetargetError
    from retarget_lab.io import load_session

    path, shapes, n = _with_truth(copy)
    lines = path.read_text().splitlines()
    lines[0] += ",extra1,extra2"
    lines[1:] = [row + ",0,0" for row in lines[1:]]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(RetargetError) as err:
        load_session(copy)
    assert str(err.value) == f"{path}: unknown columns: extra1, extra2"


@pytest.mark.parametrize("more", [1, 1000, 100_000])
def test_a_truth_file_longer_than_its_take_is_refused(copy, more: int) -> None:
    from retarget_lab.errors import RetargetError
    from retarget_lab.io import load_session

    path, shapes, n = _with_truth(copy)
    what = f"(frame, split and the session's {len(shapes)} blendshapes, a row per frame)"
    zeros = "," + ",".join(["0"] * len(shapes))
    with path.open("a") as f:
        f.write("".join(f"{n + i}{zeros}\n" for i in range(more)))
    with pytest.raises(RetargetError) as err:
        load_session(copy)
    assert str(err.value).startswith(f"{path}: ")
    if more <= 1000:  # within the byte bound: the parse stops at the first row too many
        assert str(err.value).endswith(f"has more than {n} rows; a truth file {what} has at most {n}")
    else:  # bytes enough to be refused by its size before it is read
        assert f"bytes; a truth file {what} of {n} rows fits in " in str(err.value)


@pytest.mark.parametrize("text", ["8_4", "+5", "\u0665", "0x1", "1.0", "5e0"])
def test_a_truth_frame_number_python_reads_is_refused(copy, text: str) -> None:
    from retarget_lab.errors import RetargetError
    from retarget_lab.io import load_session

    path, _, n = _with_truth(copy)
    lines = path.read_text().splitlines()
    lines[6] = text + lines[6][len("5") :]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(RetargetError) as err:
        load_session(copy)
    assert str(err.value) == f"{path}: must have one row per frame, frames 0..{n - 1} in order ({n} rows)"


@pytest.mark.parametrize(
    "text, problem",
    [("1_0", "non-numeric"), ("nan", "empty or non-finite"), ("", "empty or non-finite"), ("\u0660.5", "non-numeric")],
)
def test_a_truth_weight_python_reads_is_refused(copy, text: str, problem: str) -> None:
    from retarget_lab.errors import RetargetError
    from retarget_lab.io import load_session

    path, _, _ = _with_truth(copy)
    lines = path.read_text().splitlines()
    cells = lines[3].split(",")
    cells[2] = text
    lines[3] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(RetargetError) as err:
        load_session(copy)
    assert str(err.value) == f"{path}: {problem} weight on line 4"


# ---------------------------------------------------------------------------------------------- storages
@pytest.mark.parametrize("kind", ["journal.log", "journal:prefixed.journal", "sqlite:///optuna.db"])
@pytest.mark.parametrize("what", ["fifo", "device", "folder"])
def test_a_storage_that_is_not_a_regular_file_is_refused(tmp_path, kind: str, what: str) -> None:
    """Optuna's journal backend opens its file for appending (a FIFO blocks there) and SQLite would open a device."""
    prefix, _, name = kind.rpartition(":") if kind.startswith("journal:") else ("", "", kind)
    if kind.startswith("sqlite:///"):
        prefix, name = "sqlite:///", kind[len("sqlite:///") :]
    path = tmp_path / name
    if what == "fifo":
        os.mkfifo(path)
    elif what == "device":
        path.symlink_to("/dev/zero")
    else:
        path.mkdir()
    url = f"{prefix}{':' if prefix == 'journal' else ''}{path}"
    code = (
        "from retarget_lab.sweep.trial import open_storage\n"
        f"try:\n    open_storage({url!r})\n    print('opened')\nexcept RetargetError as err:\n    print(err)\n"
    )
    proc = run_capped(code, memory_gb=0.5, seconds=15, setup="from retarget_lab.errors import RetargetError\n")
    assert proc.returncode == 0, proc.stderr[-2000:]
    problem = (
        "is a directory, not a file" if what == "folder" else "not a regular file (a FIFO, socket or device); refused"
    )
    assert proc.stdout.strip() == f"{path}: {problem}"
