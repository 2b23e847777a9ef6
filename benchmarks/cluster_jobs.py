"""The paper's ANN search on the throwaway SLURM cluster with a PostgreSQL study: 1 job vs 2 concurrent jobs.

    bash scripts/cluster.sh up
    .venv/bin/python benchmarks/cluster_jobs.py                 # sweeps/ann_search as it is: 344 trials, 5000 epochs
    .venv/bin/python benchmarks/cluster_jobs.py --epochs 1000   # shorter networks

Both runs are `retarget-lab -m +sweeps=ann_search hydra/launcher=slurm hydra.sweeper.storage=postgresql://...`:
- 1 job: the whole grid as one population job (`hydra.sweeper.population_size` null) with 2 CPUs and
  `trial.workers=2` (two bucket threads), as on one machine;
- 2 jobs: `hydra.sweeper.population_size=172`, two jobs of 172 trials with 1 CPU and 1 worker each, in flight
  together on the node's 2 CPUs.
Alternating, each in its own study; the wall time of each command (sweeper start to the last trial told), the
jobs' SLURM start and end (sacct), and a check that both runs stored the same value for every trial.
"""

from __future__ import annotations

import _common

_common.clean_blas_env()

import argparse  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import uuid  # noqa: E402
from pathlib import Path  # noqa: E402

from _cluster import cluster_url, values  # noqa: E402

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
MODES = {
    "1 job": ("hydra.launcher.cpus_per_task=2", "trial.workers=2"),
    "2 jobs": ("hydra.sweeper.population_size=172", "hydra.launcher.cpus_per_task=1", "trial.workers=1"),
}


def sweep(url: str, study: str, out: Path, epochs: int, extra: tuple[str, ...]) -> float:
    args = [
        str(BIN / "retarget-lab"),
        "-m",
        "+sweeps=ann_search",
        "hydra/launcher=slurm",
        f"hydra.sweeper.storage={url}",
        f"hydra.sweeper.study_name={study}",
        f"hydra.sweep.dir={out}",
        f"model.epochs={epochs}",
        "hydra.sweeper.console=quiet",
        *extra,
    ]
    started = time.perf_counter()
    done = subprocess.run(args, capture_output=True, text=True)
    seconds = time.perf_counter() - started
    if done.returncode != 0:
        sys.exit(f"{' '.join(args)} failed:\n{done.stderr[-3000:]}")
    return seconds


def spans(out: Path) -> list[str]:
    """Each SLURM job of the sweep: id, CPUs, start, end (from the accounting, a moment after the results)."""
    ids = sorted({p.name.split("_")[0] for p in (out / ".submitit").iterdir() if not p.name.startswith(".")})
    for _ in range(60):
        rows = subprocess.run(
            ["sacct", "-n", "-X", "-P", "-o", "JobID,AllocCPUS,Start,End", *[f"-j{i}" for i in ids]],
            capture_output=True,
            text=True,
        ).stdout.split()
        if rows and all("Unknown" not in r for r in rows):
            return rows
        time.sleep(1)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--epochs", type=int, default=5000)
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    _common.print_machine()
    url = cluster_url()
    work = Path(tempfile.mkdtemp(prefix="cluster_jobs_"))
    times: dict[str, list[float]] = {mode: [] for mode in MODES}
    stored: dict[str, dict[str, float]] = {}
    for rep in range(args.repeat):
        order = list(MODES) if rep % 2 == 0 else list(MODES)[::-1]
        for mode in order:
            study = f"bench_{mode.replace(' ', '')}_{uuid.uuid4().hex[:6]}"
            out = work / study
            load = os.getloadavg()[0]
            seconds = sweep(url, study, out, args.epochs, MODES[mode])
            times[mode].append(seconds)
            stored[mode] = values(url, study)
            print(f"{mode}: {seconds:.1f} s (load before {load:.2f}); jobs (id|CPUs|start|end): {spans(out)}")
    a, b = (stored[m] for m in MODES)
    same = a.keys() == b.keys() and all(math.isclose(a[k], b[k], rel_tol=1e-9) for k in a)
    print(f"{len(a)} trials; every value equal in both runs: {same}")
    one, two = (min(times[m]) for m in MODES)
    print(f"1 job {one:.1f} s, 2 jobs {two:.1f} s: 2 jobs take {two / one:.2f}x the time of 1 job")


if __name__ == "__main__":
    main()
