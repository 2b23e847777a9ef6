"""The paper's ~360-network ANN search (section 5.3) in the library versus a scikit-learn loop.

    .venv/bin/python benchmarks/ann_search.py            # 4 variances x 3 regions, 2000 epochs; sklearn on 1/8
    .venv/bin/python benchmarks/ann_search.py --epochs 5000
    .venv/bin/python benchmarks/ann_search.py --quick    # 1 variance, 300 epochs, sklearn on 1/4
    .venv/bin/python benchmarks/ann_search.py --full     # sklearn on every network (slow: minutes)
    .venv/bin/python benchmarks/ann_search.py --workers 2  # ours with 2 bucket threads only (default: 1, then 2)

Ours: `paper_ann_search(trainer="batch", init="uniform")` (the full-batch trainer; the paper's per-sample one is
benchmarks/ann_online.py) = preprocessing per variance + every network trained at once by `train_population`, with
train, val and test MSE after every epoch. The peer: `MLPRegressor(solver="sgd", full batch, logistic, lr 0.01,
no momentum, no regularisation, no early stopping, no shuffling)` per network on the same inputs, targets,
topologies and epochs, timed two ways: plain `fit` (no curves at all) and one `partial_fit` per epoch followed by
`predict` on the test frames (what a user must do to get a test curve). Unless --full, the peer runs on every
k-th network and its time is scaled by (networks / networks run), printed as such.
"""

from __future__ import annotations

import _common

_common.clean_blas_env()

import argparse  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
from sklearn.exceptions import ConvergenceWarning  # noqa: E402
from sklearn.neural_network import MLPRegressor  # noqa: E402

from retarget_lab.data.embedded import make_session  # noqa: E402
from retarget_lab.experiments.search import PAPER_VARIANCES, encode_session, paper_ann_search  # noqa: E402


def sklearn_net(hidden: tuple[int, ...], n: int, epochs: int) -> MLPRegressor:
    return MLPRegressor(
        hidden_layer_sizes=hidden, solver="sgd", batch_size=n, activation="logistic", learning_rate_init=0.01,
        momentum=0.0, nesterovs_momentum=False, alpha=0.0, max_iter=epochs, tol=0.0, n_iter_no_change=epochs + 1,
        shuffle=False, random_state=0,
    )  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1 PCA variance, 300 epochs, sklearn on every 4th")
    parser.add_argument("--full", action="store_true", help="sklearn on every network")
    parser.add_argument("--epochs", type=int, default=None, help="epochs per network (default 2000; quick 300)")
    parser.add_argument("--every", type=int, default=None, help="sklearn on every k-th network (default 8)")
    parser.add_argument("--threads", type=int, default=1, help="BLAS threads for our trainer (default 1)")
    parser.add_argument(
        "--workers",
        type=int,
        nargs="+",
        default=[1, 2],
        help="our trainer's bucket threads; each value is one timed run (default: 1 2)",
    )
    args = parser.parse_args()
    epochs = args.epochs or (300 if args.quick else 2000)
    variances = PAPER_VARIANCES[1:2] if args.quick else PAPER_VARIANCES
    every = 1 if args.full else args.every or (4 if args.quick else 8)

    _common.print_machine()
    session = make_session()

    times = {}
    for workers in args.workers:
        started = time.perf_counter()
        result = paper_ann_search(
            session,
            variances=variances,
            epochs=epochs,
            threads=args.threads,
            workers=workers,
            trainer="batch",
            init="uniform",
        )
        times[workers] = time.perf_counter() - started
        nets = result.networks
        rss_ours = _common.peak_rss_mb()
        print(
            f"ours, workers={workers}: {len(nets)} networks ({nets.groupby('region').size().to_dict()}), "
            f"{epochs} epochs, {len(result.curves):,} curve rows (train/val/test every epoch): "
            f"{times[workers]:.2f} s, peak RSS {rss_ours:.0f} MB"
        )

    # The peer, on the same encoded data and topologies.
    encoded = {v: encode_session(session, v)[1] for v in variances}
    picked = nets.iloc[::every]
    fit_s = partial_s = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for row in picked.itertuples():
            x, y = encoded[row.pca_variance]["train"][row.region]
            xt, yt = encoded[row.pca_variance]["test"][row.region]
            hidden = tuple(int(h) for h in row.hidden.split("-"))
            t = time.perf_counter()
            sklearn_net(hidden, len(x), epochs).fit(x, y)
            fit_s += time.perf_counter() - t
            t = time.perf_counter()
            net, curve = sklearn_net(hidden, len(x), epochs), np.empty(epochs)
            for e in range(epochs):
                net.partial_fit(x, y)
                curve[e] = np.mean((net.predict(xt) - yt) ** 2)
            partial_s += time.perf_counter() - t
    scale = len(nets) / len(picked)
    note = "measured on all" if every == 1 else f"measured on {len(picked)} of {len(nets)}, scaled x{scale:.2f}"
    fit_all, partial_all = fit_s * scale, partial_s * scale
    print(f"sklearn fit (no curves):              {fit_all:8.2f} s ({note})")
    print(f"sklearn partial_fit + test per epoch: {partial_all:8.2f} s ({note})")
    for workers, ours in times.items():
        print(f"workers={workers}: ratio vs fit {fit_all / ours:6.1f}x, vs partial_fit {partial_all / ours:6.1f}x")
    print(f"peak RSS of the whole run: {_common.peak_rss_mb():.0f} MB (ours alone: {rss_ours:.0f} MB)")


if __name__ == "__main__":
    main()
