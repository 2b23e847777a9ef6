"""apply_weights.py in real, headless Blender: a mesh with shape keys is built in Blender, the script keys a minute of
curves at 120 Hz, and the F-curves Blender holds afterwards are compared with weights.csv.

Blender comes from Debian (`apt-get install -y blender`, which `.ci/run` does); where it is not installed the tests
skip with that reason, except on CI (CI=true), where a missing Blender is a failure."""

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from retarget_lab.inference.retarget import BLENDER_SCRIPT, TakeResult, write_take
from retarget_lab.pipeline.shapes import ARKIT_SHAPES

BLENDER = shutil.which("blender")
RATE, SECONDS = 120.0, 60.0
MESH_LACKS = "tongueOut"  # in the take, not on the mesh: skipped and named
SHAPES = [*ARKIT_SHAPES, "cheekPuffLeft", MESH_LACKS]  # 52 on the mesh, one more in the take

if BLENDER is None and os.environ.get("CI") == "true":
    pytest.fail("CI=true but blender is not installed (.ci/run installs it with apt-get)", pytrace=False)
pytestmark = [
    pytest.mark.slow,  # each test starts headless Blender
    pytest.mark.skipif(BLENDER is None, reason="Blender is not installed (apt-get install -y blender)"),
]

# Runs inside Blender: a triangle with a Basis and one shape key per name, made active; then apply_weights.py as
# Blender runs a script (its own __file__, nothing after "--"), timed; then what the F-curves hold, as JSON.
DRIVER = """
import bpy, json, sys, time
args = json.loads(ARGS)
mesh = bpy.data.meshes.new("Face")
mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
obj = bpy.data.objects.new("Face", mesh)
bpy.context.scene.collection.objects.link(obj)
bpy.context.view_layer.objects.active = obj
obj.shape_key_add(name="Basis")
for name in args["mesh_shapes"]:
    obj.shape_key_add(name=name, from_mix=False)
script = args["script"]
started = time.perf_counter()
exec(compile(open(script).read(), script, "exec"), {"__file__": script, "__name__": "__main__"})
seconds = time.perf_counter() - started
scene = bpy.context.scene
out = {"seconds": seconds, "fps": scene.render.fps, "fps_base": scene.render.fps_base,
       "frame_start": scene.frame_start, "frame_end": scene.frame_end, "version": bpy.app.version_string, "curves": {}}
for curve in obj.data.shape_keys.animation_data.action.fcurves:
    points = curve.keyframe_points
    co = [0.0] * (2 * len(points))
    points.foreach_get("co", co)
    out["curves"][curve.data_path.split('"')[1]] = {
        "frames": co[0::2], "values": co[1::2], "interpolation": sorted({p.interpolation for p in points}),
        "evaluated": {str(f): curve.evaluate(f) for f in args["samples"]}}
json.dump(out, open(args["out"], "w"))
"""


def _take(seed: int = 0) -> TakeResult:
    """A minute of smooth weights in [0, 1] for every shape, with occlusion gaps (NaN runs) in some shapes."""
    rng = np.random.default_rng(seed)
    n = int(RATE * SECONDS)
    t = np.arange(n) / RATE
    freq, phase = rng.uniform(0.1, 2.0, len(SHAPES)), rng.uniform(0, 2 * np.pi, len(SHAPES))
    weights = 0.5 + 0.5 * np.sin(2 * np.pi * freq * t[:, None] + phase)
    for j in range(0, len(SHAPES), 3):  # every third shape: three gaps of 5-40 frames
        for start in rng.integers(10, n - 50, 3):
            weights[start : start + rng.integers(5, 40), j] = np.nan
    flags = {"missing_lower": np.isnan(weights).any(axis=1)}
    return TakeResult("minute", RATE, SHAPES, weights, t, flags, np.zeros((n, 1), bool))


