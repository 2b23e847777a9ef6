"""`retarget-lab-compare DIR [DIR ...] --out OUT`: every model family side by side. What it writes is in
retarget_lab.reports.compare."""

from __future__ import annotations

from pathlib import Path

from retarget_lab.cli.arguments import OneLineParser
from retarget_lab.errors import exit_on_error
from retarget_lab.reports.compare import compare


@exit_on_error
def main(argv: list[str] | None = None) -> None:
    p = OneLineParser(prog="retarget-lab-compare", description=__doc__.split("\n\n")[0])
    p.add_argument("sources", nargs="+", type=Path, metavar="DIR", help="run or sweep folders (searched recursively)")
    p.add_argument("--out", type=Path, default=Path("compare"), help="output folder (default ./compare)")
    p.add_argument("--curves", metavar="SHAPE", default=None, help="also draw SHAPE's curves (figures/curves.png)")
    args = p.parse_args(argv)
    for path in compare(args.sources, args.out, args.curves):
        print(path)


if __name__ == "__main__":
    main()
