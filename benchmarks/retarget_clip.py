"""Retargeting an 11 s clip at 120 Hz (1320 frames) with the paper's final ANN system, as whole arrays.

    .venv/bin/python benchmarks/retarget_clip.py

Ours: `Retargeter.predict(frames)` on the whole clip (stabilise, per-region transforms, the three ANNs, decode).
The references: real time (the clip's own duration) and the same predict called frame by frame (a naive
streaming loop). Peak memory: tracemalloc's peak during one whole-clip predict (numpy allocations), and RSS.
"""

from __future__ import annotations

import _common

_common.clean_blas_env()

import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from retarget_lab.data.embedded import make_session  # noqa: E402
from retarget_lab.experiments.run import make_models  # noqa: E402
from retarget_lab.pipeline.retargeter import Retargeter  # noqa: E402

FINAL_ANN = {
    "name": "ann",
    "hidden": None,
    "region_hidden": {"upper": [10, 10], "eyes": [15, 10], "lower": [25]},
    "activation": "sigmoid",
    "learning_rate": 0.01,
    "epochs": 1500,
    "seed": 0,
}


def best_of(f, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    _common.print_machine()
    session = make_session()
    frames, weights = session.labelled("train")
    rt = Retargeter(session.layout, make_models(FINAL_ANN, session.layout, len(frames)), pca_variance=0.85)
    rt.fit(frames, weights)
    clip = session.takes["monologue"]
    seconds = len(clip) / session.rate
    print(
        f"clip: monologue, {len(clip)} frames at {session.rate:.0f} Hz = {seconds:.1f} s, "
        f"{int(np.isnan(clip).any(axis=2).any(axis=1).sum())} frames with gaps"
    )

    out = rt.predict(clip)
    ours = best_of(lambda: rt.predict(clip), 7)
    per_frame = best_of(lambda: [rt.predict(clip[i : i + 1]) for i in range(len(clip))], 1)
    stacked = np.vstack([rt.predict(clip[i : i + 1]) for i in range(50)])
    assert np.allclose(stacked, out[:50], equal_nan=True, atol=1e-12)
    tracemalloc.start()
    rt.predict(clip)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"ours (whole clip):      {ours * 1e3:8.2f} ms = {seconds / ours:8.0f}x real time")
    print(f"real time:              {seconds * 1e3:8.0f} ms, ratio {seconds / ours:.0f}x")
    print(f"frame-by-frame predict: {per_frame * 1e3:8.0f} ms, ratio {per_frame / ours:.1f}x")
    # Diagnosis: ANNRegressor.predict runs torch with its default intra-op threads (fit pins 1 thread).
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    one_thread = best_of(lambda: rt.predict(clip), 7)
    torch.set_num_threads(threads)
    print(
        f"same, torch at 1 thread: {one_thread * 1e3:7.2f} ms = {seconds / one_thread:8.0f}x real time "
        f"(default torch threads here: {threads})"
    )
    print(f"peak traced memory during predict: {peak / 2**20:.1f} MB; peak RSS {_common.peak_rss_mb():.0f} MB")


if __name__ == "__main__":
    main()
