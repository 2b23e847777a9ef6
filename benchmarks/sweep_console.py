"""What the sweep's live progress display costs: the same population sweep with `hydra.sweeper.console=progress`
on a terminal (the tqdm bar, re-reading the study from the storage at most every second) against
`console=quiet` (no display, no reads), alternated in one run; and, inside the progress runs, the time the
display itself spends (every redraw timed), as a share of the sweep's wall time.

    .venv/bin/python benchmarks/sweep_console.py                # ann_search at 2000 epochs, journal storage
    .venv/bin/python benchmarks/sweep_console.py --sqlite       # the study in SQLite (a read costs more)
    .venv/bin/python benchmarks/sweep_console.py --repeats 3
"""

from __future__ import annotations

import _common

_common.clean_blas_env()

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import pty  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

BIN = Path(sys.executable).parent
# The app's entry point with every redraw of the display timed; the totals go to the file in argv[1].
TIMED = """
import atexit, json, sys, time
import retarget_lab.sweep.console as console
out, spent = sys.argv.pop(1), {"redraws": 0, "seconds": 0.0}
update = console.Console.update
def timed(self, trials=None):
    start = time.perf_counter()
    try:
        return update(self, trials)
    finally:
        spent["redraws"] += 1
        spent["seconds"] += time.perf_counter() - start
console.Console.update = timed
atexit.register(lambda: open(out, "w").write(json.dumps(spent)))
from retarget_lab.cli.app import main
main()
"""


def sweep(out: Path, console: str, storage: str, epochs: int, spent: Path) -> float:
    """Wall-clock seconds of one sweep; `progress` runs with stderr on a pseudo-terminal (the bar), timed."""
    command = [
        sys.executable,
        "-c",
        TIMED,
        str(spent),
        "-m",
        "+sweeps=ann_search",
        f"hydra.sweep.dir={out}",
        f"hydra.sweeper.storage={storage}",
        f"model.epochs={epochs}",
        f"hydra.sweeper.console={console}",
    ]
    main, child = pty.openpty()
    started = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=child if console == "progress" else None)
    os.close(child)
    while True:  # drain the terminal so the bar never blocks
        try:
            if not os.read(main, 65536):
                break
        except OSError:
            break
    process.wait()
    seconds = time.perf_counter() - started
    os.close(main)
    if process.returncode != 0:
        sys.exit(f"{' '.join(command)} failed with {process.returncode}")
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--sqlite", action="store_true", help="SQLite storage instead of the sweep file's journal")
    args = parser.parse_args()
    _common.print_machine()
    times: dict[str, list[float]] = {"quiet": [], "progress": []}
    shares = []
    root = Path(tempfile.mkdtemp(prefix="sweep_console_"))
    try:
        for k in range(args.repeats):
            for console in ("quiet", "progress") if k % 2 == 0 else ("progress", "quiet"):
                out = root / f"{console}_{k}"
                storage = f"sqlite:///{out}/optuna.db" if args.sqlite else f"{out}/optuna.journal"
                spent = root / f"spent_{console}_{k}.json"
                times[console].append(sweep(out, console, storage, args.epochs, spent))
                note = ""
                if console == "progress":
                    display = json.loads(spent.read_text())
                    shares.append(display["seconds"] / times[console][-1])
                    note = f" (display: {display['redraws']} redraws, {display['seconds']:.3f} s = {shares[-1]:.2%})"
                print(f"{console:>8}: {times[console][-1]:.1f} s{note}", flush=True)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    quiet, progress = min(times["quiet"]), min(times["progress"])
    kind = "SQLite" if args.sqlite else "journal"
    print(f"360 trials x {args.epochs} epochs, {kind} storage, best of {args.repeats}:")
    print(f"  console=progress (bar on a terminal) {progress:.1f} s, console=quiet {quiet:.1f} s")
    print(f"  ratio progress / quiet: {progress / quiet:.3f}")
    print(f"  the display's own work: {min(shares):.2%}-{max(shares):.2%} of the sweep's wall time")


if __name__ == "__main__":
    main()
