"""The cost of the plausibility checks in retargeting (retarget_lab.pipeline.plausibility), side by side in one run.

    .venv/bin/python benchmarks/retarget_checks.py

`retarget_take` on the 11 s monologue clip (1320 frames, 120 Hz) with the paper's RBFN, with the checks
(`plausibility=3`, the default) and without (`plausibility=None`, what retargeting did before), and with the
plausibility checks but without the rigid residual check (the stabiliser's tolerance removed, as in a model
saved before it), alternating, best of 7 each. With the checks a take is gap-filled and stabilised once more to
compare every marker with the training distribution (and once more again only when some sample is
implausible); the rigid check tests the markers of the frames whose plain residual asks for it one by one.
"""

from __future__ import annotations

import _common

_common.clean_blas_env()

import time  # noqa: E402

import numpy as np  # noqa: E402

from retarget_lab.data.embedded import make_session  # noqa: E402
from retarget_lab.experiments.run import run_experiment  # noqa: E402
from retarget_lab.inference.retarget import retarget_take  # noqa: E402


def main() -> None:
    _common.print_machine()
    session = make_session(seed=0)
    rt = run_experiment(session, model={"name": "rbfn"}).retargeter
    take, labels = session.takes["monologue"], list(session.marker_names)
    tolerance = rt.stabiliser_.residual_tol_
    times: dict[str, list[float]] = {"checks": [], "no checks": [], "no rigid check": []}
    for _ in range(7):
        for name, k, tol in (("checks", 3.0, tolerance), ("no checks", None, np.inf), ("no rigid check", 3.0, np.inf)):
            rt.stabiliser_.residual_tol_ = tol
            t = time.perf_counter()
            retarget_take(rt, take, labels, session.rate, plausibility=k)
            times[name].append(time.perf_counter() - t)
    rt.stabiliser_.residual_tol_ = tolerance
    best = {name: min(v) for name, v in times.items()}
    for name, t in best.items():
        print(f"{name:>14}: {t * 1000:.1f} ms ({len(take) / session.rate / t:.0f}x real time)")
    print(f"ratio checks / no checks: {best['checks'] / best['no checks']:.2f}")
    print(f"ratio checks / no rigid check: {best['checks'] / best['no rigid check']:.2f}")
    assert np.isfinite(best["checks"])


if __name__ == "__main__":
    main()
