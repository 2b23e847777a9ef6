"""The reproduction report: every quantitative claim of Costigan, Prasad and McDonnell (2014) beside what this
project measures, as a median [min-max] over seeds, on the embedded session and on the real-rig session.

`paper_report(out)` RUNS the experiments with the library (no sweep needed), once per seed: the seed is both the
embedded session's `data.seed` (or the rig session's) and the ANNs' initial weights. Per seed:
`run_experiment` for the RBFN with and without regions / whitening / scaling, each with the shape parameter
selected on the test frames (the paper) and on the validation frames (honest); `rbf_kernel_study` for the seven
kernels; `train_population` for the ANN curves of the final topologies (10-10 / 15-10 / 25) and of Huang's (with
and without regions), sigmoid vs tanh, [0, 1] vs [-1, 1], with and without whitening and scaling; and the wall
time of one ANN fit against the RBFN's fit with its shape-parameter search. Each claim's verdict comes from a pure
rule in `retarget_lab.reproduction.rules`, applied to the medians over seeds, and to each seed for the agreement
count.
It writes report.md, claims.json, measurements CSVs and figures/*.png into `out`, all atomically.

`retarget-lab-report --paper [SWEEP_DIR...] [--out DIR] [--quick] [--no-rig] [--seeds N]` is the command
(reports/cli.py). The parts live in `retarget_lab.reproduction` (rules, runs, claims, sweeps, figures, render).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path

from retarget_lab.io.run_files import atomic_write, write_csv, write_json
from retarget_lab.reproduction import rules as R
from retarget_lab.reproduction.claims import (
    CLAIMS,
    Claim,
    build_claims,
)
from retarget_lab.reproduction.figures import FIGURES, plot_epoch_curves, plot_kernel_bars, write_figures
from retarget_lab.reproduction.render import render_report
from retarget_lab.reproduction.runs import (
    REGIONS,
    Measurements,
    Settings,
    final_topologies,
    measure_session,
)


def paper_report(
    out: Path,
    quick: bool = False,
    rig: bool = True,
    log: Callable[[str], None] | None = None,
    command: str | None = None,
    seeds: int | None = None,
    sweeps: Sequence[str] = (),
) -> list[Path]:
    """Run every experiment, write report.md, claims.json, measurements and figures into `out`; the claims the
    finished `sweeps` speak to are read from them first (a sweep that lacks what a claim needs is an error
    before anything runs) and shown beside the seeded rows."""
    from retarget_lab.data.embedded import make_session
    from retarget_lab.data.rig_session import load_rig_session
    from retarget_lab.reproduction.sweeps import sweep_claims

    log = log or (lambda s: print(s, file=sys.stderr))
    out = Path(out)
    settings = Settings.make(quick, seeds)
    started = time.perf_counter()
    from_sweeps = sweep_claims(sweeps) if sweeps else []
    for source in sweeps:
        log(f"  read {source}: {sum(c.sweep.startswith(f'`{source}`') for c in from_sweeps)} claims")
    log(f"paper report ({'quick' if quick else 'full'}, seeds {list(settings.seeds)}) -> {out}")
    sessions = [measure_session(lambda seed: make_session(seed=seed), settings, log, "embedded")]
    rig_note = "--no-rig was given" if not rig else ""
    if rig:
        # the packed rig and take (retarget_lab.data.rig_asset)
        sessions.append(
            measure_session(lambda seed: load_rig_session("ict", "alex_rom_3", seed=seed), settings, log, "rig")
        )
    else:
        log(f"  rig session skipped: {rig_note}")
    claims = build_claims(sessions[0], sessions[1] if len(sessions) > 1 else None, rig_note)
    written = write_figures(sessions, out / "figures")
    for m in sessions:
        for table in ("rbfn", "shapes", "kernels", "networks", "timing", "pca", "warnings"):
            write_csv(out / "data" / f"{m.name}_{table}.csv", getattr(m, table))
            written.append(out / "data" / f"{m.name}_{table}.csv")
    seconds = time.perf_counter() - started
    claims_json = {
        "quick": quick, "seconds": seconds, "rig_skipped": rig_note or None, "settings": asdict(settings),
        "sessions": {m.name: {"description": m.description, "seconds": m.seconds, "seeds": list(m.seeds)}
                     for m in sessions},
        "claims": [asdict(c) | {"verdict": c.verdict, "reason_embedded": R.reason_of(c.verdict_embedded),
                                "reason_rig": R.reason_of(c.verdict_rig)} for c in claims],
        "sweep_claims": [asdict(c) | {"reason": R.reason_of(c.verdict)} for c in from_sweeps],
    }  # fmt: skip
    write_json(out / "claims.json", claims_json)
    command = command or _command(quick, rig, out, seeds, sweeps)
    text = render_report(claims, sessions, settings, rig_note, seconds, command, from_sweeps)
    atomic_write(out / "report.md", lambda tmp: tmp.write_text(text))
    written += [out / "claims.json", out / "report.md"]
    log(f"paper report done in {seconds:.0f} s")
    return written


def _command(quick: bool, rig: bool, out: Path, seeds: int | None, sweeps: Sequence[str] = ()) -> str:
    return " ".join(
        [
            "retarget-lab-report --paper",
            *map(str, sweeps),
            f"--out {out}",
            *(["--quick"] if quick else []),
            *([] if rig else ["--no-rig"]),
            *([f"--seeds {seeds}"] if seeds else []),
        ]
    )


__all__ = [  # what cli/notebook.py, the CLI and the tests use from here
    "CLAIMS",
    "FIGURES",
    "REGIONS",
    "Claim",
    "Measurements",
    "Settings",
    "build_claims",
    "final_topologies",
    "measure_session",
    "paper_report",
    "plot_epoch_curves",
    "plot_kernel_bars",
]
