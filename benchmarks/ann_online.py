"""The paper's ANN search trained as PyBrain trained it (trainer="online"), against its two peers, in one run.

    .venv/bin/python benchmarks/ann_online.py                 # 5000 epochs; peers on every 43rd network
    .venv/bin/python benchmarks/ann_online.py --epochs 1000 --every 20 --peer-epochs 50
    .venv/bin/python benchmarks/ann_online.py --batch         # also the full-batch search, old and new code

Ours: `paper_ann_search(session, epochs)` with its defaults (the paper's preset: per-sample backprop, N(0, 1)
weights), train/val/test MSE after every epoch, `workers` threads. The peers, each on every k-th network of the
same search (same inputs, targets, topology), for `--peer-epochs` epochs, their seconds per epoch scaled to
(all networks) x (epochs); wall clock and CPU time (all threads: the fairer ratio on a shared machine):
- scikit-learn `MLPRegressor(solver="sgd", batch_size=1, momentum=0, shuffle=True, learning_rate_init=0.01,
  activation="logistic", alpha=0)`: `fit` alone, no curves;
- PyBrain itself (`BackpropTrainer(learningrate=0.01, momentum=0.)`, pybrain3 in `.pybrain-venv/`, run by
  benchmarks/pybrain_epochs.py): `trainer.train()` alone, no curves.
`--against REV` times our online search alone with this checkout's `src/` and with REV's (`git archive`), each in
its own fresh process, alternating, twice each: the CPU-time ratio of two versions measured in one run.
`--batch` also times the full-batch search (trainer="batch", init="uniform") with this checkout's
`train_population` and with the one before issue 11 (git show 39b9a43), interleaved, to show it did not get slower.
"""

from __future__ import annotations

import _common

_common.clean_blas_env()

import argparse  # noqa: E402
import importlib.util  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from sklearn.exceptions import ConvergenceWarning  # noqa: E402
from sklearn.neural_network import MLPRegressor  # noqa: E402

import retarget_lab.experiments.search as search  # noqa: E402
from retarget_lab.data.embedded import make_session  # noqa: E402
from retarget_lab.experiments.search import PAPER_VARIANCES, encode_session, paper_ann_search  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PYBRAIN = ROOT / ".pybrain-venv" / "bin" / "python"
BEFORE = "39b9a43"  # the last commit before issue 11 (full-batch train_population as it was)


def sklearn_online(hidden: tuple[int, ...], epochs: int) -> MLPRegressor:
    return MLPRegressor(
        hidden_layer_sizes=hidden, solver="sgd", batch_size=1, activation="logistic", learning_rate_init=0.01,
        momentum=0.0, nesterovs_momentum=False, alpha=0.0, max_iter=epochs, tol=0.0, n_iter_no_change=epochs + 1,
        shuffle=True, random_state=0,
    )  # fmt: skip


