"""Reserved names (retarget_lab.pipeline.reserved): a blendshape or region named like a column or key the tool writes
beside them is refused at every door with one line, and the declaration covers what the tool really writes.

The session-folder and saved-model doors through the CLI are cases of tests/bad_inputs/cases.yaml (yaml-reserved-*,
model-reserved-*); here: the declaration, the Python API (CaptureSession.validate, run_experiment, read_labels),
OBJ rigs, the preview's reader, and the columns and keys of a real run and retarget.
"""

from __future__ import annotations

import dataclasses
import json

import pytest
from helpers import compact_session

from retarget_lab.cli.preview import read_weights_csv
from retarget_lab.data.rig import load_obj_rig
from retarget_lab.errors import RetargetError
from retarget_lab.io.labels import KEYS as LABEL_KEYS
from retarget_lab.io.labels import read_labels
from retarget_lab.pipeline.reserved import (
    REGION_FLAG_PREFIXES,
    RESERVED_COLUMNS,
    RESERVED_REGIONS,
    WEIGHTS_FLAGS,
    WEIGHTS_KEYS,
    is_flag_column,
    region_problem,
    shape_problem,
)
from retarget_lab.pipeline.session import CaptureSession

STAB = "the stabilisation residual column of weights.csv"
SHAPES = {  # a name of each class -> the problem the user sees
    "unstable": "shape name 'unstable' is reserved for the flag column of weights.csv; rename it",
    "uncertain": "shape name 'uncertain' is reserved for the flag column of weights.csv; rename it",
    "frame": "shape name 'frame' is reserved for the frame column of weights.csv, <take>_std.csv, labels.csv and "
    "truth/*.csv; rename it",
    "time": "shape name 'time' is reserved for the time column of weights.csv and <take>_std.csv; rename it",
    "take": "shape name 'take' is reserved for the take column of labels.csv; rename it",
    "rigid_residual_mm": f"shape name 'rigid_residual_mm' is reserved for {STAB}; rename it",
    "rigid_dropped": "shape name 'rigid_dropped' is reserved for the dropped-rigid-markers column of weights.csv; "
    "rename it",
    **{
        f"{prefix}{region}": f"shape name '{prefix}{region}' starts with '{prefix}', reserved for the per-region "
        f"flag columns of weights.csv ({prefix}<region>); rename it"
        for prefix, region in (("missing_", "upper"), ("implausible_", "lower"), ("extrapolated_", "eyes"))
        + (("pinned_", "jaw"), ("missing_", "x"))
    },
}
OVERALL = (
    "region name 'overall' is reserved for the whole-face MSE in metrics.json (mse/<split>/overall, the sweep "
    "objective); rename it"
)
FREE = [
    "Overall",
    "None",
    "TIME",
    "Frame",
    "Unstable",
    "Missing_upper",
    "missing",
    "pinned",
    "uncertainty",
    "rigid_residual",
]


# ---------------------------------------------------------------------------------------------- the declaration
@pytest.mark.parametrize("name", SHAPES)
def test_reserved_shape_names_are_refused_with_the_reason(name):
    assert shape_problem(name) == SHAPES[name]


def test_reserved_region_names():
    assert region_problem("overall") == OVERALL
    assert region_problem("none") == (
        "region name 'none' is reserved for an unset region option in a sweep's tables (config/region 'none': "
        "every region); rename it"
    )
    assert region_problem("rigid") == (
        "region name 'rigid' is reserved for the stabilisation markers, which hold no blendshapes; "
        "give its blendshapes another region"
    )


@pytest.mark.parametrize("name", FREE)
def test_other_case_and_near_names_are_free(name):
    """Exact, case-sensitive: pandas columns, CSV headers, JSON keys and Blender shape keys are case-sensitive,
    so 'TIME' and 'time' are two columns and never collide (test_a_run_and_retarget_keep_them_apart)."""
    assert shape_problem(name) is None and region_problem(name) is None


