"""The ~360-network ANN search as one `retarget-lab -m` command through the sweeper, then its report.

    .venv/bin/python benchmarks/ann_sweep.py                  # sweeps/ann_search as it is (population, 5000 epochs)
    .venv/bin/python benchmarks/ann_sweep.py --epochs 2000    # shorter networks
    .venv/bin/python benchmarks/ann_sweep.py --storage-dir /dev/shm   # the storage file on tmpfs (no fsync)
    .venv/bin/python benchmarks/ann_sweep.py --subset 0       # skip the one-job-per-trial comparison
    .venv/bin/python benchmarks/ann_sweep.py --sqlite         # SQLite instead of the sweep file's journal file
    .venv/bin/python benchmarks/ann_sweep.py --against house --epochs 2 --pairs 2   # CPU: this src/ vs house's
    .venv/bin/python benchmarks/ann_sweep.py --batch --against 10ef049 --pairs 1     # the full-batch search

`--against REV`: the sweep and its report with this checkout's `src/` and with REV's (`git archive`, on
PYTHONPATH, which comes before the editable install), in alternating pairs (new, old, old, new, ...), each a
fresh process, after one untimed 4-trial sweep of each (numba caches its kernels per source path: REV's compile
there). CPU seconds (user + sys of the child, from getrusage) beside the wall time, since the machine is shared.
Both runs use `hydra.sweeper.sampler.seed=0`, so that the same grid point gets the same trial number; then
every trial's metrics.json (less `fit_seconds` and `provenance`) and the report's tables (less the timing and
folder columns) must be equal, value for value, or the benchmark fails.
"""

from __future__ import annotations

import _common

_common.clean_blas_env()

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import resource  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import optuna  # noqa: E402
import pandas as pd  # noqa: E402

from retarget_lab.sweep.trial import open_storage  # noqa: E402

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
STUDY = "ann_search"
VOLATILE_METRICS = ("fit_seconds", "provenance")  # timings and the code's own version
VOLATILE_COLUMNS = ("datetime_start", "datetime_complete", "duration_s", "fit_seconds", "job_dir")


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


