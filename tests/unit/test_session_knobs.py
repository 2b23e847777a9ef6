"""Issue 30, item 3: the session generators' knobs as frozen, self-validating dataclasses (typed once), and the
generated sessions bit-for-bit those of the old keyword functions (hashes taken before the change)."""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json

import numpy as np
import pandas as pd
import pytest

from retarget_lab.data.embedded import EmbeddedKnobs, embedded_session, make_session
from retarget_lab.data.rig import procedural_face_rig
from retarget_lab.data.rig_session import RigKnobs, make_rig_session
from retarget_lab.errors import RetargetError
from retarget_lab.pipeline.shapes import ARKIT_SHAPES


def _rounded(a) -> bytes:
    """9 decimals (1e-9 mm, 1e-9 of a weight): every value's bits but a last-ulp difference of a CPU's
    vectorised exp or sin, so the hashes hold on other machines."""
    return np.ascontiguousarray(np.round(np.asarray(a, dtype=np.float64), 9) + 0.0).tobytes()


def session_hash(s) -> str:
    """Everything a session holds: layout, takes, labels, meta (knobs, truth, AUs), in a fixed order."""
    h = hashlib.sha256()
    layout = [s.name, s.rate, s.units, s.marker_names, s.rigid_markers, s.marker_regions, s.shape_names]
    h.update(json.dumps([*layout, s.shape_regions]).encode())
    for take in sorted(s.takes):
        h.update(take.encode())
        h.update(_rounded(s.takes[take]))
    h.update(s.labels.round(9).to_csv(index=False).encode())
    # Added after the recording (issue 28): the rig's forward model and the actor_perturbation knob, which at
    # its default 0 draws nothing (tests/unit/test_blendfit.py checks the arrays are unchanged).
    meta = {k: v for k, v in s.meta.items() if k not in ("seconds", "truth", "au", "forward")}
    meta["knobs"] = {k: v for k, v in meta.get("knobs", {}).items() if k != "actor_perturbation"}
    h.update(json.dumps(meta, default=str).encode())
    for key in ("truth", "au"):
        for take in sorted(s.meta.get(key, {})):
            h.update(_rounded(s.meta[key][take]))
    return h.hexdigest()


@pytest.fixture(scope="module")
def curves() -> dict[str, pd.DataFrame]:
    emb = make_session(seed=1)
    return {t: pd.DataFrame(w, columns=emb.shape_names) for t, w in emb.meta["truth"].items() if t != "facs"}


# sha256 of the sessions the keyword functions generated before the knobs became dataclasses (commit cb5e3e2)
BEFORE = {
    "embedded-default": "b29084b1ea35116bdb09041d4d568e57f2b93173e269984c5bcbe142010bf53c",
    "embedded-knobs": "82489719307b83c41ee50f380ae45099c50007e325988218cbc1f9399f389326",
    "rig-procedural": "93ce3d0bf3ec95f44f3ff1daa406d3fe02573a1e9e0bd81842ea12ecb145a6fc",
    "rig-facs": "2d058330b5beaae302c1eda88a495a6541c594bb8b39d825378cc1a7697ba640",
}
EMBEDDED_KNOBS = dict(seed=3, n_poses=40, noise_mm=0.5, label_noise=0.0, n_val_frames=5, rate=60.0, identity_jitter=0.1)


def test_the_embedded_sessions_are_bit_identical() -> None:
    assert session_hash(make_session()) == BEFORE["embedded-default"]
    assert session_hash(make_session(**EMBEDDED_KNOBS)) == BEFORE["embedded-knobs"]
    assert session_hash(embedded_session(EmbeddedKnobs(**EMBEDDED_KNOBS))) == BEFORE["embedded-knobs"]


def test_the_rig_sessions_are_bit_identical(curves) -> None:
    rig = procedural_face_rig(ARKIT_SHAPES)
    s = make_rig_session(rig, curves, curves_rate=120.0, block_seconds=2.0, n_train=20)
    assert session_hash(s) == BEFORE["rig-procedural"]
    facs = dict(seed=2, curves_rate=120.0, train_poses="facs", expressiveness=0.1, gap_rate=0.5, label_noise=0.02)
    assert session_hash(make_rig_session(rig, curves, **facs)) == BEFORE["rig-facs"]


@pytest.mark.parametrize("cls", [EmbeddedKnobs, RigKnobs])
def test_knobs_are_frozen_and_check_themselves(cls) -> None:
    knobs = cls()
    with pytest.raises(dataclasses.FrozenInstanceError):
        knobs.seed = 1  # type: ignore[misc]
    for name, bad in (("seed", -1), ("noise_mm", float("nan")), ("max_gap_frames", 0), ("rate", 10.0)):
        with pytest.raises(RetargetError) as err:
            cls(**{name: bad})
        assert err.value.where == f"data.{name}" and err.value.problem.endswith(f"got {bad!r}")
    assert dataclasses.replace(knobs, seed=5).seed == 5  # a changed copy is checked as well
    with pytest.raises(RetargetError, match="^data.label_noise: "):
        dataclasses.replace(knobs, label_noise=0.9)


@pytest.mark.parametrize(("function", "cls"), [(make_session, EmbeddedKnobs), (make_rig_session, RigKnobs)])
def test_the_keyword_signature_is_the_knobs(function, cls) -> None:
    """help() and the app's unknown-key check (`data.sed`) read every knob and its default from the dataclass."""
    params = inspect.signature(function).parameters
    for f in dataclasses.fields(cls):
        assert params[f.name].default == f.default and params[f.name].kind == inspect.Parameter.KEYWORD_ONLY
    assert not any(p.kind == p.VAR_KEYWORD for p in params.values())
