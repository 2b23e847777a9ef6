"""The paper's ANN search on the throwaway SLURM cluster, its study in an Optuna journal on a (here local) shared
folder vs on the cluster's PostgreSQL server (docs/cluster.md, "A site without a database").

    bash scripts/cluster.sh up
    .venv/bin/python benchmarks/journal_vs_postgres.py                      # 344 trials x 500 epochs
    .venv/bin/python benchmarks/journal_vs_postgres.py --epochs 5000 --report-every 250

Both runs are `retarget-lab -m +sweeps=ann_search hydra/launcher=slurm hydra.sweeper.population_size=172`: two
SLURM jobs of 172 trials (1 CPU, 1 worker each), in flight together, every `--report-every` epochs one write of
all a job's trials' values (`write_trials`). The journal with `hydra.sweeper.journal_lock=open`. Alternating, each
in its own study and folder; the wall time of each command (sweeper start to the last trial told), the number
of writes, and a check that both stored the same value for every trial.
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


def sweep(storage: str, study: str, out: Path, epochs: int, every: int, extra: tuple[str, ...]) -> float:
    args = [
        str(BIN / "retarget-lab"),
        "-m",
        "+sweeps=ann_search",
        "hydra/launcher=slurm",
        "hydra.sweeper.population_size=172",
        "hydra.launcher.cpus_per_task=1",
        "trial.workers=1",
        f"trial.report_every={every}",
        f"hydra.sweeper.storage={storage}",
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


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--epochs", type=int, default=500)
    parser.add_argument("--report-every", type=int, default=50)
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    _common.print_machine()
    url = cluster_url()
    work = Path(tempfile.mkdtemp(prefix="journal_vs_pg_"))
    times: dict[str, list[float]] = {"journal": [], "postgresql": []}
    stored: dict[str, dict[str, float]] = {}
    for rep in range(args.repeat):
        order = list(times) if rep % 2 == 0 else list(times)[::-1]
        for mode in order:
            study = f"bench_{mode}_{uuid.uuid4().hex[:6]}"
            out = work / study
            storage = str(work / "shared" / f"{study}.journal") if mode == "journal" else url
            extra = ("hydra.sweeper.journal_lock=open",) if mode == "journal" else ()
            load = os.getloadavg()[0]
            seconds = sweep(storage, study, out, args.epochs, args.report_every, extra)
            times[mode].append(seconds)
            stored[mode] = values(storage, study)
            size = f", journal {Path(storage).stat().st_size / 1e6:.1f} MB" if mode == "journal" else ""
            print(f"{mode}: {seconds:.1f} s (load before {load:.2f}){size}")
    a, b = stored["journal"], stored["postgresql"]
    same = a.keys() == b.keys() and all(math.isclose(a[k], b[k], rel_tol=1e-9) for k in a)
    print(f"{len(a)} trials; every value equal in both runs: {same}")
    journal, pg = (min(times[m]) for m in times)
    print(f"journal {journal:.1f} s, PostgreSQL {pg:.1f} s: the journal takes {journal / pg:.2f}x PostgreSQL's time")


if __name__ == "__main__":
    main()
