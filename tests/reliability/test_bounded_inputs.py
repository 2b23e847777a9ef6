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
def test_labels_with_100k_duplicate_columns_is_linear_and_names_a_few(copy) -> None:
    labels = copy / "labels.csv"
    lines = labels.read_text().splitlines()
    lines[0] += ",x" * 100_000
    lines[1:] = [row + ",0" * 100_000 for row in lines[1:]]
    labels.write_text("\n".join(lines) + "\n")
    message = capped_load(f"load_session({str(copy)!r})", seconds=30)
    assert message == f"{labels}: duplicate columns: x"
    lines[0] = lines[0].split(",x")[0] + "".join(f",u{i}" for i in range(100_000))
    labels.write_text("\n".join(lines) + "\n")
    message = capped_load(f"load_session({str(copy)!r})", seconds=30)
    assert message == f"{labels}: unknown blendshapes: u0, u1, u2 and 99997 more"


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


@pytest.mark.slow
@pytest.mark.parametrize("name", ["labels.csv", "session.yaml", "takes/neutral.c3d"])
def test_a_fifo_or_a_device_is_refused_at_once(copy, name: str) -> None:
    path = copy / name
    path.unlink()
    os.mkfifo(path)
    message = capped_load(f"load_session({str(copy)!r})", seconds=20)
    assert message == f"{path}: not a regular file (a FIFO, socket or device); refused"
    path.unlink()
    path.symlink_to("/dev/zero")
    assert capped_load(f"load_session({str(copy)!r})", seconds=20) == message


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
