"""`retarget-lab-report`: a sweep (finished, running or interrupted) -> tables, figures and summary.md.

    retarget-lab-report multirun/ann_search                       # SWEEP_DIR/optuna.db, every study in it
    retarget-lab-report --storage URL --study NAME [--out DIR]    # e.g. a PostgreSQL study shared by machines
    retarget-lab-report multirun/ann_search multirun/ann_search_tanh --out reports/figure9   # side by side
    retarget-lab-report --paper [SWEEP_DIR...] [--out DIR] [--quick] [--no-rig] [--seeds N]  # the reproduction
                                                                  # report (reports/paper.py), + claims of sweeps

Writes trials / curves / shape_search as Parquet and CSV, figures/*.png and summary.md into --out (default
SWEEP_DIR/report, or ./report for a URL). --paper runs the paper's experiments itself over seeds (no sweep
needed), reads the claims the given finished sweeps speak to (an RBFN kernel study, an ANN search) beside them,
and writes report.md, claims.json and figures into --out (default ./paper_report).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from retarget_lab.cli.arguments import OneLineParser
from retarget_lab.errors import RetargetError, exit_on_error
from retarget_lab.io.run_files import unwritable_dir
from retarget_lab.reports.figures import write_figures
from retarget_lab.reports.summary import write_summary
from retarget_lab.reports.tables import load_sweeps, storage_url

MAX_SEEDS = 100  # about a minute of experiments per seed on 2 cores: 100 seeds is a night


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="retarget-lab-report", description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter
    )
    p.add_argument("sweeps", nargs="*", metavar="SWEEP_DIR", help="sweep directories (each holds optuna.db)")
    p.add_argument("--storage", action="append", default=[], metavar="URL", help="an Optuna storage URL (repeatable)")
    p.add_argument("--study", action="append", default=[], metavar="NAME", help="only these studies (repeatable)")
    p.add_argument("--out", type=Path, help="output directory (default: SWEEP_DIR/report or ./report)")
    p.add_argument("--curves-csv", action="store_true", help="write curves.csv beside curves.parquet (large)")
    p.add_argument("--paper", action="store_true", help="run the reproduction report (claims of the paper vs ours)")
    p.add_argument("--quick", action="store_true", help="with --paper: a shortened run (fewer epochs; for tests)")
    p.add_argument("--no-rig", action="store_true", help="with --paper: skip the real-rig session")
    p.add_argument("--seeds", type=int, metavar="N", help="with --paper: seeds 0..N-1 (default 5; 2 with --quick)")
    return p


def report(sources: Sequence[str], studies: Sequence[str], out: Path, curves_csv: bool = False) -> list[Path]:
    """Load, write the tables, the figures and summary.md; returns every path written."""
    check_out(out)
    tables = load_sweeps(sources, studies or None)
    try:
        written = tables.write(out, curves_csv=curves_csv)
        figures = write_figures(tables, out / "figures")
        written += figures
        written.append(write_summary(tables, figures, out / "summary.md"))
    except OSError as err:  # matplotlib's and pyarrow's writers: a full disk, a folder removed meanwhile
        raise RetargetError(str(err.filename or out), f"cannot write: {err.strerror or err}") from None
    return written


def check_out(out: Path) -> None:
    """--out must be a folder this process can create and write, checked before any work."""
    problem = unwritable_dir(out) or ("" if not out.exists() or out.is_dir() else f"{out} is not a folder")
    if problem:
        raise RetargetError("--out", f"cannot write to {out}: {problem}")


@exit_on_error
def main(argv: Sequence[str] | None = None) -> None:
    args = parser().parse_args(argv)
    if args.paper:
        paper_main(args)
        return
    if args.quick or args.no_rig or args.seeds is not None:
        flag = "--quick" if args.quick else ("--no-rig" if args.no_rig else "--seeds")
        raise RetargetError(flag, "only applies with --paper")
    sources = [*args.sweeps, *args.storage]
    if not sources:
        raise RetargetError("retarget-lab-report", "give a SWEEP_DIR or --storage URL")
    out = args.out or (Path(args.sweeps[0]) / "report" if args.sweeps else Path("report"))
    written = report(sources, args.study, out, curves_csv=args.curves_csv)
    print(f"wrote {len(written)} files to {out}:", file=sys.stderr)
    for path in written:
        print(f"  {path}", file=sys.stderr)


def paper_main(args: argparse.Namespace) -> None:
    """--paper: the reproduction report; it runs its own experiments, so it takes no sweep or storage."""
    from retarget_lab.reproduction.report import paper_report

    if args.storage or args.study or args.curves_csv:
        raise RetargetError("--paper", "reads sweep directories only (SWEEP_DIR...); give no --storage or --study")
    out = args.out or Path("paper_report")
    check_out(out)
    for sweep in args.sweeps:  # before any experiment runs
        storage_url(sweep)
    if args.seeds is not None and not 1 <= args.seeds <= MAX_SEEDS:
        raise RetargetError("--seeds", f"must be an integer in [1, {MAX_SEEDS}], got {args.seeds}")
    written = paper_report(out, quick=args.quick, rig=not args.no_rig, seeds=args.seeds, sweeps=args.sweeps)
    print(f"wrote {len(written)} files to {out}; the report is {out / 'report.md'}", file=sys.stderr)


if __name__ == "__main__":
    main()
