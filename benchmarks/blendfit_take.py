"""blendfit's solve of a 60 s take at 120 Hz (7200 frames) against real time, beside the RBFN's, in one run.

    .venv/bin/python benchmarks/blendfit_take.py

The rig session (data=rig: the packed ICT-FaceKit cut performing the packed Live Link Face take, captured at
120 Hz); its take cut to 7200 frames (repeated if shorter). Each model is fitted by `run_experiment`, then
`retarget_take` (the whole `retarget-lab-retarget` path: plausibility, gap filling, stabilisation, the solve,
flags) is timed on the 60 s take, best of `--repeats`. blendfit: the default per-frame causal solve with the
temporal term (solve=frame), and the whole take at once (solve=take, roughness 1).
"""

from __future__ import annotations

import _common

_common.clean_blas_env()

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from retarget_lab.data.rig_session import load_rig_session  # noqa: E402
from retarget_lab.experiments.run import run_experiment  # noqa: E402
from retarget_lab.inference.retarget import retarget_take  # noqa: E402

FRAMES = 7200
MODELS = {
    "rbfn": {"name": "rbfn"},
    "blendfit solve=frame": {"name": "blendfit"},
    "blendfit solve=take": {"name": "blendfit", "solve": "take", "roughness": 1.0},
}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    _common.print_machine()
    session = load_rig_session("ict", "alex_rom_3")
    take = session.takes["alex_rom_3"]
    clip = np.concatenate([take] * (-(-FRAMES // len(take))))[:FRAMES]
    seconds = FRAMES / session.rate
    print(f"take: alex_rom_3 cut to {FRAMES} frames at {session.rate:.0f} Hz = {seconds:.0f} s")
    names = list(session.layout.marker_names)
    for label, spec in MODELS.items():
        rt = run_experiment(session, spec).retargeter
        best = np.inf
        for _ in range(args.repeats):
            started = time.perf_counter()
            retarget_take(rt, clip, names, session.rate, name="bench")
            best = min(best, time.perf_counter() - started)
        print(f"{label:22s} retarget_take {best:7.2f} s = {seconds / best:6.1f}x real time", flush=True)
    print(f"peak RSS {_common.peak_rss_mb():.0f} MB")


if __name__ == "__main__":
    main()