def cpu_run(env: dict, *args: str) -> tuple[float, float]:
    """(wall, CPU) seconds of one child process: user + sys from getrusage (this process waits for it)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    done = subprocess.run([str(BIN / args[0]), *args[1:]], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        sys.exit(f"{' '.join(args)} failed:\n{done.stderr[-3000:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def trial_metrics(sweep_dir: Path) -> dict[int, str]:
    """trial number -> its metrics.json (less the volatile keys), as canonical JSON text."""
    out = {}
    for path in sweep_dir.glob("batch_*/trial_*/metrics.json"):
        metrics = {k: v for k, v in json.loads(path.read_text()).items() if k not in VOLATILE_METRICS}
        out[int(path.parent.name.removeprefix("trial_"))] = json.dumps(metrics, sort_keys=True)
    return out


def report_tables(report_dir: Path, sweep_dir: Path, url: str) -> dict[str, str]:
    """The report's tables (less timing and folder columns) and summary.md (the run's paths made neutral)."""
    out = {}
    for path in sorted(report_dir.glob("*.parquet")):
        table = pd.read_parquet(path)
        table = table.drop(columns=[c for c in VOLATILE_COLUMNS if c in table.columns])
        out[path.name] = table.to_csv(index=False, float_format="%.17g")  # every bit of every float
    summary = (report_dir / "summary.md").read_text()
    for path, neutral in ((url, "STORAGE"), (str(report_dir), "REPORT"), (str(sweep_dir), "SWEEP")):
        summary = summary.replace(path, neutral)
    out["summary.md"] = summary
    return out


def against(rev: str, extra: list[str], pairs: int, storage_dir: Path, work: Path) -> None:
    """The sweep + report with this checkout's src/ and with REV's, alternating; then the outputs compared."""
    old = work / "old"
    archive = subprocess.run(["git", "archive", rev, "src"], cwd=ROOT, capture_output=True, check=True).stdout
    old.mkdir()
    subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
    codes = {"this checkout": ROOT / "src", rev: old / "src"}
    seconds: dict[str, list[tuple[float, float, float, float]]] = {label: [] for label in codes}
    outputs: dict[str, tuple[dict, dict]] = {}
    for src in codes.values():  # untimed: numba caches its kernels per source path, so REV's compile here
        warm = work / f"warm_{'new' if src == ROOT / 'src' else 'old'}"
        env = {**os.environ, "PYTHONPATH": str(src)}
        args = ("-m", "+sweeps=ann_search", f"hydra.sweep.dir={warm}", "hydra.sweeper.n_trials=4", "model.epochs=2")
        cpu_run(env, "retarget-lab", *args, f"hydra.sweeper.storage={storage_url(storage_dir, warm.name, True)}")
    for i in range(pairs):
        order = list(codes.items()) if i % 2 == 0 else list(codes.items())[::-1]
        for label, src in order:
            env = {**os.environ, "PYTHONPATH": str(src)}
            name = f"{'new' if src == ROOT / 'src' else 'old'}{i}"
            sweep_dir, report_dir = work / name, work / f"{name}_report"
            url = storage_url(storage_dir, name, journal=True)
            load = os.getloadavg()[0]
            args = ("-m", "+sweeps=ann_search", f"hydra.sweep.dir={sweep_dir}", f"hydra.sweeper.storage={url}")
            sweep_wall, sweep_cpu = cpu_run(env, "retarget-lab", *args, "hydra.sweeper.sampler.seed=0", *extra)
            report_wall, report_cpu = cpu_run(env, "retarget-lab-report", "--storage", url, "--out", str(report_dir))
            seconds[label].append((sweep_cpu, report_cpu, sweep_wall, report_wall))
            print(
                f"{label:>14}: sweep {sweep_cpu:6.2f} s CPU ({sweep_wall:6.1f} s wall), report {report_cpu:5.2f} s "
                f"CPU ({report_wall:5.1f} s wall), together {sweep_cpu + report_cpu:6.2f} s CPU; load {load:.1f} -> "
                f"{os.getloadavg()[0]:.1f}",
                flush=True,
            )
            if label not in outputs:
                outputs[label] = (trial_metrics(sweep_dir), report_tables(report_dir, sweep_dir, url))
    for part in (0, 1):
        new, base = (min(s[part] for s in seconds[label]) for label in codes)
        print(f"{('sweep', 'report')[part]} CPU, best of {pairs}: this checkout {new:.2f} s, {rev} {base:.2f} s")
    new, base = (min(s[0] + s[1] for s in seconds[label]) for label in codes)
    print(f"together, best of {pairs}: {new:.2f} s vs {base:.2f} s CPU: {base - new:.2f} s less ({base / new:.2f}x)")
    (new_trials, new_tables), (old_trials, old_tables) = (outputs[label] for label in codes)
    if not new_trials or new_trials.keys() != old_trials.keys():
        sys.exit(f"different trials: {len(new_trials)} vs {len(old_trials)}")
    differ = [n for n in sorted(new_trials) if new_trials[n] != old_trials[n]]
    tables = [name for name in old_tables if new_tables.get(name) != old_tables[name]]
    print(
        f"outputs: {len(new_trials) - len(differ)} of {len(new_trials)} trials' metrics.json equal, report tables "
        f"{', '.join(old_tables)}: {'all equal' if not tables else 'DIFFER: ' + ', '.join(tables)}"
    )
    if differ or tables:
        sys.exit(f"the outputs differ: trials {differ[:10]}, tables {tables}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=None, help="model.epochs (default: the sweep file's 5000)")
    parser.add_argument("--report-every", type=int, default=None, help="trial.report_every (default: the sweep's)")
    parser.add_argument("--subset", type=int, default=12, help="trials of the population-off comparison (0: skip)")
    parser.add_argument("--storage-dir", type=Path, default=None, help="folder of the storage files (default: tmp)")
    parser.add_argument("--sqlite", action="store_true", help="SQLite storage instead of the sweep file's journal file")
    parser.add_argument("--against", metavar="REV", help="CPU seconds of this checkout's src/ vs REV's, outputs equal")
    parser.add_argument("--pairs", type=int, default=2, help="with --against: alternating pairs of runs")
    parser.add_argument("--batch", action="store_true", help="the full-batch search: model.trainer=batch, init=uniform")
    args = parser.parse_args()
    _common.print_machine()
    work = Path(tempfile.mkdtemp(prefix="ann_sweep_"))
    storage_dir = args.storage_dir or work
    storage_dir.mkdir(parents=True, exist_ok=True)
    extra = [f"model.epochs={args.epochs}"] if args.epochs else []
    extra += [f"trial.report_every={args.report_every}"] if args.report_every else []
    extra += ["model.trainer=batch", "model.init=uniform"] if args.batch else []
    print(f"sweep dir {work}, storage in {storage_dir}, overrides {extra or 'none'}")
    if args.against:
        against(args.against, extra, args.pairs, storage_dir, work)
        if not os.environ.get("KEEP"):
            shutil.rmtree(work, ignore_errors=True)
        return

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