def test_every_column_the_tool_writes_beside_the_shapes_is_reserved():
    """The weights CSV's own columns and the labels CSV's keys cannot be a blendshape name; every flag column a
    reader treats as the tool's (is_flag_column) is refused as a shape name, and no shape name a user keeps is one."""
    for column in [*WEIGHTS_KEYS, *WEIGHTS_FLAGS, *LABEL_KEYS, *(p + "upper" for p in REGION_FLAG_PREFIXES)]:
        assert shape_problem(column), column
    for column in [*WEIGHTS_KEYS, *WEIGHTS_FLAGS]:
        assert is_flag_column(column)
    assert {"rigid_residual_mm", "rigid_dropped", "unstable", "uncertain"} <= set(RESERVED_COLUMNS)
    assert set(REGION_FLAG_PREFIXES) == {"missing_", "implausible_", "extrapolated_", "pinned_"}
    assert set(RESERVED_REGIONS) == {"overall", "rigid", "none"}
    assert not any(is_flag_column(n) for n in ["jawOpen", *FREE])


# ---------------------------------------------------------------------------------------------- the Python API
@pytest.fixture(scope="module")
def session() -> CaptureSession:
    return compact_session()


def renamed(session: CaptureSession, shape: tuple[str, str] | None = None, region: tuple[str, str] | None = None):
    """A copy of `session` with one blendshape or one region renamed everywhere (names, regions, labels)."""
    names, shape_regions, marker_regions = list(session.shape_names), dict(session.shape_regions), None
    labels = session.labels
    if shape:
        old, new = shape
        names = [new if s == old else s for s in names]
        shape_regions = {new if s == old else s: r for s, r in shape_regions.items()}
        labels = labels.rename(columns={old: new})
    if region:
        old, new = region
        shape_regions = {s: new if r == old else r for s, r in shape_regions.items()}
        marker_regions = {m: new if r == old else r for m, r in session.marker_regions.items()}
    return dataclasses.replace(
        session,
        shape_names=names,
        shape_regions=shape_regions,
        marker_regions=marker_regions or dict(session.marker_regions),
        labels=labels,
    )


@pytest.mark.parametrize(
    "old, new",
    [
        ("jawOpen", "unstable"),
        ("browInnerUp", "frame"),
        ("eyeBlinkLeft", "time"),
        ("jawOpen", "missing_upper"),
        ("jawOpen", "implausible_lower"),
        ("eyeBlinkLeft", "extrapolated_eyes"),
        ("jawOpen", "rigid_residual_mm"),
    ],
)
def test_validate_refuses_a_reserved_shape_name(session, old, new):
    with pytest.raises(RetargetError) as err:
        renamed(session, shape=(old, new)).validate()
    assert str(err.value) == f"session.shape_names: {SHAPES.get(new) or shape_problem(new)}"


def test_validate_refuses_region_overall_and_rigid_shapes(session):
    with pytest.raises(RetargetError) as err:
        renamed(session, region=("eyes", "overall")).validate()
    assert str(err.value) == f"session.shape_regions: {OVERALL}"
    rigid = dataclasses.replace(session, shape_regions={**session.shape_regions, "jawOpen": "rigid"})
    with pytest.raises(RetargetError, match=r"^session.shape_regions: region name 'rigid' is reserved"):
        rigid.validate()


def test_run_experiment_refuses_before_any_work(session):
    from retarget_lab.experiments.run import run_experiment

    with pytest.raises(RetargetError) as err:
        run_experiment(renamed(session, region=("lower", "overall")), model={"name": "rbfn"})
    assert str(err.value) == f"session.shape_regions: {OVERALL}"
    with pytest.raises(RetargetError) as err:
        run_experiment(renamed(session, shape=("jawOpen", "time")), model={"name": "rbfn"})
    assert str(err.value) == f"session.shape_names: {SHAPES['time']}"


def test_read_labels_refuses_a_reserved_shape(session, tmp_path):
    path = tmp_path / "labels.csv"
    renamed(session, shape=("jawOpen", "split")).labels.to_csv(path, index=False)
    names = [("split" if s == "jawOpen" else s) for s in session.shape_names]
    with pytest.raises(RetargetError) as err:
        read_labels(path, {t: len(a) for t, a in session.takes.items()}, names)
    assert str(err.value) == f"{path}: {shape_problem('split')}"


