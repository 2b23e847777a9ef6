"""`retarget-lab-retarget MODEL_DIR TAKE [TAKE ...] --out OUT`: weight curves for captured takes.

For every take (C3D or TRC, by suffix) writes a CSV (frame, time, one column per blendshape, then the flag
columns), a JSON file with the same curves, and `apply_weights.py`, a Blender script that keys them as
shape-key animation. With one take, OUT is the CSV file (e.g. weights.csv) or a folder; with several, OUT is a
folder and each take's files are named after it (happy.csv, happy.json). See retarget_lab.inference.retarget.

The printed line counts the frames with NaN weights ("flagged": unstable, missing_<region>) and, apart, the
frames the model answers outside its training poses (extrapolated_<region>, pinned_<region>:
retarget_lab.pipeline.extrapolation), whose weights are kept unless --strict.

A model folder written by a run with `postprocess=clip|savgol|one_euro` records it in model.json's meta, and
its filter is applied to every take at the take's rate (`--postprocess none`: not applied); the printed line
names it. A temporal postprocess and --smooth do not stack: choose one.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from retarget_lab.cli.arguments import OneLineParser
from retarget_lab.errors import RetargetError, exit_on_error
from retarget_lab.inference.gaps import DEFAULT_MAX_GAP_S
from retarget_lab.io.run_files import staged
from retarget_lab.io.takes import read_take
from retarget_lab.pipeline.plausibility import DEFAULT_THRESHOLD

UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


def output_paths(takes: list[Path], out: Path) -> list[Path]:
    """The CSV path of every take: OUT itself for one take named *.csv, else OUT/<take name>.csv."""
    if len(takes) == 1 and out.suffix.lower() == ".csv":
        return [out]
    if out.suffix.lower() == ".csv":
        raise RetargetError("--out", f"with {len(takes)} takes, --out must be a folder, not {out}")
    paths = [out / f"{take.stem}.csv" for take in takes]
    seen: dict[Path, Path] = {}
    for take, path in zip(takes, paths):
        if path in seen:
            raise RetargetError(str(take), f"has the same name as {seen[path]}; both would write {path}")
        seen[path] = take
    return paths


def unit_scale(take_units: str, model_units: str | None, path: Path) -> float:
    """Factor that converts the take's lengths into the model's (1 when the model does not say)."""
    take_units = take_units.strip()
    if model_units is None or take_units == model_units:
        return 1.0
    if take_units not in UNITS_MM or model_units not in UNITS_MM:
        raise RetargetError(str(path), f"units {take_units!r} differ from the model's {model_units!r}")
    return UNITS_MM[take_units] / UNITS_MM[model_units]


def flag_counts(result) -> str:
    """ "N frames flagged (flag n, ...), E frames extrapolated or pinned (flag n, ...)" for the printed line:
    the frames with NaN weights, then apart the advisory flags (their weights kept unless --strict)."""
    from retarget_lab.pipeline.extrapolation import ADVISORY

    def listed(flags, note: str = "") -> str:
        counts = ", ".join(f"{flag} {int(mask.sum())}" for flag, mask in flags if mask.any())
        return f" ({counts}{note})" if counts else ""

    nan_flags = [(f, m) for f, m in result.flags.items() if not f.startswith(ADVISORY)]
    if result.uncertain is not None:
        nan_flags.append(("uncertain", result.uncertain))
    advisory = [(f, m) for f, m in result.flags.items() if f.startswith(ADVISORY)]
    strict = "; NaN by --strict" if result.options.get("strict") else ""
    return (
        f"{int(result.flagged.sum())} frames flagged{listed(nan_flags)}, "
        f"{int(result.advised.sum())} frames extrapolated or pinned{listed(advisory, strict)}"
    )


def print_warnings(seen: list, printed: set[str]) -> set[str]:
    """Print each new extrapolation warning caught as one line `warning: <message>` on stderr (any other
    warning as Python would); return the set printed."""
    from retarget_lab.pipeline.extrapolation import ExtrapolationWarning

    for w in seen:
        if not issubclass(w.category, ExtrapolationWarning):
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
            continue
        text = str(w.message)
        if text not in printed:
            print(f"warning: {text}", file=sys.stderr)
            printed = printed | {text}
    return printed


MAX_GAP_S = 60.0  # a gap longer than a minute is no occlusion: a spline across it invents the motion
# At K = 100 a marker may stray its range of motion x 100 plus 5 face radii from its mean: off the head. A larger K
# switches the check off without saying so.
MAX_PLAUSIBILITY = 100.0
MIN_CUTOFF = 1e-4  # of the Nyquist frequency: below it the Butterworth sections lose float64 precision
# (measured: a cutoff of 1e-8 x the rate makes sosfiltfilt's initial conditions singular, 1e-300 Hz a traceback)


def check_options(args: argparse.Namespace) -> None:
    """Every float option finite and in its range (nan, inf, negative and absurd values: one line each); the
    cutoff against each take's rate is checked again per take (`retarget_take`)."""
    if not (np.isfinite(args.plausibility) and 0 < args.plausibility <= MAX_PLAUSIBILITY):
        raise RetargetError(
            "--plausibility", f"must be a number in (0, {MAX_PLAUSIBILITY:g}], got {args.plausibility:g}"
        )
    if args.uncertainty is not None and not (np.isfinite(args.uncertainty) and args.uncertainty > 0):
        raise RetargetError("--uncertainty", f"must be a std > 0 in weight units, got {args.uncertainty}")
    if not 0 <= args.max_gap <= MAX_GAP_S:
        raise RetargetError("--max-gap", f"must be a number of seconds in [0, {MAX_GAP_S:g}], got {args.max_gap}")
    if args.smooth is not None and not (np.isfinite(args.smooth) and args.smooth > 0):
        raise RetargetError("--smooth", f"must be a cutoff frequency > 0 Hz, got {args.smooth}")


