"""What the every-frame pass costs a population job: the paper's ANN search grid (sweeps/ann_search, 344
networks, population=true) at a few epochs, in this process, with the CPU seconds spent in
`sweep_jobs._beyond_paper` (every_frame_metrics: predict every frame of the six embedded clips, MSE and
smoothness) counted beside the whole sweep's and beside the rest of each trial's finishing (`_finish`:
labelled-frame metrics, predictions, saving its folder).

    .venv/bin/python benchmarks/population_every_frame.py              # 344 trials x 5 epochs
    .venv/bin/python benchmarks/population_every_frame.py --epochs 20
    .venv/bin/python benchmarks/population_every_frame.py --against house --pairs 2   # this src/ vs house's

`--against REV` runs this script with this checkout's `src/` and with REV's (`git archive`, on PYTHONPATH, which
comes before the editable install), alternating, each in a fresh process.

The timers wrap the two functions by module attribute (run_batch calls them by name); nothing else changes.
CPU seconds are time.process_time (all threads of this process).
"""

from __future__ import annotations

import _common

_common.clean_blas_env()

import argparse  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from retarget_lab.cli import app  # noqa: E402
from retarget_lab.experiments import sweep_jobs as population_task  # noqa: E402

SPENT = {"_beyond_paper": 0.0, "_finish": 0.0}
CALLS = {"_beyond_paper": 0, "_finish": 0}


def timed(name: str):
    inner = getattr(population_task, name)

    def wrapper(*args, **kwargs):
        started = time.process_time()
        try:
            return inner(*args, **kwargs)
        finally:
            SPENT[name] += time.process_time() - started
            CALLS[name] += 1

    setattr(population_task, name, wrapper)


def against(rev: str, epochs: int, pairs: int) -> None:
    """This script with this checkout's src/ and with REV's, alternating, each run in its own process."""
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as old:
        archive = subprocess.run(["git", "archive", rev, "src"], cwd=root, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", old], input=archive, check=True)
        codes = [("this checkout", root / "src"), (rev, Path(old) / "src")]
        for i in range(pairs):
            for label, src in codes if i % 2 == 0 else codes[::-1]:
                env = {**os.environ, "PYTHONPATH": str(src)}
                cmd = [sys.executable, __file__, "--epochs", str(epochs)]
                out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
                lines = [x for x in out.splitlines() if x.startswith(("sweep:", "every-frame", "rest of"))]
                print(f"{label} (load {os.getloadavg()[0]:.1f}):\n  " + "\n  ".join(lines), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=5)
    parser.add_argument("--against", metavar="REV", help="this checkout's src/ vs REV's, alternating")
    parser.add_argument("--pairs", type=int, default=2, help="with --against: pairs of runs")
    args = parser.parse_args()
    _common.print_machine()
    if args.against:
        return against(args.against, args.epochs, args.pairs)
    timed("_beyond_paper")
    timed("_finish")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sweep"
        sys.argv = ["retarget-lab", "-m", "+sweeps=ann_search", f"hydra.sweep.dir={out}", f"model.epochs={args.epochs}"]
        cpu, wall = time.process_time(), time.perf_counter()
        try:
            app.main()
        except SystemExit as done:
            if done.code:
                sys.exit(f"the sweep failed (exit {done.code})")
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        done = len(list(out.glob("batch_*/trial_*/metrics.json")))
    n = CALLS["_beyond_paper"]
    every, finish = SPENT["_beyond_paper"], SPENT["_finish"]
    print(f"sweep: {done} trials finished, {args.epochs} epochs, {wall:.1f} s wall, {cpu:.1f} s CPU")
    print(
        f"every-frame pass: {every:.1f} s CPU in {n} calls ({1e3 * every / max(n, 1):.1f} ms per trial), "
        f"{100 * every / cpu:.1f} % of the sweep's CPU"
    )
    print(
        f"rest of _finish (metrics, predictions, saving): {finish - every:.1f} s CPU "
        f"({1e3 * (finish - every) / max(CALLS['_finish'], 1):.1f} ms per trial)"
    )


if __name__ == "__main__":
    main()
