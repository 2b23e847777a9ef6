"""The ~360-network ANN search as one `retarget-lab -m` command through the sweeper, then its report.

    .venv/bin/python benchmarks/ann_sweep.py                  # sweeps/ann_search as it is (population, 5000 epochs)
    .venv/bin/python benchmarks/ann_sweep.py --epochs 2000    # shorter networks
    .venv/bin/python benchmarks/ann_sweep.py --storage-dir /dev/shm   # the storage file on tmpfs (no fsync)
    .venv/bin/python benchmarks/ann_sweep.py --subset 0       # skip the one-job-per-trial comparison
    .venv/bin/python benchmarks/ann_sweep.py --sqlite         # SQLite instead of the sweep file's journal file

Ours: `retarget-lab -m +sweeps=ann_search` with `hydra.sweeper.population=true` (the sweep file's setting): every
trial of the batch trains in one job as one population, reports its own coarse curve to Optuna, writes its own
folder. Then `retarget-lab-report` on the sweep. The peer: the same sweep with population off (one Hydra job per
trial, as before), run on `--subset` trials and scaled to the grid. Also: the storage's cost per trial (writes
per trial counted in the study; the time of one write measured on the same file system), and peak memory (the
largest child process, from getrusage).
"""

from __future__ import annotations

import _common

_common.clean_blas_env()

import argparse  # noqa: E402
import os  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import optuna  # noqa: E402

from retarget_lab.sweep.trial import open_storage  # noqa: E402

BIN = Path(sys.executable).parent
STUDY = "ann_search"


def run(*args: str) -> float:
    started = time.perf_counter()
    done = subprocess.run([str(BIN / args[0]), *args[1:]], capture_output=True, text=True)
    seconds = time.perf_counter() - started
    if done.returncode != 0:
        sys.exit(f"{' '.join(args)} failed:\n{done.stderr[-3000:]}")
    return seconds


def storage_url(storage_dir: Path, name: str, journal: bool) -> str:
    return f"journal:{storage_dir / (name + '.journal')}" if journal else f"sqlite:///{storage_dir / (name + '.db')}"


def sweep(out: Path, storage: str, *overrides: str) -> float:
    return run(
        "retarget-lab",
        "-m",
        "+sweeps=ann_search",
        f"hydra.sweep.dir={out}",
        f"hydra.sweeper.storage={storage}",
        *overrides,
    )