def model_postprocess(model_dir: Path, choice: str, smooth: float | None):
    """The saved model's postprocess (model.json meta, io.model_files.read_postprocess), or None when it has
    none or `choice` is "none"."""
    from retarget_lab.io.model_files import read_postprocess
    from retarget_lab.pipeline.postprocess import Postprocess

    stored = None if choice == "none" else read_postprocess(model_dir)
    if stored is None or stored["name"] == "none":
        return None
    post = Postprocess.from_options(stored)
    if post.temporal and smooth is not None:
        raise RetargetError(
            "--smooth", f"the model filters with its postprocess {post.name!r}; pass --postprocess none to use --smooth"
        )
    return post


def check_cutoff(smooth: float | None, rate: float, take: Path) -> None:
    """The cutoff between MIN_CUTOFF x and 1 x the take's Nyquist frequency (half its rate)."""
    nyquist = rate / 2
    if smooth is not None and not MIN_CUTOFF * nyquist <= smooth < nyquist:
        raise RetargetError(
            "--smooth",
            f"must be between {MIN_CUTOFF * nyquist:.3g} and {nyquist:g} Hz for {take} ({rate:g} Hz: "
            f"at least {MIN_CUTOFF:g} x and below half the rate), got {smooth:g}",
        )


@exit_on_error
def main(argv: list[str] | None = None) -> None:
    parser = OneLineParser(prog="retarget-lab-retarget", description=__doc__.splitlines()[0])
    parser.add_argument("model_dir", metavar="MODEL_DIR", type=Path, help="a saved model folder (model.json)")
    parser.add_argument("takes", metavar="TAKE", type=Path, nargs="+", help="C3D or TRC takes")
    parser.add_argument("--out", required=True, type=Path, help="weights.csv for one take, or a folder")
    parser.add_argument(
        "--smooth",
        type=float,
        metavar="HZ",
        default=None,
        help="zero-phase Butterworth low-pass cutoff in Hz (default: no filter, as in the paper)",
    )
    parser.add_argument("--no-clip", action="store_true", help="keep weights outside [0, 1] (default: clip)")
    parser.add_argument(
        "--postprocess",
        choices=("model", "none"),
        default="model",
        help="model: apply the postprocess the model's run recorded (postprocess=savgol|one_euro|clip; "
        "default); none: do not",
    )
    parser.add_argument(
        "--max-gap",
        type=float,
        metavar="SECONDS",
        default=DEFAULT_MAX_GAP_S,
        help=f"fill occlusion gaps up to this long (default {DEFAULT_MAX_GAP_S} s; 0: no filling)",
    )
    parser.add_argument(
        "--plausibility",
        type=float,
        metavar="K",
        default=DEFAULT_THRESHOLD,
        help="a marker sample farther than K times the training frames' range of motion from "
        f"its training mean is missing (default {DEFAULT_THRESHOLD}; see inference.plausibility)",
    )
    parser.add_argument(
        "--uncertainty",
        type=float,
        metavar="STD",
        default=None,
        help="flag frames where a shape's predictive std (weight units) exceeds STD: column "
        "'uncertain' (models with a std only, model=gp; docs/beyond_paper.md)",
    )
    parser.add_argument(
        "--strict",
        action="store_true",
        help="write NaN (empty cells) for a region's weights in the frames flagged extrapolated_<region> or "
        "pinned_<region> (default: keep them; the flags say where)",
    )
    args = parser.parse_args(argv)
    check_options(args)

    from retarget_lab.inference.retarget import BLENDER_SCRIPT, retarget_take, write_blender_script, write_take
    from retarget_lab.inference.rigid_report import rigid_lines
    from retarget_lab.io.model_files import load_retargeter, read_manifest
    from retarget_lab.pipeline.extrapolation import ExtrapolationWarning

    with warnings.catch_warnings(record=True) as seen:  # printed as one "warning:" line each, below
        warnings.simplefilter("always", ExtrapolationWarning)
        rt = load_retargeter(args.model_dir)
    printed = print_warnings(seen, set())
    if args.uncertainty is not None and not rt.has_std:
        raise RetargetError("--uncertainty", f"{args.model_dir} gives no predictive std (only model=gp does)")
    model_units = read_manifest(args.model_dir).get("meta", {}).get("units")
    post = model_postprocess(args.model_dir, args.postprocess, args.smooth)
    csv_paths = output_paths(args.takes, args.out)
    folder = csv_paths[0].parent
    lines = []
    # Every output (each take's weights CSV, JSON and _std.csv, and the Blender script) is written into a staging
    # folder and swapped in as one set at the end: a failure anywhere leaves the folder's earlier set whole, and
    # apply_weights.py never keys another take's JSON than the CSV beside it.
    with staged(folder, inside=True) as stage:
        for take, csv_path in zip(args.takes, csv_paths):
            labels, positions, rate, units = read_take(take)
            check_cutoff(args.smooth, rate, take)
            positions = positions * unit_scale(units, model_units if isinstance(model_units, str) else None, take)
            started = time.perf_counter()
            with warnings.catch_warnings(record=True) as seen:
                warnings.simplefilter("always", ExtrapolationWarning)
                result = retarget_take(
                    rt,
                    positions,
                    labels,
                    rate,
                    fill_max_gap_s=args.max_gap,
                    smooth=args.smooth,
                    clip=not args.no_clip,
                    name=str(take),
                    plausibility=args.plausibility,
                    units=units,
                    uncertainty=args.uncertainty,
                    strict=args.strict,
                    postprocess=post,
                )
            seconds = time.perf_counter() - started
            printed = print_warnings(seen, printed)
            write_take(result, stage.path / csv_path.name, script=False)
            stage.replace(*take_files(csv_path))  # an older _std.csv of this take goes with the rest of its set
            lines.append(
                f"{take}: {result.n_frames} frames, {result.n_frames / rate:.2f} s at {rate:g} Hz, "
                f"{flag_counts(result)}, {int(result.filled.sum())} samples gap-filled, "
                + (f"postprocess {post.name}, " if post is not None else "")
                + f"retargeted in {seconds * 1000:.0f} ms -> {csv_path}"
            )
            lines += [f"  {line}" for line in (rigid_lines(result.rigid, units) if result.rigid else [])]
        # One script per folder: it keys the first take's curves, or the JSON named after "--" on Blender's
        # command line.
        write_blender_script(stage.path / BLENDER_SCRIPT, csv_paths[0].with_suffix(".json").name)
    print("\n".join(lines))
    print(f"Blender: blender scene.blend --python {folder / BLENDER_SCRIPT}")


def take_files(csv_path: Path) -> list[str]:
    """The names of one take's outputs (write_take): weights CSV, JSON and the per-shape std CSV."""
    return [csv_path.name, csv_path.with_suffix(".json").name, f"{csv_path.stem}_std.csv"]


if __name__ == "__main__":
    main()