def _blender(folder: Path, samples: list[int]) -> dict:
    args = {
        "script": str(folder / BLENDER_SCRIPT),
        "mesh_shapes": SHAPES[:-1],
        "samples": samples,
        "out": str(folder / "keyed.json"),
    }
    expr = f"ARGS = {json.dumps(args)!r}\n{DRIVER}"
    done = subprocess.run(
        [BLENDER, "-b", "--factory-startup", "--python-exit-code", "1", "--python-expr", expr],
        cwd=folder,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    keyed = json.loads((folder / "keyed.json").read_text())
    keyed["stdout"] = done.stdout
    return keyed


@pytest.fixture(scope="module")
def linear(tmp_path_factory):
    folder = tmp_path_factory.mktemp("blender_linear")
    result = _take()
    write_take(result, folder / "weights.csv")
    gap_frame = int(np.flatnonzero(np.isnan(result.weights[:, 0]))[2])  # a frame inside a gap of shape 0
    samples = [1, 2, 500, 3601, 7200, gap_frame + 1]  # scene frames (take frame + 1)
    return folder, result, samples, _blender(folder, samples)


def test_keys_equal_weights_csv(linear):
    folder, result, samples, keyed = linear
    table = pd.read_csv(folder / "weights.csv")
    assert set(keyed["curves"]) == set(SHAPES[:-1])  # every shape the mesh has; tongueOut skipped and named
    assert f"skipped 1 names the mesh has no shape key for: {MESH_LACKS}" in keyed["stdout"]
    for name, curve in keyed["curves"].items():
        column = table[name]
        present = column.notna().to_numpy()
        # a key at scene frame f + 1 for every frame f with a weight, none in the gaps (null)
        np.testing.assert_array_equal(curve["frames"], table["frame"][present].to_numpy() + 1)
        # Blender stores keys as float32; weights.csv has 6 decimals
        np.testing.assert_allclose(curve["values"], column[present].to_numpy(), atol=1e-6, rtol=0)
        assert curve["interpolation"] == ["LINEAR"], name
    assert sum(len(c["frames"]) for c in keyed["curves"].values()) == int(np.isfinite(result.weights[:, :-1]).sum())
    assert keyed["fps"] == 120 and keyed["fps_base"] == 1.0 and (keyed["frame_start"], keyed["frame_end"]) == (1, 7200)


def test_evaluated_curves_at_sample_frames(linear):
    folder, result, samples, keyed = linear
    for j, name in enumerate(SHAPES[:-1]):
        w = result.weights[:, j]
        known = np.flatnonzero(np.isfinite(w))
        for f in samples:
            value = keyed["curves"][name]["evaluated"][str(f)]
            # LINEAR: a frame with a weight is that weight; a gap goes straight from the key before to the one after
            expected = np.interp(f - 1, known, w[known])
            assert value == pytest.approx(expected, abs=2e-6), (name, f)
    gap = samples[-1] - 1
    assert np.isnan(result.weights[gap, 0])  # the last sample really is inside a gap of the first shape


def test_constant_interpolation_holds_through_a_gap(tmp_path):
    result = _take(seed=1)
    write_take(result, tmp_path / "weights.csv")
    script = tmp_path / BLENDER_SCRIPT
    script.write_text(script.read_text().replace('INTERPOLATION = "LINEAR"', 'INTERPOLATION = "CONSTANT"'))
    w = result.weights[:, 0]
    gap = int(np.flatnonzero(np.isnan(w))[1])
    keyed = _blender(tmp_path, [gap + 1, 101])
    curve = keyed["curves"][SHAPES[0]]
    assert curve["interpolation"] == ["CONSTANT"]
    last = np.flatnonzero(np.isfinite(w[:gap]))[-1]
    assert curve["evaluated"][str(gap + 1)] == pytest.approx(w[last], abs=1e-6)  # held from before the gap
    assert curve["evaluated"]["101"] == pytest.approx(w[100], abs=1e-6)


def test_a_minute_of_52_shapes_is_keyed_fast(linear):
    """The time goes into benchmarks/README.md, not into an assert (target: <= 5 s); printed with -s."""
    folder, result, samples, keyed = linear
    frames = int(RATE * SECONDS)
    print(
        f"\nBlender {keyed['version']}: apply_weights.py keyed {len(keyed['curves'])} shapes x {frames} frames "
        f"({sum(len(c['frames']) for c in keyed['curves'].values())} keys) in {keyed['seconds']:.2f} s"
    )
    assert len(keyed["curves"]) == 52 and keyed["seconds"] > 0
