"""The packed real-rig benchmark (retarget_lab.data.rig_asset): it ships with the package, reproduces the shared OBJ rig
and Live Link Face CSV it was packed from, and `data=rig` / `--rig ict` run without any shared data."""

import numpy as np
import pandas as pd
import pytest
from helpers import SHARED_DATA, run_cli

from retarget_lab.data.rig import load_obj_rig
from retarget_lab.data.rig_asset import RIG_FILE, TAKE_FILE, asset_path, load_packed_rig, load_packed_take, pack_rig
from retarget_lab.data.rig_session import load_rig_session
from retarget_lab.errors import RetargetError
from retarget_lab.io.live_link import read_livelinkface
from retarget_lab.pipeline.naming import ARKIT_52

needs_shared = pytest.mark.skipif(
    not (SHARED_DATA / "ict-facekit").is_dir(), reason=f"shared OBJ data not found at {SHARED_DATA}"
)


def test_asset_is_compact_and_carries_its_licences():
    sizes = [asset_path(name).stat().st_size for name in (RIG_FILE, TAKE_FILE)]
    assert sum(sizes) < 5e6, sizes
    for name, holder in (
        ("ict-facekit", "USC Institute for Creative Technologies"),
        ("livelinkface", "Alexandre Donciu-Julin"),
    ):
        text = asset_path(f"LICENSE.{name}").read_text()
        assert "MIT License" in text and holder in text
    provenance = asset_path("README.md").read_text()
    assert "python -m retarget_lab.data.rig_asset" in provenance and "sha256" in provenance


def test_packed_rig_without_shared_data():
    rig = load_packed_rig()
    assert rig.neutral.shape == (11248, 3) and rig.deltas.shape == (53, 11248, 3)
    assert rig.identities.shape == (5, 11248, 3) and len(rig.faces) == 11144
    assert rig.name == "ict-facekit" and len(rig.meta["landmarks"]) == 68 and rig.meta["rigid_vertices"]
    assert np.abs(rig.deltas[rig.shape_names.index("jawOpen")]).max() > 1.0  # cm: jawOpen moves the chin


def test_packed_take_without_shared_data():
    times, weights = load_packed_take()
    assert weights.shape == (4030, 52) and list(weights.columns) == ARKIT_52
    assert times[0] == 0.0 and (np.diff(times) > 0).all()
    assert 0.0 <= weights.to_numpy().min() and weights.to_numpy().max() <= 1.0


def test_unknown_packed_names():
    with pytest.raises(RetargetError, match="^data.rig: no packed rig 'metahuman'"):
        load_packed_rig("metahuman")
    with pytest.raises(RetargetError, match="^data.curves: no packed take 'x'"):
        load_packed_take("x")


@needs_shared
def test_packed_rig_reproduces_the_obj_rig():
    obj = load_obj_rig(SHARED_DATA / "ict-facekit")
    rig = load_packed_rig()
    assert rig.shape_names == obj.shape_names and rig.faces == obj.faces
    assert {k: rig.meta[k] for k in ("landmarks", "rigid_vertices", "identity_files")} == {
        k: obj.meta[k] for k in ("landmarks", "rigid_vertices", "identity_files")
    }
    # vertex positions of every shape and identity mode, to float32 precision (in fact they are exact)
    tol = np.finfo(np.float32).eps * np.abs(obj.neutral).max()
    for packed, raw in (
        (rig.neutral, obj.neutral),
        (rig.neutral + rig.deltas, obj.neutral + obj.deltas),
        (rig.neutral + rig.identities, obj.neutral + obj.identities),
    ):
        assert packed.shape == raw.shape
        assert np.abs(packed - raw).max() <= tol


@needs_shared
def test_packed_take_reproduces_the_csv():
    times, weights = read_livelinkface(SHARED_DATA / "livelinkface" / "alex_rom_3.csv")
    packed_times, packed = load_packed_take()
    np.testing.assert_array_equal(packed_times, times)
    pd.testing.assert_frame_equal(packed, weights)


@pytest.mark.slow
@needs_shared
def test_packing_is_reproducible(tmp_path):
    """The committed asset is what the committed packer makes of the shared files, array for array (the bytes too
    where numpy and zlib are the versions that packed it)."""
    pack_rig(SHARED_DATA / "ict-facekit", tmp_path / RIG_FILE)
    with np.load(tmp_path / RIG_FILE) as fresh, np.load(asset_path(RIG_FILE)) as committed:
        assert sorted(fresh.files) == sorted(committed.files)
        for key in committed.files:
            assert fresh[key].dtype == committed[key].dtype and np.array_equal(fresh[key], committed[key]), key


@pytest.mark.slow
@needs_shared
def test_packed_session_equals_the_obj_session():
    packed = load_rig_session("ict", "alex_rom_3", seed=0, gap_rate=0.5)
    raw = load_rig_session(
        SHARED_DATA / "ict-facekit", SHARED_DATA / "livelinkface" / "alex_rom_3.csv", seed=0, gap_rate=0.5
    )
    assert packed.name == raw.name and list(packed.takes) == list(raw.takes)
    for take in raw.takes:
        np.testing.assert_array_equal(packed.takes[take], raw.takes[take])
    pd.testing.assert_frame_equal(packed.labels, raw.labels)


@pytest.mark.slow
def test_data_rig_runs_with_no_shared_data(tmp_path):
    """`retarget-lab data=rig` from a folder with no ../shared beside it: the packed data is all it needs."""
    cwd = tmp_path / "work"
    cwd.mkdir()
    done = run_cli("retarget-lab", "data=rig", "hydra.run.dir=run", cwd=cwd, env={"RETARGET_LAB_SHARED": str(tmp_path)})
    assert done.returncode == 0, done.stderr
    assert "rbfn on 'rig-ict-facekit-0'" in done.stdout + done.stderr
    assert (cwd / "run" / "metrics.json").is_file()
