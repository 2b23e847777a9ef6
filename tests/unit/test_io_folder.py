"""Capture-session folders: export then import gives back the same session; layout and take checks."""

import numpy as np
import pandas as pd
import pytest
import yaml
from helpers import ROOT, small_session

from retarget_lab.errors import RetargetError
from retarget_lab.io import load_session, read_c3d, save_session, write_c3d, write_trc
from retarget_lab.pipeline.session import CaptureSession

FLOAT32 = 2.0**-24  # C3D stores float32: relative error at most half an ulp


def assert_same(a: CaptureSession, b: CaptureSession) -> None:
    assert a.layout == b.layout
    assert (a.rate, a.units, a.name) == (b.rate, b.units, b.name)
    assert list(a.takes) == list(b.takes)
    for take in a.takes:
        np.testing.assert_array_equal(np.isnan(a.takes[take]), np.isnan(b.takes[take]))
        np.testing.assert_allclose(b.takes[take], a.takes[take], rtol=FLOAT32, atol=0)
    pd.testing.assert_frame_equal(a.labels.reset_index(drop=True), b.labels.reset_index(drop=True))


def test_small_round_trip(tmp_path):
    session = small_session()
    save_session(session, tmp_path / "s")
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == ["labels.csv", "session.yaml", "takes"]
    assert_same(session, load_session(tmp_path / "s"))


@pytest.mark.slow
def test_embedded_round_trip(embedded_session, tmp_path):
    save_session(embedded_session, tmp_path / "embedded")
    assert_same(embedded_session, load_session(tmp_path / "embedded"))


def test_refuses_non_empty_folder_unless_overwrite(tmp_path):
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "notes.txt").write_text("mine")
    with pytest.raises(RetargetError, match="folder is not empty"):
        save_session(small_session(), tmp_path / "s")
    save_session(small_session(), tmp_path / "s", overwrite=True)
    session = small_session()
    session.takes = {"a_take": session.takes["a_take"]}
    session.labels = session.labels[session.labels["take"] == "a_take"].assign(split="train")
    save_session(session, tmp_path / "s", overwrite=True)  # the stale take file goes
    assert [p.name for p in (tmp_path / "s" / "takes").iterdir()] == ["a_take.c3d"]
    assert (tmp_path / "s" / "notes.txt").read_text() == "mine"
    assert_same(session, load_session(tmp_path / "s"))


def test_markers_reordered_by_label_extra_markers_ignored(tmp_path):
    session = small_session()
    save_session(session, tmp_path / "s")
    labels, positions, rate, units = read_c3d(tmp_path / "s" / "takes" / "a_take.c3d")
    order = [4, 0, 6, 2, 1, 5, 3]
    extra = np.ones((len(positions), 1, 3))
    write_c3d(
        tmp_path / "s" / "takes" / "a_take.c3d",
        [labels[i] for i in order] + ["spare"],
        np.concatenate([positions[:, order], extra], axis=1),
        rate,
        units,
    )
    assert_same(session, load_session(tmp_path / "s"))


def test_trc_take_in_other_units(tmp_path):
    session = small_session()
    save_session(session, tmp_path / "s")
    (tmp_path / "s" / "takes" / "a_take.c3d").unlink()
    write_trc(
        tmp_path / "s" / "takes" / "a_take.trc",
        session.marker_names,
        session.takes["a_take"] / 1000,
        session.rate,
        units="m",
    )
    loaded = load_session(tmp_path / "s")
    np.testing.assert_allclose(loaded.takes["a_take"], session.takes["a_take"], rtol=1e-12)
    assert loaded.units == "mm"


def test_layout_yaml_is_plain(tmp_path):
    save_session(small_session(), tmp_path / "s")
    layout = yaml.safe_load((tmp_path / "s" / "session.yaml").read_text())
    assert layout["markers"]["mk0"] == "rigid" and layout["shapes"]["blink_L"] == "top"
    assert layout["rate"] == 90.0 and layout["takes"] == ["b_take", "a_take"]


def test_rate_mismatch(tmp_path):
    session = small_session()
    save_session(session, tmp_path / "s")
    take = tmp_path / "s" / "takes" / "a_take.c3d"
    write_c3d(take, session.marker_names, session.takes["a_take"], rate=100.0)
    with pytest.raises(RetargetError) as err:
        load_session(tmp_path / "s")
    assert str(err.value) == f"{take}: rate 100 Hz differs from the session rate 90 Hz"


def test_data_config_loads_a_folder(tmp_path):
    from omegaconf import OmegaConf

    from retarget_lab.cli.app import load_data

    save_session(small_session(), tmp_path / "s")
    cfg = OmegaConf.load(ROOT / "conf" / "data" / "session.yaml")
    with pytest.raises(RetargetError, match="^data.path: set the session folder"):
        load_data(cfg)
    cfg.path = str(tmp_path / "s")
    assert load_data(cfg).name == "tiny"


@pytest.mark.slow
def test_export_command(tmp_path, capsys):
    from retarget_lab.cli.export_session import main

    main([str(tmp_path / "out"), "--seed", "1"])
    assert capsys.readouterr().out.startswith("wrote ")
    session = load_session(tmp_path / "out")
    assert session.meta["knobs"]["seed"] == 1
    with pytest.raises(SystemExit) as exit_:
        main([str(tmp_path / "out")])
    assert exit_.value.code == 2
    assert "folder is not empty" in capsys.readouterr().err
    main([str(tmp_path / "out"), "--overwrite"])


@pytest.mark.slow
def test_cli_trains_on_exported_folder_as_on_embedded(embedded_session, tmp_path):
    import json

    from helpers import run_cli

    save_session(embedded_session, tmp_path / "session")
    runs = {}
    for name, args in {"embedded": [], "folder": ["data=session", f"data.path={tmp_path / 'session'}"]}.items():
        proc = run_cli("retarget-lab", *args, f"hydra.run.dir={tmp_path / name}")
        assert proc.returncode == 0, proc.stderr[-2000:]
        runs[name] = json.loads((tmp_path / name / "metrics.json").read_text())
    # the same data to float32 precision; the RBF shape search may pick a marginally different epsilon
    assert runs["folder"]["objective"] == pytest.approx(runs["embedded"]["objective"], rel=0.02)
    assert runs["folder"]["mse"]["test"]["overall"] == pytest.approx(
        runs["embedded"]["mse"]["test"]["overall"], rel=0.02
    )


def test_cli_bad_folder_is_one_line_exit_2(tmp_path):
    from helpers import run_cli

    save_session(small_session(), tmp_path / "s")
    take = tmp_path / "s" / "takes" / "a_take.c3d"
    take.write_bytes(b"\x02\x50" + b"\x00" * 100)
    proc = run_cli("retarget-lab", "data=session", f"data.path={tmp_path / 's'}", f"hydra.run.dir={tmp_path / 'run'}")
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"error: {take}: truncated C3D file (102 bytes, shorter than the 512-byte header)"
