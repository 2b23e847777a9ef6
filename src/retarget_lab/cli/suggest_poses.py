"""`retarget-lab-suggest-poses MODEL_DIR TAKE [TAKE ...] --n 10 --out suggestions.csv`: which frames of a capture
to label next. The method is in retarget_lab.inference.suggest."""

from __future__ import annotations

from pathlib import Path

from retarget_lab.cli.arguments import OneLineParser
from retarget_lab.errors import RetargetError, exit_on_error
from retarget_lab.inference.suggest import suggest_poses


@exit_on_error
def main(argv: list[str] | None = None) -> None:
    p = OneLineParser(prog="retarget-lab-suggest-poses", description=__doc__.splitlines()[0])
    p.add_argument("model_dir", metavar="MODEL_DIR", type=Path, help="a saved model folder (model.json)")
    p.add_argument("takes", metavar="TAKE", type=Path, nargs="+", help="C3D or TRC takes to choose frames from")
    p.add_argument("--n", type=int, default=10, help="how many frames to suggest (default 10)")
    p.add_argument(
        "--min-gap",
        type=float,
        default=0.5,
        metavar="SECONDS",
        help="no two suggestions closer than this within a take (default 0.5 s)",
    )
    p.add_argument("--out", type=Path, default=None, help="write the ranking as CSV here too")
    args = p.parse_args(argv)
    if args.n < 1:
        raise RetargetError("--n", f"must be an integer >= 1, got {args.n}")
    if not 0 <= args.min_gap < float("inf"):
        raise RetargetError("--min-gap", f"must be a finite number of seconds >= 0, got {args.min_gap}")

    from retarget_lab.cli.retarget import unit_scale
    from retarget_lab.inference.retarget import match_markers
    from retarget_lab.io.model_files import load_retargeter, read_manifest
    from retarget_lab.io.takes import read_take

    rt = load_retargeter(args.model_dir)
    model_units = read_manifest(args.model_dir).get("meta", {}).get("units")
    takes, rates = {}, set()
    for path in args.takes:
        labels, positions, rate, units = read_take(path)
        positions = positions * unit_scale(units, model_units if isinstance(model_units, str) else None, path)
        takes[path.stem] = positions[:, match_markers(list(labels), rt.layout.marker_names, str(path))]
        rates.add(float(rate))
    if len(rates) > 1:
        raise RetargetError(str(args.takes[-1]), f"takes have different rates ({sorted(rates)} Hz)")
    table = suggest_poses(rt, takes, rates.pop(), args.n, args.min_gap)
    if args.out is not None:
        from retarget_lab.io.run_files import write_csv

        write_csv(args.out, table)
    print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))


if __name__ == "__main__":
    main()
