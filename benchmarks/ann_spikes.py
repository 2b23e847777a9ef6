"""Issue 11's "one-epoch spikes": how many networks of the paper's search have an MSE that jumps by more than
50 % from one epoch to the next, trained online (the paper preset) and full batch, same networks and epochs.

    .venv/bin/python benchmarks/ann_spikes.py                 # 5000 epochs, both trainers
    .venv/bin/python benchmarks/ann_spikes.py --epochs 1500

A network counts for a split when curve[t] > 1.5 * curve[t - 1] for some epoch t (its train, val or test
MSE after each epoch, `paper_ann_search`'s curves); "any" counts networks with such a jump in any split.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from retarget_lab.data.embedded import make_session
from retarget_lab.experiments.search import paper_ann_search


def spikes(curves, ratio: float = 1.5) -> dict[str, int]:
    """Per split: the networks whose curve jumps by more than `ratio` in one epoch; "any": in any split."""
    jumped: dict[str, set[int]] = {}
    for (network, split), part in curves.groupby(["network", "split"], observed=True):
        mse = part.sort_values("epoch")["mse"].to_numpy()
        if len(mse) > 1 and np.any(mse[1:] > ratio * mse[:-1]):
            jumped.setdefault(split, set()).add(network)
    counts = {split: len(nets) for split, nets in sorted(jumped.items())}
    counts["any"] = len(set().union(*jumped.values())) if jumped else 0
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=5000)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    session = make_session()
    for label, options in [("online (paper preset)", {}), ("batch", dict(trainer="batch", init="uniform"))]:
        started = time.perf_counter()
        result = paper_ann_search(session, epochs=args.epochs, workers=args.workers, **options)
        counts = spikes(result.curves)
        seconds = time.perf_counter() - started
        print(
            f"{label}: {len(result.networks)} networks x {args.epochs} epochs ({seconds:.0f} s): "
            f"a > 50 % one-epoch jump in {counts}"
        )


if __name__ == "__main__":
    main()
