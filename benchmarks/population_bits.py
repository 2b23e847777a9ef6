"""The ANN search's trained networks saved to a file, or compared with a saved file: the same bits before and after.

    .venv/bin/python benchmarks/population_bits.py --save /tmp/before.npz            # this checkout's results
    .venv/bin/python benchmarks/population_bits.py --against /tmp/before.npz         # ... equal to those?
    .venv/bin/python benchmarks/population_bits.py --epochs 300 --trainer batch --save /tmp/batch.npz

Runs `paper_ann_search(make_session(), epochs, trainer)` (all 344 networks; `--trainer batch` is the full-batch
variant with init="uniform"), records what `train_population` returned for every network (weights, biases, the
train / val / test curves, the pass curve of online networks, the stop reason) and its wall and CPU time. With
`--against FILE` every array must be equal to FILE's, bit for bit (BLAS pinned to one thread, as
`train_population(threads=1)` does), or it exits with status 1 naming the first difference.
`--callback-every K` adds a population callback due every K-th epoch (the sweep's `report_every`) that stops the
networks whose val MSE is above the median at that epoch, so the stop paths are compared too.
"""

from __future__ import annotations

import _common

_common.clean_blas_env()

import argparse  # noqa: E402
import hashlib  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import retarget_lab.experiments.search as search  # noqa: E402
from retarget_lab.data.embedded import make_session  # noqa: E402


def flatten(results) -> dict[str, np.ndarray]:
    arrays = {}
    for i, r in enumerate(results):
        for k, (w, b) in enumerate(zip(r.coefs, r.intercepts)):
            arrays[f"{i}/W{k}"], arrays[f"{i}/b{k}"] = w, b
        arrays[f"{i}/train"] = r.train_curve
        for name, curve in r.eval_curves.items():
            arrays[f"{i}/{name}"] = curve
        if r.pass_curve is not None:
            arrays[f"{i}/pass"] = r.pass_curve
        arrays[f"{i}/stop"] = np.array(r.stop_reason)
    return arrays


def digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for key in sorted(arrays):
        h.update(key.encode())
        h.update(np.ascontiguousarray(arrays[key]).tobytes())
    return h.hexdigest()[:16]


def pruning(every: int):
    def callback(epoch, train_mse, eval_mse):
        val = eval_mse["val"]
        return val > np.nanmedian(val) if epoch % (4 * every) == 0 else None

    return callback, range(every, 10**6, every)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=300)
    parser.add_argument("--trainer", choices=["online", "batch"], default="online")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--callback-every", type=int, default=0)
    parser.add_argument("--save", metavar="FILE")
    parser.add_argument("--against", metavar="FILE")
    args = parser.parse_args()
    _common.print_machine()
    print(f"code: {search.__file__}")
    session = make_session()
    search.paper_ann_search(session, variances=(0.85,), regions=["upper"], epochs=2)  # numba compiles (cached)

    captured = []
    train = search.train_population

    def recording(*a, **kw):
        if args.callback_every:
            kw["callback"], kw["callback_epochs"] = pruning(args.callback_every)
        captured.append(train(*a, **kw))
        return captured[-1]

    search.train_population = recording
    options = {"trainer": "batch", "init": "uniform"} if args.trainer == "batch" else {}
    started, cpu = time.perf_counter(), time.process_time()
    search.paper_ann_search(session, epochs=args.epochs, workers=args.workers, **options)
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu
    arrays = flatten(captured[-1])
    print(
        f"{args.trainer}, {len(captured[-1])} networks x {args.epochs} epochs, workers={args.workers}: "
        f"{wall:.2f} s wall, {cpu:.2f} s CPU; digest {digest(arrays)}"
    )
    if args.save:
        np.savez(args.save, **arrays)
    if args.against:
        with np.load(args.against) as ref:
            if set(ref.files) != set(arrays):
                sys.exit(f"different arrays: {sorted(set(ref.files) ^ set(arrays))[:5]}")
            for key in ref.files:
                if not np.array_equal(ref[key], arrays[key], equal_nan=ref[key].dtype.kind == "f"):
                    sys.exit(f"not equal: {key}")
        print(f"equal to {args.against}, bit for bit ({len(arrays)} arrays)")


if __name__ == "__main__":
    main()
