"""Does labelling the frames retarget-lab-suggest-poses ranks first help more than labelling random frames?

Start from K farthest-first FACS poses of the embedded session, fit, ask for N suggestions among the frames of
the FACS take, label them (with the session's per-frame truth, as an artist would), refit and measure the
every-frame MSE on the six clips; the same with N random complete frames of the FACS take (several draws).

    python benchmarks/suggest_value.py [--model krr] [--start 8] [--add 8] [--draws 5]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import pandas as pd

from retarget_lab.data.embedded import make_session
from retarget_lab.data.poses import select_poses
from retarget_lab.experiments.run import run_experiment
from retarget_lab.inference.suggest import suggest_poses


def with_labels(session, take: str, frames: list[int]):
    """The session with `frames` of `take` added as training labels (weights from the per-frame truth)."""
    truth = session.meta["truth"][take]
    rows = pd.DataFrame(truth[frames], columns=session.shape_names)
    rows.insert(0, "split", "train")
    rows.insert(0, "frame", frames)
    rows.insert(0, "take", take)
    return dataclasses.replace(session, labels=pd.concat([session.labels, rows], ignore_index=True))


def every_frame_mse(session, model: dict) -> float:
    return run_experiment(session, model=model).metrics["every_frame"]["mse"]["overall"]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--model", default="krr")
    p.add_argument("--start", type=int, default=8)
    p.add_argument("--add", type=int, default=8)
    p.add_argument("--draws", type=int, default=5)
    args = p.parse_args()
    model = {"name": args.model}
    session = select_poses(make_session(seed=0), args.start, "farthest")
    used = {int(f.split(":")[1]) for f in session.meta["pose_selection"]["frames"]}
    base = run_experiment(session, model=model)
    take = session.takes["facs"]
    suggested = suggest_poses(base.retargeter, {"facs": take}, session.rate, n=args.add)["frame"].tolist()
    complete = [f for f in np.flatnonzero(np.isfinite(take).all(axis=(1, 2))) if f not in used]
    rng = np.random.default_rng(0)
    draws = [sorted(rng.choice(complete, args.add, replace=False).tolist()) for _ in range(args.draws)]
    randoms = [every_frame_mse(with_labels(session, "facs", frames), model) for frames in draws]
    start = base.metrics["every_frame"]["mse"]["overall"]
    print(f"{args.model}: {args.start} farthest poses: every-frame MSE {start:.5f}")
    print(f"  + {args.add} suggested frames: {every_frame_mse(with_labels(session, 'facs', suggested), model):.5f}")
    print(
        f"  + {args.add} random frames ({args.draws} draws): median {np.median(randoms):.5f} "
        f"[{min(randoms):.5f}, {max(randoms):.5f}]"
    )


if __name__ == "__main__":
    main()
