"""Memory and disk of a 360-trial ANN search's curves: `load_sweep` and the report's tables, before and after.

    .venv/bin/python benchmarks/load_sweep_memory.py              # 360 trials x 5000 epochs x 3 splits
    .venv/bin/python benchmarks/load_sweep_memory.py --trials 36  # a tenth, quicker

Builds a sweep directory shaped like `sweeps/ann_search`'s (an Optuna journal file, 360 COMPLETE trials, one job
folder each with config.json, metrics.json and a per-epoch train/val/test curve of one region: 5.4 million curve
rows), twice: with the jobs' curves as curves.parquet (the default now) and as curves.csv (before). Then, each
in a fresh child process, loads it with `load_sweep` (ours: only the curve columns the tables use, categories and
int32) and with the loader as it was (the peer: every column of every curves.csv, object strings, one concat),
and prints for each: the bytes the tables hold (pandas `memory_usage(deep=True)`), the peak RSS growth during
the load (getrusage), and the time. Also the disk: the jobs' curve files and the report's curves.parquet /
curves.csv.
"""

from __future__ import annotations

import _common

_common.clean_blas_env()

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

REGIONS = ("upper", "eyes", "lower")
SPLITS = ("train", "val", "test")
COLUMNS = ["study", "trial", "region", "split", "epoch", "mse", "source"]


def build(sweep: Path, trials: int, epochs: int, fmt: str) -> None:
    """A sweep dir of `trials` finished one-region ANN jobs with full curves in format `fmt`."""
    import optuna
    from optuna.distributions import CategoricalDistribution
    from optuna.trial import TrialState, create_trial

    from retarget_lab.io.run_files import write_csv, write_json, write_parquet
    from retarget_lab.sweep.trial import open_storage

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sweep.mkdir(parents=True)
    storage = open_storage(f"journal:{sweep / 'optuna.journal'}")
    study = optuna.create_study(study_name="ann_search", storage=storage)
    rng = np.random.default_rng(0)
    write = write_parquet if fmt == "parquet" else write_csv
    dist = {"region": CategoricalDistribution(list(REGIONS))}
    epoch = np.arange(1, epochs + 1)
    for number in range(trials):
        region = REGIONS[number % 3]
        job = sweep / str(number)
        # a decaying MSE with noise: full-precision floats, as a real curve (a CSV cell of ~20 characters)
        mse = {split: 0.05 * np.exp(-epoch / 2000) + 0.01 * rng.random(epochs) for split in SPLITS}
        parts = [pd.DataFrame({"epoch": epoch, "region": region, "split": s, "mse": mse[s]}) for s in SPLITS]
        write(job / f"curves.{fmt}", pd.concat(parts, ignore_index=True))
        config = {
            "model": {"name": "ann", "hidden": [10, 10], "epochs": epochs},
            "region": region,
            "preprocess": {"pca_variance": 0.85},
            "objective": "val",
        }
        write_json(job / "config.json", config)
        write_json(job / "metrics.json", {"regions": [region]})
        attrs = {"job_dir": str(job), f"mse/test/{region}": 0.02, f"mse/val/{region}": 0.02}
        study.add_trial(
            create_trial(
                state=TrialState.COMPLETE, value=0.02, params={"region": region}, distributions=dist, user_attrs=attrs
            )
        )


def old_load(sweep: Path) -> pd.DataFrame:
    """The peer: how load_sweep built its curves table before (every column of each curves.csv, one concat)."""
    import optuna

    from retarget_lab.sweep.trial import open_storage

    storage = open_storage(f"journal:{sweep / 'optuna.journal'}")
    frames = []
    for trial in optuna.load_study(study_name="ann_search", storage=storage).get_trials(deepcopy=False):
        curves = pd.read_csv(Path(trial.user_attrs["job_dir"]) / "curves.csv")
        frames.append(curves.assign(study="ann_search", trial=trial.number, source="job")[COLUMNS])
    return pd.concat(frames, ignore_index=True)


def measure(sweep: Path, how: str) -> dict:
    """In this (fresh) process: load and report held bytes, peak RSS growth and seconds."""
    import optuna  # noqa: F401 - imported before the baseline, as load_sweep imports it

    from retarget_lab.reports.tables import load_sweep
    from retarget_lab.sweep.trial import open_storage  # noqa: F401

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    started = time.perf_counter()
    if how == "ours":
        tables = load_sweep(sweep)
        frames = [tables.trials, tables.curves, tables.shape_search]
        rows = len(tables.curves)
    else:
        curves = old_load(sweep)
        frames, rows = [curves], len(curves)
    seconds = time.perf_counter() - started
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
    held = sum(int(f.memory_usage(deep=True).sum()) for f in frames)
    return {"held_mb": held / 1e6, "peak_rss_growth_mb": peak / 1e3, "seconds": seconds, "curve_rows": rows}


def child(sweep: Path, how: str) -> dict:
    cmd = [sys.executable, __file__, "--measure", str(sweep), "--how", how]
    done = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def du(paths) -> float:
    return sum(p.stat().st_size for p in paths) / 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--trials", type=int, default=360)
    p.add_argument("--epochs", type=int, default=5000)
    p.add_argument("--measure", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--how", default="ours", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.measure:
        print(json.dumps(measure(args.measure, args.how)))
        return
    _common.print_machine()
    root = Path(tempfile.mkdtemp(prefix="load_sweep_memory."))
    try:
        for fmt in ("parquet", "csv"):
            t = time.perf_counter()
            build(root / fmt, args.trials, args.epochs, fmt)
            files = list((root / fmt).glob(f"*/curves.{fmt}"))
            print(
                f"built {args.trials} jobs with curves.{fmt} in {time.perf_counter() - t:.0f} s: "
                f"{du(files):.0f} MB of job curves"
            )
        results = {
            "ours, jobs' curves.parquet": child(root / "parquet", "ours"),
            "ours, jobs' curves.csv": child(root / "csv", "ours"),
            "peer (the loader before), jobs' curves.csv": child(root / "csv", "old"),
        }
        for name, r in results.items():
            print(
                f"{name}: {r['curve_rows']} curve rows, tables hold {r['held_mb']:.0f} MB, peak RSS growth "
                f"{r['peak_rss_growth_mb']:.0f} MB, {r['seconds']:.1f} s"
            )
        ours, peer = results["ours, jobs' curves.parquet"], results["peer (the loader before), jobs' curves.csv"]
        print(
            f"held: peer / ours = {peer['held_mb'] / ours['held_mb']:.1f}x; peak RSS growth: "
            f"{peer['peak_rss_growth_mb'] / ours['peak_rss_growth_mb']:.1f}x"
        )
        from retarget_lab.reports.tables import load_sweep

        out = root / "report"
        load_sweep(root / "parquet").write(out, curves_csv=True)
        print(
            f"report: curves.parquet {du([out / 'curves.parquet']):.0f} MB, curves.csv (only with --curves-csv) "
            f"{du([out / 'curves.csv']):.0f} MB"
        )
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
