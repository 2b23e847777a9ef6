"""Issue 25 item 7, the smaller silent ones: val or test frames that copy training frames (val MSE 0.00000, no
word), a take far from the origin (float32 kept 1 mm at 1e7 mm: max weight error 0.69), a null session name
("None")."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from helpers import compact_session, run_cli

from retarget_lab.errors import RetargetError
from retarget_lab.experiments.run import COPY_TOLERANCE, run_experiment
from retarget_lab.io import load_session, save_session
from retarget_lab.io.c3d import FLOAT32_TOLERANCE

RBFN = {"name": "rbfn", "shape_search": False}


@pytest.fixture(scope="module")
def session():
    return compact_session()


def _copy_frames(session, pairs: list[tuple[int, int]], noise: float = 0.0):
    """A copy of `session` whose label rows `b` get the marker positions (plus `noise`) and weights of rows `a`."""
    s = dataclasses.replace(
        session, takes={k: v.copy() for k, v in session.takes.items()}, labels=session.labels.copy()
    )
    lab = s.labels
    for a, b in pairs:
        s.takes[lab.at[b, "take"]][lab.at[b, "frame"]] = s.takes[lab.at[a, "take"]][lab.at[a, "frame"]] + noise
        lab.loc[b, s.shape_names] = lab.loc[a, s.shape_names].to_numpy()
    return s


def _rows(session, split: str) -> list[int]:
    return list(session.labels.index[session.labels["split"] == split])


def _name(session, row: int) -> str:
    return f"{session.labels.at[row, 'take']}:{session.labels.at[row, 'frame']}"


def test_a_session_without_copies_gets_no_warning(session) -> None:
    metrics = run_experiment(session, model=RBFN).metrics
    assert metrics["copied_frames"] == {"val": {}, "test": {}}
    assert not any("copies" in w or "copy" in w for w in metrics["warnings"])


@pytest.mark.parametrize("noise", [0.0, 1e-7, -3e-5])
@pytest.mark.parametrize("split, count", [("val", 1), ("val", 3), ("test", 2)])
def test_val_or_test_frames_copying_training_frames_are_named(session, split: str, count: int, noise: float) -> None:
    train = _rows(session, "train")
    pairs = list(zip(train[1 : 1 + count], _rows(session, split)[-count:]))
    copied = _copy_frames(session, pairs, noise)
    metrics = run_experiment(copied, model=RBFN).metrics
    expected = {_name(copied, b): _name(copied, a) for a, b in pairs}
    assert metrics["copied_frames"][split] == expected
    text = next(w for w in metrics["warnings"] if f"{split} frame" in w)
    assert text.startswith(f"{count} {split} frame{'s are copies' if count > 1 else ' is a copy'} of training frames")
    assert all(f"{b} = train {a}" in text for b, a in list(expected.items())[:3])


def test_a_frame_just_beyond_the_tolerance_is_not_a_copy(session) -> None:
    """Frames that differ by more than COPY_TOLERANCE x the extent in one coordinate are different poses."""
    train, val = _rows(session, "train"), _rows(session, "val")
    frames = np.stack([session.takes[t][f] for t, f in zip(session.labels["take"], session.labels["frame"])])
    extent = float(np.ptp(frames[np.array(train)].reshape(-1, 3), axis=0).max())
    copied = _copy_frames(session, [(train[0], val[0])])
    copied.takes[copied.labels.at[val[0], "take"]][copied.labels.at[val[0], "frame"], 5, 1] += (
        3 * COPY_TOLERANCE * extent
    )
    assert run_experiment(copied, model=RBFN).metrics["copied_frames"]["val"] == {}


@pytest.mark.slow
def test_the_copies_warning_reaches_the_console_and_metrics_json(session, tmp_path) -> None:
    train, val = _rows(session, "train"), _rows(session, "val")
    copied = _copy_frames(session, [(train[0], val[0]), (train[2], val[1])])
    folder = save_session(copied, tmp_path / "s")
    proc = run_cli(
        "retarget-lab", "data=session", f"data.path={folder}", f"hydra.run.dir={tmp_path / 'out'}", "model=rbfn"
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    text = next(w for w in metrics["warnings"] if "val frames are copies" in w)
    assert f"{_name(copied, val[0])} = train {_name(copied, train[0])}" in text
    assert text in proc.stdout + proc.stderr


# ---------------------------------------------------------------------------------------------- far from the origin
OFFSETS = [1e3, 1e5, 1e7]
DIRECTIONS = [np.array([1.0, 0.0, 0.0]), np.array([-0.3, 0.8, 0.52]), np.array([0.2, -0.1, -0.97])]
TOLERANCE = 1e-6  # weight units: the predictions of a translated take agree with the untranslated ones this closely


def _translated(session, offset: np.ndarray):
    return dataclasses.replace(session, takes={k: v + offset for k, v in session.takes.items()})


def _prediction_gap(a, b) -> float:
    cols = [c for c in a.predictions.columns if a.predictions[c].dtype.kind == "f"]
    return float(np.nanmax(np.abs(a.predictions[cols].to_numpy() - b.predictions[cols].to_numpy())))


@pytest.fixture(scope="module")
def base(session):
    return run_experiment(session, model=RBFN)


@pytest.mark.parametrize("direction", range(len(DIRECTIONS)))
@pytest.mark.parametrize("offset", OFFSETS)
def test_a_translated_session_gives_the_same_weights(session, base, offset: float, direction: int) -> None:
    moved = run_experiment(_translated(session, offset * DIRECTIONS[direction]), model=RBFN)
    assert _prediction_gap(moved, base) <= TOLERANCE


@pytest.mark.parametrize("offset", OFFSETS)
def test_a_far_take_saved_and_loaded_keeps_its_positions_and_weights(session, base, tmp_path, offset: float) -> None:
    """save_session writes a take that C3D's float32 would not hold (beyond FLOAT32_TOLERANCE x its extent) as
    TRC, float64 text: it reads back exactly. Before, at 1e7 mm every coordinate came back rounded to 1 mm."""
    shift = offset * DIRECTIONS[1]
    moved = _translated(session, shift)
    loaded = load_session(save_session(moved, tmp_path / "s"))
    for take, positions in moved.takes.items():
        flat = positions.reshape(-1, 3)
        extent = float(np.nanmax(np.nanmax(flat, axis=0) - np.nanmin(flat, axis=0)))
        np.testing.assert_allclose(loaded.takes[take], positions, rtol=0, atol=FLOAT32_TOLERANCE * extent)
    if any(p.suffix == ".trc" for p in (tmp_path / "s" / "takes").iterdir()):
        assert _prediction_gap(run_experiment(loaded, model=RBFN), base) <= TOLERANCE
    assert offset < 1e5 or all(p.suffix == ".trc" for p in (tmp_path / "s" / "takes").iterdir())


def test_write_c3d_refuses_a_take_float32_would_blur(session, tmp_path) -> None:
    from retarget_lab.io import write_c3d

    take = next(iter(session.takes.values())) + 1e7
    with pytest.raises(RetargetError) as err:
        write_c3d(tmp_path / "t.c3d", session.marker_names, take, session.rate)
    assert err.value.problem.startswith("coordinates up to 1e+07 from the origin: C3D's float32 would move markers")
    assert not (tmp_path / "t.c3d").exists()


# ---------------------------------------------------------------------------------------------- session name
@pytest.mark.parametrize("name", [None, "", "   ", 5, ["a"]])
def test_a_session_name_that_is_not_a_text_is_refused(session, name) -> None:
    with pytest.raises(RetargetError) as err:
        dataclasses.replace(session, name=name).validate()
    assert str(err.value) == f"session.name: must be a non-empty text, got {name!r}"


def test_a_frame_with_a_missing_marker_copies_nothing() -> None:
    from retarget_lab.experiments.run import Labelled, copied_frames

    train = np.random.default_rng(1).normal(0, 50, (6, 5, 3))
    val = train[:3].copy()
    val[1, 0, 0] = np.nan
    damaged = train.copy()
    damaged[2, 1, 1] = np.nan

    def split(frames, name):
        return Labelled(
            frames, np.zeros((len(frames), 2)), np.arange(len(frames)), [f"{name}:{i}" for i in range(len(frames))], []
        )

    assert copied_frames({"train": split(train, "t"), "val": split(val, "v")}) == {"val": {"v:0": "t:0", "v:2": "t:2"}}
    assert copied_frames({"train": split(damaged, "t"), "val": split(val, "v")}) == {"val": {"v:0": "t:0"}}
