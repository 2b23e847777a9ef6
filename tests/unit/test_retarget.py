"""Retargeting takes: gap filling, label matching, occlusion flags, filters, writers and the CLI."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from helpers import ROOT

from retarget_lab.cli.retarget import main
from retarget_lab.errors import RetargetError
from retarget_lab.inference.gaps import fill_gaps, max_gap_frames
from retarget_lab.inference.retarget import BLENDER_SCRIPT, retarget_take, runs, weights_table, write_take
from retarget_lab.io.model_files import save_retargeter

RIGID_COLUMNS = ["rigid_residual_mm", "rigid_dropped"]  # the rigid fit of every frame, after the flags


@pytest.fixture(scope="module")
def rt(embedded_session):
    from retarget_lab.experiments.run import run_experiment

    return run_experiment(embedded_session, model={"name": "rbfn"}, preprocess={}).retargeter


@pytest.fixture(scope="module")
def model_dir(rt, tmp_path_factory):
    return save_retargeter(rt, tmp_path_factory.mktemp("saved") / "model", meta={"units": "mm"})


def take(session, name="monologue"):
    return session.takes[name].copy(), list(session.marker_names), session.rate


# ---------------------------------------------------------------------------------------------- gaps
def linear_take(T=60, M=4):
    t = np.arange(T, dtype=float)[:, None, None]
    return 2.0 * t + np.arange(M)[None, :, None] * np.array([1.0, -3.0, 0.5]) + 7.0


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_short_interior_gaps_are_filled_exactly_on_a_linear_signal(method):
    truth = linear_take()
    x = truth.copy()
    x[10:15, 0] = np.nan  # 5 frames
    x[30:42, 1] = np.nan  # 12 frames: exactly max_gap
    x[20, 2, 1] = np.nan  # one coordinate missing counts as the sample missing
    filled, mask = fill_gaps(x, max_gap=12, method=method)
    expected = np.zeros(x.shape[:2], dtype=bool)
    expected[10:15, 0] = expected[30:42, 1] = expected[20, 2] = True
    assert np.array_equal(mask, expected)
    np.testing.assert_allclose(filled, truth, rtol=0, atol=1e-9)
    assert np.isnan(x[10, 0, 0])  # the input is untouched


def test_long_and_edge_gaps_stay_missing():
    x = linear_take()
    x[10:23, 0] = np.nan  # 13 frames > max_gap
    x[:3, 1] = np.nan  # start of the take
    x[55:, 2] = np.nan  # end of the take
    x[5:8, 3] = np.nan  # short interior gap: filled
    filled, mask = fill_gaps(x, max_gap=12, method="linear")
    assert np.isnan(filled[10:23, 0]).all() and np.isnan(filled[:3, 1]).all() and np.isnan(filled[55:, 2]).all()
    assert mask.sum() == 3 and mask[5:8, 3].all()
    assert np.array_equal(fill_gaps(x, max_gap=0)[0], x, equal_nan=True)


def test_cubic_fill_is_smooth_on_a_curve():
    t = np.arange(200) / 120.0
    x = np.stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * t), t], axis=1)[:, None, :].repeat(2, axis=1)
    gappy = x.copy()
    gappy[50:62, 0] = np.nan
    cubic = fill_gaps(gappy, 12, "cubic")[0]
    linear = fill_gaps(gappy, 12, "linear")[0]
    assert np.abs(cubic - x).max() < 0.02 * np.abs(linear - x).max()  # 6e-4 vs 0.06 for a 12-frame gap


def test_gap_length_in_seconds():
    assert max_gap_frames(0.1, 120) == 12 and max_gap_frames(0.1, 60) == 6 and max_gap_frames(0, 120) == 0
    with pytest.raises(RetargetError, match="max_gap"):
        max_gap_frames(-1, 120)
    with pytest.raises(RetargetError, match="unknown method"):
        fill_gaps(linear_take(), 12, "spline")


# ---------------------------------------------------------------------------------------------- retargeting
def test_retargeted_take_tracks_the_truth(rt, embedded_session):
    positions, labels, rate = take(embedded_session)
    result = retarget_take(rt, positions, labels, rate)
    truth = embedded_session.meta["truth"]["monologue"]
    assert result.weights.shape == truth.shape and result.n_frames == len(positions)
    np.testing.assert_allclose(result.time, np.arange(len(positions)) / rate)
    ok = np.isfinite(result.weights)
    assert ok.mean() > 0.9
    baseline = np.broadcast_to(embedded_session.labelled("train")[1].mean(axis=0), truth.shape)
    mse = np.mean((result.weights[ok] - truth[ok]) ** 2)
    assert mse < 0.5 * np.mean((baseline[ok] - truth[ok]) ** 2)
    assert result.filled.sum() > 0  # the embedded takes have short gaps
    assert ((result.weights >= 0) & (result.weights <= 1))[ok].all()  # clipped by default


def test_nan_exactly_where_flagged(rt, embedded_session):
    positions, labels, rate = take(embedded_session)
    result = retarget_take(rt, positions, labels, rate)
    assert result.flags["missing_lower"].any() and not result.flags["unstable"].any()
    for region in rt.regions:
        cols = rt.region_shapes_[region]
        flagged = result.flags["unstable"] | result.flags[f"missing_{region}"]
        assert np.array_equal(np.isnan(result.weights[:, cols]).any(axis=1), flagged)
        assert np.array_equal(np.isnan(result.weights[:, cols]).all(axis=1), flagged)


def test_unclipped_without_filling_is_the_pipeline_prediction(rt, embedded_session):
    positions, labels, rate = take(embedded_session, "happy")
    result = retarget_take(rt, positions, labels, rate, fill_max_gap_s=0, clip=False)
    assert np.array_equal(result.weights, rt.predict(positions), equal_nan=True)
    assert not result.filled.any()


def test_markers_are_matched_by_label(rt, embedded_session):
    positions, labels, rate = take(embedded_session, "happy")
    expected = retarget_take(rt, positions, labels, rate).weights
    order = np.random.default_rng(1).permutation(len(labels))
    shuffled = positions[:, order]
    extra = np.random.default_rng(2).normal(size=(len(positions), 1, 3))
    result = retarget_take(rt, np.concatenate([shuffled, extra], axis=1), [labels[i] for i in order] + ["Hat"], rate)
    assert np.array_equal(result.weights, expected, equal_nan=True)


def test_missing_marker_is_an_exact_error(rt, embedded_session):
    positions, labels, rate = take(embedded_session, "happy")
    keep = [i for i, m in enumerate(labels) if m != "LBrowMid"]
    with pytest.raises(RetargetError) as err:
        retarget_take(rt, positions[:, keep], [labels[i] for i in keep], rate, name="takes/happy.c3d")
    assert str(err.value) == "takes/happy.c3d: the take has no marker 'LBrowMid', which the model needs"


def test_duplicate_label_is_an_error(rt, embedded_session):
    positions, labels, rate = take(embedded_session, "happy")
    with pytest.raises(RetargetError, match="duplicate marker label 'Chin'"):
        retarget_take(rt, np.concatenate([positions, positions[:, -3:]], 1), labels + ["Chin", "x", "y"], rate)


def test_frames_with_two_rigid_markers_are_unstable(rt, embedded_session):
    positions, labels, rate = take(embedded_session, "anger")
    rigid = [labels.index(m) for m in embedded_session.rigid_markers]
    positions[100:140, rigid[2:]] = np.nan  # 40 frames (too long to fill) with only 2 rigid markers
    positions[300:340, rigid[3:]] = np.nan  # 3 visible rigid markers: still stabilised
    result = retarget_take(rt, positions, labels, rate)
    unstable = np.zeros(len(positions), dtype=bool)
    unstable[100:140] = True
    assert np.array_equal(result.flags["unstable"], unstable)
    assert np.isnan(result.weights[100:140]).all()
    assert np.isfinite(result.weights[300:340]).all()
    assert np.array_equal(np.isnan(result.weights).any(axis=1), result.flagged)


def test_smoothing_never_crosses_a_gap(rt, embedded_session):
    positions, labels, rate = take(embedded_session)
    raw = retarget_take(rt, positions, labels, rate, clip=False)
    smooth = retarget_take(rt, positions, labels, rate, smooth=6.0, clip=False)
    assert np.array_equal(np.isnan(raw.weights), np.isnan(smooth.weights))
    jitter = [np.nanmean(np.abs(np.diff(w, 2, axis=0))) for w in (raw.weights, smooth.weights)]
    assert jitter[1] < 0.5 * jitter[0]
    truth = embedded_session.meta["truth"]["monologue"]
    assert np.nanmean((smooth.weights - truth) ** 2) < np.nanmean((raw.weights - truth) ** 2)
    with pytest.raises(RetargetError, match="smooth"):
        retarget_take(rt, positions, labels, rate, smooth=80.0)


def test_runs():
    assert runs(np.array([1, 1, 0, 1, 0, 0, 1], dtype=bool)) == [(0, 2), (3, 4), (6, 7)]
    assert runs(np.zeros(3, dtype=bool)) == []


def test_an_eleven_second_clip_is_one_call(rt, embedded_session):
    """Its speed is benchmarks/retarget_clip.py's and benchmarks/retarget_checks.py's (ratios against a
    frame-by-frame loop and real time): a timed assertion here failed on a loaded machine."""
    positions, labels, rate = take(embedded_session)  # monologue: 11 s at 120 Hz
    assert len(positions) == 1320
    result = retarget_take(rt, positions, labels, rate)
    assert result.weights.shape == (1320, len(rt.layout.shape_names)) and result.seconds > 0


# ---------------------------------------------------------------------------------------------- writers
def test_csv_json_and_blender_script(rt, embedded_session, tmp_path):
    positions, labels, rate = take(embedded_session, "happy")
    result = retarget_take(rt, positions, labels, rate)
    written = write_take(result, tmp_path / "weights.csv")
    assert [p.name for p in written] == ["weights.csv", "weights.json", BLENDER_SCRIPT]

    table = pd.read_csv(tmp_path / "weights.csv")
    flags = ["unstable", "missing_upper", "missing_eyes", "missing_lower"]
    flags += ["implausible_upper", "implausible_eyes", "implausible_lower"]
    flags += ["extrapolated_upper", "extrapolated_eyes", "extrapolated_lower"]
    flags += ["pinned_upper", "pinned_eyes", "pinned_lower"]
    assert list(table.columns) == ["frame", "time", *embedded_session.shape_names, *flags, *RIGID_COLUMNS]
    assert len(table) == len(positions) and table["frame"].tolist() == list(range(len(positions)))
    np.testing.assert_allclose(table[embedded_session.shape_names].to_numpy(), result.weights, atol=5e-7)
    assert table["missing_lower"].sum() == result.flags["missing_lower"].sum()

    data = json.loads((tmp_path / "weights.json").read_text())
    assert data["rate"] == rate and data["shape_names"] == embedded_session.shape_names
    assert len(data["weights"]) == len(data["frames"]) == len(positions)
    lower = embedded_session.shape_names.index("jawOpen")
    missing = np.flatnonzero(result.flags["missing_lower"])[0]
    assert data["weights"][missing][lower] is None and data["flags"]["missing_lower"][missing] is True

    script = (tmp_path / BLENDER_SCRIPT).read_text()
    compile(script, BLENDER_SCRIPT, "exec")
    # what it does in Blender is tested in real Blender: tests/test_blender.py
    assert "key_blocks" in script and "foreach_set" in script and "'weights.json'" in script


def test_weights_table_flags_are_ints(rt, embedded_session):
    positions, labels, rate = take(embedded_session, "neutral")
    table = weights_table(retarget_take(rt, positions, labels, rate))
    assert table["unstable"].dtype.kind == "i" and set(table["missing_eyes"]) <= {0, 1}


# ---------------------------------------------------------------------------------------------- CLI
io = pytest.importorskip("retarget_lab.io")
needs_c3d = pytest.mark.skipif(not hasattr(io, "write_c3d"), reason="retarget_lab.io.write_c3d not available")


@needs_c3d
def test_cli_one_c3d_take(embedded_session, model_dir, tmp_path, capsys):
    positions, labels, rate = take(embedded_session, "happy")
    io.write_c3d(tmp_path / "happy.c3d", labels, positions, rate)
    main([str(model_dir), str(tmp_path / "happy.c3d"), "--out", str(tmp_path / "out" / "weights.csv")])
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"{tmp_path / 'happy.c3d'}: 1200 frames, 10.00 s at 120 Hz, ") and "flagged" in out[0]
    table = pd.read_csv(tmp_path / "out" / "weights.csv")
    assert list(table.columns[:3]) == ["frame", "time", "browDownLeft"] and len(table) == 1200
    assert list(table.columns[-3:]) == ["pinned_lower", *RIGID_COLUMNS]
    data = json.loads((tmp_path / "out" / "weights.json").read_text())
    assert data["n_frames"] == 1200 and data["options"]["clip"] is True
    assert (tmp_path / "out" / BLENDER_SCRIPT).is_file()
    truth = embedded_session.meta["truth"]["happy"]
    w = table[embedded_session.shape_names].to_numpy()
    ok = np.isfinite(w)
    assert np.mean((w[ok] - truth[ok]) ** 2) < np.mean((truth.mean(axis=0) - truth)[ok] ** 2)


@needs_c3d
def test_cli_several_takes_into_a_folder_with_units(embedded_session, model_dir, tmp_path, capsys):
    positions, labels, rate = take(embedded_session, "sad")
    io.write_c3d(tmp_path / "sad.c3d", labels, positions, rate)
    io.write_trc(tmp_path / "sad_m.trc", labels, positions / 1000.0, rate, units="m")
    main(
        [
            str(model_dir),
            str(tmp_path / "sad.c3d"),
            str(tmp_path / "sad_m.trc"),
            "--out",
            str(tmp_path / "out"),
            "--smooth",
            "8",
            "--no-clip",
            "--max-gap",
            "0.05",
        ]
    )
    assert len(capsys.readouterr().out.splitlines()) == 3
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names == [BLENDER_SCRIPT, "sad.csv", "sad.json", "sad_m.csv", "sad_m.json"]
    a, b = (pd.read_csv(tmp_path / "out" / f"{n}.csv") for n in ("sad", "sad_m"))
    np.testing.assert_allclose(a.to_numpy(), b.to_numpy(), atol=1e-4)  # metres converted to the model's mm
    assert json.loads((tmp_path / "out" / "sad.json").read_text())["options"]["smooth_hz"] == 8.0


def test_cli_bad_take_is_one_line_exit_2(model_dir, tmp_path, capsys):
    bad = tmp_path / "take.c3d"
    bad.write_bytes(b"this is not a c3d file" * 10)
    with pytest.raises(SystemExit) as exit_info:
        main([str(model_dir), str(bad), "--out", str(tmp_path / "w.csv")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {bad}: ")


@pytest.mark.slow
def test_cli_subprocess_errors(model_dir, tmp_path):
    other = tmp_path / "take.txt"
    other.write_text("frame,x\n")
    for args, message in (
        ([str(model_dir), str(other)], f"error: {other}: unknown take format (use .c3d or .trc)"),
        ([str(tmp_path), str(other)], f"error: {tmp_path / 'model.json'}: not found"),
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "retarget_lab.cli.retarget", *args, "--out", str(tmp_path / "w.csv")],
            capture_output=True, text=True, cwd=ROOT, timeout=120,
        )  # fmt: skip
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and proc.stderr.startswith(message)
        assert "Traceback" not in proc.stderr


@needs_c3d
def test_cli_take_missing_a_marker(embedded_session, model_dir, tmp_path, capsys):
    positions, labels, rate = take(embedded_session, "neutral")
    io.write_trc(tmp_path / "neutral.trc", labels[:-1], positions[:, :-1], rate)
    with pytest.raises(SystemExit):
        main([str(model_dir), str(tmp_path / "neutral.trc"), "--out", str(tmp_path / "w.csv")])
    err = capsys.readouterr().err
    assert err == f"error: {tmp_path / 'neutral.trc'}: the take has no marker 'RChin', which the model needs\n"