def write_cost(storage_dir: Path, writes: int = 200) -> tuple[float, float]:
    """Seconds per intermediate value and per user attr on a fresh SQLite file in `storage_dir`."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    path = storage_dir / "write_cost.db"
    storage = optuna.storages.RDBStorage(f"sqlite:///{path}")
    trial = optuna.create_study(storage=storage).ask()
    started = time.perf_counter()
    for step in range(writes):
        trial.report(0.1, step)
    report = (time.perf_counter() - started) / writes
    started = time.perf_counter()
    for k in range(writes):
        trial.set_user_attr(f"k{k}", 0.1)
    attr = (time.perf_counter() - started) / writes
    storage.engine.dispose()
    path.unlink()
    return report, attr


def batched_write_cost(storage_dir: Path, trials: int = 360, values: int = 21, attrs: int = 16) -> float:
    """Seconds per row when `trials` trials' values and attrs go through `write_trials` (one transaction per
    call, as a population job writes them: one call per reported epoch, one for all attrs)."""
    from retarget_lab.sweep.trial import write_trials

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    path = storage_dir / "batched_cost.db"
    storage = optuna.storages.RDBStorage(f"sqlite:///{path}")
    study = optuna.create_study(storage=storage)
    ids = [study.ask()._trial_id for _ in range(trials)]
    started = time.perf_counter()
    for step in range(values):
        write_trials(storage, [(t, step, 0.1) for t in ids], [])
    write_trials(storage, [], [(t, f"k{k}", 0.1) for t in ids for k in range(attrs)])
    seconds = (time.perf_counter() - started) / (trials * (values + attrs))
    storage.engine.dispose()
    path.unlink()
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=None, help="model.epochs (default: the sweep file's 5000)")
    parser.add_argument("--report-every", type=int, default=None, help="trial.report_every (default: the sweep's)")
    parser.add_argument("--subset", type=int, default=12, help="trials of the population-off comparison (0: skip)")
    parser.add_argument("--storage-dir", type=Path, default=None, help="folder of the storage files (default: tmp)")
    parser.add_argument("--sqlite", action="store_true", help="SQLite storage instead of the sweep file's journal file")
    args = parser.parse_args()
    _common.print_machine()
    work = Path(tempfile.mkdtemp(prefix="ann_sweep_"))
    storage_dir = args.storage_dir or work
    storage_dir.mkdir(parents=True, exist_ok=True)
    extra = [f"model.epochs={args.epochs}"] if args.epochs else []
    extra += [f"trial.report_every={args.report_every}"] if args.report_every else []
    print(f"sweep dir {work}, storage in {storage_dir}, overrides {extra or 'none'}")

    pop = work / "population"
    url = storage_url(storage_dir, "population", journal=not args.sqlite)
    ours = sweep(pop, url, *extra)
    report = run("retarget-lab-report", "--storage", url, "--out", str(work / "report"))
    rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    study = optuna.load_study(study_name=STUDY, storage=open_storage(url))
    trials = study.get_trials(deepcopy=False)
    states = {s: sum(t.state.name == s for t in trials) for s in ("COMPLETE", "PRUNED", "FAIL")}
    values = sum(len(t.intermediate_values) for t in trials) / len(trials)
    attrs = sum(len(t.user_attrs) for t in trials) / len(trials)
    print(
        f"population sweep: {len(trials)} trials {states}: {ours:.1f} s; report {report:.1f} s; "
        f"together {ours + report:.1f} s (target <= 60 s, issue 11); peak RSS of a child {rss:.0f} MB"
    )

    per_report, per_attr = write_cost(storage_dir)
    batched = batched_write_cost(storage_dir, len(trials), round(values), round(attrs))
    print(
        f"storage: {values:.0f} intermediate values + {attrs:.0f} user attrs per trial. One at a time (a "
        f"single-trial job): one report {per_report * 1e3:.2f} ms, one user attr {per_attr * 1e3:.2f} ms on "
        f"{storage_dir}: ~{(values * per_report + attrs * per_attr) * 1e3:.0f} ms per trial "
        f"(~{(values * per_report + attrs * per_attr) * len(trials):.0f} s for the sweep). Batched (a "
        f"population job): {batched * 1e3:.3f} ms per row, ~{batched * (values + attrs) * len(trials):.1f} s "
        "for the sweep; besides both, the sweeper's ask and tell"
    )
    epochs = args.epochs or 5000
    for every in (1, 10, 50, 250):
        n = -(-epochs // every) + (epochs % every != 0)
        print(
            f"  report_every={every:<4} {n:5d} values per trial: {n * per_report:7.2f} s per trial, "
            f"{n * per_report * len(trials) / 60:6.1f} min for {len(trials)} trials"
        )

    if args.subset:
        single = work / "single"
        peer = sweep(
            single,
            storage_url(storage_dir, "single", journal=not args.sqlite),
            *extra,
            "hydra.sweeper.population=false",
            "hydra.sweeper.n_jobs=1",
            f"hydra.sweeper.n_trials={args.subset}",
        )
        scaled = peer * len(trials) / args.subset
        print(
            f"population off (one job per trial): {args.subset} trials {peer:.1f} s, scaled to {len(trials)}: "
            f"{scaled:.0f} s; ratio {scaled / ours:.1f}x"
        )
    if not os.environ.get("KEEP"):
        shutil.rmtree(work, ignore_errors=True)
        for db in ("population.db", "single.db", "population.journal", "single.journal"):
            (storage_dir / db).unlink(missing_ok=True)


if __name__ == "__main__":
    main()