# ---------------------------------------------------------------------------------------------- OBJ rigs
def _obj(path, z=0.0):
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y in ((0, 0), (1, 0), (0, 1))) + "f 1 2 3\n")


def test_obj_rig_names_the_file_the_name_came_from(tmp_path):
    _obj(tmp_path / "generic_neutral_mesh.obj")
    _obj(tmp_path / "jawOpen.obj", 1.0)
    _obj(tmp_path / "unstable.obj", 1.0)
    with pytest.raises(RetargetError) as err:
        load_obj_rig(tmp_path)
    assert str(err.value) == f"{tmp_path / 'unstable.obj'}: {SHAPES['unstable']}"
    (tmp_path / "vertex_indices.json").write_text(json.dumps({"expressions": ["jawOpen", "pinned_jaw"]}))
    with pytest.raises(RetargetError) as err:
        load_obj_rig(tmp_path)
    assert str(err.value) == f"{tmp_path / 'vertex_indices.json'}: {SHAPES['pinned_jaw']}"
    with pytest.raises(RetargetError) as err:
        load_obj_rig(tmp_path, shapes=["jawOpen", "frame"])
    assert str(err.value) == f"{tmp_path}: {SHAPES['frame']}"
    assert load_obj_rig(tmp_path, shapes=["jawOpen"]).shape_names == ["jawOpen"]


# ---------------------------------------------------------------------------------------------- the preview's reader
def test_preview_reads_no_flag_column_as_a_shape(tmp_path):
    """The stabilisation and per-region flag columns other modules add are flags, not curves to plot or drive."""
    path = tmp_path / "weights.csv"
    path.write_text(
        "frame,time,jawOpen,uncertainty,unstable,missing_lower,implausible_lower,extrapolated_lower,pinned_lower,"
        "rigid_residual_mm,rigid_dropped,uncertain\n0,0.0,0.5,0.1,0,0,0,0,0,0.2,0,0\n"
    )
    _, weights = read_weights_csv(path)
    assert list(weights.columns) == ["jawOpen", "uncertainty"]


# ---------------------------------------------------------------------------------------------- what a run writes
@pytest.fixture(scope="module")
def run_and_take(session):
    """A run and a retargeted take of a session whose names differ from reserved ones only by case."""
    from retarget_lab.experiments.run import run_experiment
    from retarget_lab.inference.retarget import retarget_take

    cased = renamed(session, shape=("jawOpen", "TIME"), region=("eyes", "Overall"))
    result = run_experiment(cased, model={"name": "rbfn", "shape_search": False})
    take = retarget_take(result.retargeter, cased.takes["happy"], list(cased.marker_names), cased.rate)
    return cased, result, take


def test_a_run_and_retarget_keep_them_apart(run_and_take):
    """Every column of the weights CSV besides the shapes, and every key of metrics.json's MSE tables besides the
    regions, is declared reserved; names that differ by case stay separate columns and keys."""
    from retarget_lab.inference.retarget import std_table, weights_table

    cased, result, take = run_and_take
    table = weights_table(take)
    own = [c for c in table.columns if c not in cased.shape_names]
    assert own and all(is_flag_column(c) and shape_problem(c) for c in own), own
    assert {"time", "TIME"} <= set(table.columns) and list(table.columns).count("time") == 1
    assert (table["time"] == take.time).all()
    assert len(table.columns) == len(cased.shape_names) + len(own)
    take_std = dataclasses.replace(take, std=take.weights * 0)
    assert [c for c in std_table(take_std).columns if c not in cased.shape_names] == list(WEIGHTS_KEYS)
    metrics = result.metrics
    assert "Overall" in cased.regions
    for table_name in ("mse", "baseline_mse", "frame_errors"):
        for split, per_region in metrics[table_name].items():
            extra = set(per_region) - set(cased.regions)
            assert extra <= set(RESERVED_REGIONS), (table_name, split, extra)
            assert per_region["Overall"] != per_region["overall"]
    assert metrics["objective"] == metrics["mse"]["val"]["overall"]
