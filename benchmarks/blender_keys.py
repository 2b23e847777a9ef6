"""apply_weights.py in headless Blender: a 60 s take at 120 Hz x 52 shapes, keyed through F-curves (ours) and by
one `keyframe_insert` per key (the script before, the peer).

    .venv/bin/python benchmarks/blender_keys.py                    # ours on 60 s, the peer on 12 s (x5)
    .venv/bin/python benchmarks/blender_keys.py --peer-seconds 60  # the peer on the whole minute (minutes)

Needs `blender` on PATH (Debian: apt-get install -y blender). Each script runs in its own `blender -b
--factory-startup` on a triangle with a Basis and 52 shape keys; the time is measured inside Blender around the
script (reading the JSON included, Blender's start-up excluded). The peer's time grows faster than linearly with
the keys of a curve (each insert goes into a sorted array), so scaling a shorter take flatters it.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from retarget_lab.inference.retarget import BLENDER_SCRIPT, TakeResult, write_take
from retarget_lab.pipeline.shapes import ARKIT_SHAPES

SHAPES = [*ARKIT_SHAPES, "cheekPuffLeft"]  # 52
RATE = 120.0
PEER_LOOP = """        block = key_blocks[name]
        for frame, value in pairs:
            block.value = value
            block.keyframe_insert("value", frame=frame)
"""
DRIVER = """
import bpy, json, time
args = json.loads(ARGS)
mesh = bpy.data.meshes.new("Face")
mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
obj = bpy.data.objects.new("Face", mesh)
bpy.context.scene.collection.objects.link(obj)
bpy.context.view_layer.objects.active = obj
obj.shape_key_add(name="Basis")
for name in args["shapes"]:
    obj.shape_key_add(name=name, from_mix=False)
started = time.perf_counter()
exec(compile(open(args["script"]).read(), args["script"], "exec"), {"__file__": args["script"], "__name__": "__main__"})
seconds = time.perf_counter() - started
keys = sum(len(c.keyframe_points) for c in obj.data.shape_keys.animation_data.action.fcurves)
json.dump({"seconds": seconds, "keys": keys, "version": bpy.app.version_string}, open(args["out"], "w"))
"""


def take(seconds: float) -> TakeResult:
    rng = np.random.default_rng(0)
    t = np.arange(int(RATE * seconds)) / RATE
    w = 0.5 + 0.5 * np.sin(2 * np.pi * rng.uniform(0.1, 2.0, len(SHAPES)) * t[:, None] + rng.uniform(0, 6, len(SHAPES)))
    return TakeResult("take", RATE, SHAPES, w, t, {}, np.zeros((len(t), 1), bool))


def run(folder: Path, seconds: float, peer: bool) -> dict:
    folder.mkdir(parents=True)
    write_take(take(seconds), folder / "weights.csv")
    script = folder / BLENDER_SCRIPT
    if peer:
        text = script.read_text()
        ours = "        key_curve(action, key_blocks[name], [p[0] for p in pairs], [p[1] for p in pairs])\n"
        assert ours in text
        script.write_text(text.replace(ours, PEER_LOOP))
    args = {"script": str(script), "shapes": SHAPES, "out": str(folder / "time.json")}
    cmd = [
        "blender",
        "-b",
        "--factory-startup",
        "--python-exit-code",
        "1",
        "--python-expr",
        f"ARGS = {json.dumps(args)!r}\n{DRIVER}",
    ]
    subprocess.run(cmd, cwd=folder, capture_output=True, check=True, timeout=3600)
    return json.loads((folder / "time.json").read_text())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--peer-seconds", type=float, default=12.0)
    args = p.parse_args()
    if shutil.which("blender") is None:
        sys.exit("blender is not on PATH (apt-get install -y blender)")
    root = Path(tempfile.mkdtemp(prefix="blender_keys."))
    try:
        ours = run(root / "ours", args.seconds, peer=False)
        peer = run(root / "peer", args.peer_seconds, peer=True)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    scale = args.seconds / args.peer_seconds
    print(f"Blender {ours['version']}, {len(SHAPES)} shapes at {RATE:g} Hz")
    print(f"ours (F-curves, foreach_set): {args.seconds:g} s take, {ours['keys']} keys in {ours['seconds']:.2f} s")
    scaled = peer["seconds"] * scale
    print(
        f"peer (keyframe_insert per key): {args.peer_seconds:g} s take, {peer['keys']} keys in "
        f"{peer['seconds']:.2f} s -> {scaled:.1f} s scaled x{scale:g} to {args.seconds:g} s"
    )
    print(f"ratio (peer scaled / ours): {scaled / ours['seconds']:.0f}x")


if __name__ == "__main__":
    main()
