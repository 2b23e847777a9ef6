"""`retarget-lab-report`: a sweep (finished, running or interrupted) -> tables, figures and summary.md.

    retarget-lab-report multirun/ann_search                       # SWEEP_DIR/optuna.db, every study in it
    retarget-lab-report --storage URL --study NAME [--out DIR]    # e.g. a PostgreSQL study shared by machines
    retarget-lab-report multirun/ann_search multirun/ann_search_tanh --out reports/figure9   # side by side

Writes trials / curves / shape_search as Parquet and CSV, figures/*.png and summary.md into --out (default
SWEEP_DIR/report, or ./report for a URL).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from retarget_lab.errors import RetargetError, exit_on_error
from retarget_lab.reports.figures import write_figures
from retarget_lab.reports.summary import write_summary
from retarget_lab.reports.tables import load_sweeps


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="retarget-lab-report", description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter
    )
    p.add_argument("sweeps", nargs="*", metavar="SWEEP_DIR", help="sweep directories (each holds optuna.db)")
    p.add_argument("--storage", action="append", default=[], metavar="URL", help="an Optuna storage URL (repeatable)")
    p.add_argument("--study", action="append", default=[], metavar="NAME", help="only these studies (repeatable)")
    p.add_argument("--out", type=Path, help="output directory (default: SWEEP_DIR/report or ./report)")
    return p


def report(sources: Sequence[str], studies: Sequence[str], out: Path) -> list[Path]:
    """Load, write the tables, the figures and summary.md; returns every path written."""
    tables = load_sweeps(sources, studies or None)
    written = tables.write(out)
    figures = write_figures(tables, out / "figures")
    written += figures
    written.append(write_summary(tables, figures, out / "summary.md"))
    return written


@exit_on_error
def main(argv: Sequence[str] | None = None) -> None:
    args = parser().parse_args(argv)
    sources = [*args.sweeps, *args.storage]
    if not sources:
        raise RetargetError("retarget-lab-report", "give a SWEEP_DIR or --storage URL")
    out = args.out or (Path(args.sweeps[0]) / "report" if args.sweeps else Path("report"))
    written = report(sources, args.study, out)
    print(f"wrote {len(written)} files to {out}:", file=sys.stderr)
    for path in written:
        print(f"  {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