def old_train_population():
    """train_population as of BEFORE, loaded from git into its own module."""
    source = subprocess.run(
        ["git", "show", f"{BEFORE}:src/retarget_lab/models/population.py"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    # the one name of today's ANNRegressor that it calls and that issue 18 made public
    source = source.replace("._check_params()", ".check_params()")
    path = Path(tempfile.mkdtemp()) / "population_before.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("population_before", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["population_before"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def ratios(peer: float, peer_cpu: float, ours: float, ours_cpu: float) -> str:
    if math.isnan(ours):  # --no-ours: nothing of ours was timed in this run, so there is no ratio to print
        return "no ratio (--no-ours)"
    return f"ours {peer / ours:.0f}x wall, {peer_cpu / ours_cpu:.0f}x CPU"


def against(rev: str, epochs: int, workers: int) -> None:
    """Our online search with this checkout's src/ and with REV's, alternating, each run in its own process."""
    old = Path(tempfile.mkdtemp())
    archive = subprocess.run(["git", "archive", rev, "src"], cwd=ROOT, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
    cpu: dict[str, list[float]] = {"this checkout": [], rev: []}
    for label, src in [("this checkout", ROOT / "src"), (rev, old / "src")] * 2:
        env = {**os.environ, "PYTHONPATH": str(src)}
        cmd = [sys.executable, __file__, "--only-ours", "--epochs", str(epochs), "--workers", str(workers)]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
        line = next(x for x in out.splitlines() if x.startswith("ours"))
        cpu[label].append(float(line.split(" s CPU")[0].rsplit(" ", 1)[1]))
        print(f"{label} ({next(x for x in out.splitlines() if x.startswith('code:'))[6:]}): {line}", flush=True)
    new, base = min(cpu["this checkout"]), min(cpu[rev])
    print(f"CPU time, best of 2: this checkout {new:.2f} s, {rev} {base:.2f} s: {base / new:.2f}x less CPU")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=5000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--every", type=int, default=43, help="peers on every k-th network (default 43: 8 of 344)")
    parser.add_argument("--peer-epochs", type=int, default=100, help="epochs each peer network is timed for")
    parser.add_argument("--batch", action="store_true", help="also the full-batch search, before and after")
    parser.add_argument("--no-ours", action="store_true", help="skip our online search (peers / --batch only)")
    parser.add_argument("--only-ours", action="store_true", help="our online search only, no peers")
    parser.add_argument("--against", metavar="REV", help="our online search, this checkout's src/ vs REV's")
    args = parser.parse_args()
    _common.print_machine()
    if args.against:
        return against(args.against, args.epochs, args.workers)
    print(f"code: {Path(search.__file__).parents[1]}")
    session = make_session()
    paper_ann_search(session, variances=(0.85,), regions=["upper"], epochs=2)  # numba compiles (cached after)

    if args.no_ours:
        nets, ours, ours_cpu = paper_ann_search(session, epochs=1).networks, float("nan"), float("nan")
    else:
        started, cpu = time.perf_counter(), time.process_time()
        result = paper_ann_search(session, epochs=args.epochs, workers=args.workers)
        ours, ours_cpu = time.perf_counter() - started, time.process_time() - cpu
        nets = result.networks
        print(
            f"ours (online, pybrain init), workers={args.workers}: {len(nets)} networks x {args.epochs} epochs, "
            f"{len(result.curves):,} curve rows: {ours:.2f} s wall, {ours_cpu:.2f} s CPU (all threads), "
            f"peak RSS {_common.peak_rss_mb():.0f} MB"
        )
    if args.only_ours:
        return

    encoded = {v: encode_session(session, v)[1] for v in PAPER_VARIANCES}
    picked = nets.iloc[:: args.every]
    scale = len(nets) / len(picked) * args.epochs  # seconds per epoch of the picked networks -> the whole search
    sk_per_epoch, sk_cpu, blobs = [], [], {"epochs": args.peer_epochs}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for k, row in enumerate(picked.itertuples()):
            x, y = encoded[row.pca_variance]["train"][row.region]
            hidden = tuple(int(h) for h in row.hidden.split("-"))
            t, cpu = time.perf_counter(), time.process_time()
            sklearn_online(hidden, args.peer_epochs).fit(x, y)
            sk_per_epoch.append((time.perf_counter() - t) / args.peer_epochs)
            sk_cpu.append((time.process_time() - cpu) / args.peer_epochs)
            blobs |= {f"X{k}": x, f"Y{k}": y, f"sizes{k}": [x.shape[1], *hidden, y.shape[1]]}
    sk, sk_c = sum(sk_per_epoch) * scale, sum(sk_cpu) * scale
    print(
        f"sklearn MLPRegressor sgd batch_size=1 (fit, no curves): {np.mean(sk_per_epoch) * 1e3:.2f} ms/epoch "
        f"on {len(picked)} networks -> {sk:.0f} s wall ({sk_c:.0f} s CPU) for the search; "
        f"{ratios(sk, sk_c, ours, ours_cpu)}"
    )
    if PYBRAIN.exists():
        with tempfile.TemporaryDirectory() as tmp:
            np.savez(Path(tmp) / "in.npz", **blobs)
            subprocess.run(
                [str(PYBRAIN), str(ROOT / "benchmarks" / "pybrain_epochs.py"), f"{tmp}/in.npz", f"{tmp}/out.npz"],
                check=True,
            )
            with np.load(f"{tmp}/out.npz") as out:
                pb_per_epoch, pb_cpu = out["per_epoch"], out["cpu_per_epoch"]
        pb, pb_c = pb_per_epoch.sum() * scale, pb_cpu.sum() * scale
        print(
            f"PyBrain BackpropTrainer (train(), no curves): {pb_per_epoch.mean() * 1e3:.2f} ms/epoch on "
            f"{len(picked)} networks -> {pb:.0f} s wall ({pb_c:.0f} s CPU) for the search; "
            f"{ratios(pb, pb_c, ours, ours_cpu)}"
        )
    else:
        print(f"PyBrain: no side venv at {PYBRAIN} (see .ci/run): skipped")

    if args.batch:
        before, after = old_train_population(), search.train_population

        def train_before(specs, *rest, **options):  # the old module's own NetSpec (it has no trainer field)
            fields = before.NetSpec.__dataclass_fields__
            return before.train_population(
                [before.NetSpec(**{f: getattr(s, f) for f in fields}) for s in specs], *rest, **options
            )

        for label, trainer in [("after", after), ("before", train_before)] * 2:
            search.train_population = trainer
            t = time.perf_counter()
            paper_ann_search(session, epochs=2000, trainer="batch", init="uniform", workers=args.workers)
            print(f"full-batch search, 2000 epochs, {label} issue 11: {time.perf_counter() - t:.2f} s")
        search.train_population = after
    print(f"peak RSS of the whole run: {_common.peak_rss_mb():.0f} MB")


if __name__ == "__main__":
    main()
