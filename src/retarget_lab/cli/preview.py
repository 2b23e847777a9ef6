"""`retarget-lab-preview`: look at retargeted weight curves on a rig, headless.

    retarget-lab-preview weights.csv --rig procedural --frame 240 --out frame.png
    retarget-lab-preview weights.csv --rig ict --take takes/happy.c3d --frame 240
    retarget-lab-preview weights.csv --rig procedural --gif take.gif --every 4
    retarget-lab-preview weights.csv --curves curves.png [--truth labels_or_truth.csv]

`weights.csv` is what `retarget-lab-retarget` writes (frame, time, one column per blendshape, flag columns).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from retarget_lab.cli.arguments import OneLineParser
from retarget_lab.errors import RetargetError, exit_on_error
from retarget_lab.io.run_files import unwritable_dir
from retarget_lab.io.safefile import MAX_TEXT_BYTES, regular_file
from retarget_lab.pipeline.reserved import is_flag_column


def read_weights_csv(path: Path) -> tuple[np.ndarray, pd.DataFrame]:
    """(times, weights by shape name) from a weights CSV; flag columns are dropped."""
    regular_file(path, limit=MAX_TEXT_BYTES)  # a FIFO would block the CSV reader
    try:
        table = pd.read_csv(path)
    except (OSError, ValueError) as err:
        raise RetargetError(str(path), f"cannot read weights CSV: {' '.join(str(err).split())[:160]}") from None
    if "time" not in table.columns:
        raise RetargetError(str(path), "no 'time' column (expected the output of retarget-lab-retarget)")
    shapes = [c for c in table.columns if not is_flag_column(c)]  # frame, time, flags: data.reserved
    try:
        weights = table[shapes].astype(float)
    except ValueError:
        raise RetargetError(str(path), "non-numeric weights") from None
    if not shapes or not len(table):
        raise RetargetError(str(path), "no weights (expected the output of retarget-lab-retarget)")
    try:
        times = table["time"].to_numpy(dtype=float)
    except ValueError:
        raise RetargetError(str(path), "non-numeric times") from None
    return times, weights


def load_rig(spec: str, shape_names: list[str]):
    from retarget_lab.data.rig import load_obj_rig, procedural_face_rig
    from retarget_lab.data.rig_asset import PACKED_RIGS, load_packed_rig

    if spec == "procedural":
        return procedural_face_rig(shape_names)
    if spec in PACKED_RIGS:
        return load_packed_rig(spec)
    if not Path(spec).is_dir():
        raise RetargetError("--rig", f"not a rig folder: {spec} (or use 'ict' or 'procedural')")
    return load_obj_rig(Path(spec))


@exit_on_error
def main(argv: list[str] | None = None) -> None:
    parser = OneLineParser(prog="retarget-lab-preview", description=__doc__.split("\n\n")[0])
    parser.add_argument("weights", type=Path, help="weights CSV from retarget-lab-retarget")
    rig_help = "'ict' (the packed ICT-FaceKit rig), an OBJ rig folder (ICT layout) or 'procedural'"
    parser.add_argument("--rig", default="procedural", help=rig_help)
    parser.add_argument("--frame", type=int, default=None, help="frame index to render as a PNG")
    parser.add_argument("--out", type=Path, default=Path("preview.png"))
    parser.add_argument("--take", type=Path, default=None, help="the take (C3D/TRC) to show the actor's markers")
    parser.add_argument("--gif", type=Path, default=None, help="write an animation (.gif, or .mp4 with ffmpeg)")
    parser.add_argument("--every", type=int, default=4, help="animation: keep every n-th frame")
    parser.add_argument("--curves", type=Path, default=None, help="write a per-shape weight-curve plot")
    parser.add_argument("--truth", type=Path, default=None, help="a second weights CSV to draw as reference")
    args = parser.parse_args(argv)

    for flag, path in (
        ("--out", args.out if args.frame is not None else None),
        ("--gif", args.gif),
        ("--curves", args.curves),
    ):
        problem = unwritable_dir(path.parent) if path is not None else ""
        if problem:
            raise RetargetError(flag, f"cannot write {path}: {problem}")
    if args.every < 1:
        raise RetargetError("--every", f"must be >= 1, got {args.every}")
    times, weights = read_weights_csv(args.weights)
    truth = read_weights_csv(args.truth)[1] if args.truth else None
    if truth is not None and len(truth) != len(weights):
        raise RetargetError("--truth", f"has {len(truth)} frames, the weights {len(weights)}")
    names = list(weights.columns)
    try:
        _preview(args, times, weights, truth, names)
    except OSError as err:  # matplotlib's and imageio's writers
        raise RetargetError(str(err.filename or args.out), f"cannot write: {err.strerror or err}") from None


def _preview(args, times, weights, truth, names) -> None:
    from retarget_lab.inference.preview import plot_weight_curves, render_animation, render_frame

    if args.curves:
        plot_weight_curves(times, weights, truth=truth, path=args.curves, title=args.weights.name)
        print(f"wrote {args.curves}")
    if args.frame is None and args.gif is None:
        if not args.curves:
            raise RetargetError("retarget-lab-preview", "nothing to do: give --frame, --gif or --curves")
        return
    rig = load_rig(args.rig, names)
    valid = np.isfinite(weights.to_numpy()).all(axis=1)
    markers = None
    if args.take:
        from retarget_lab.io import read_take

        markers = read_take(args.take)[1]
        if len(markers) != len(weights):
            raise RetargetError("--take", f"has {len(markers)} frames, the weights {len(weights)}: not the same take")
    if args.frame is not None:
        if not 0 <= args.frame < len(weights):
            raise RetargetError("--frame", f"{args.frame} is out of range (0..{len(weights) - 1})")
        if not valid[args.frame]:
            raise RetargetError("--frame", f"frame {args.frame} is flagged (NaN weights); pick another")
        render_frame(
            rig,
            weights.iloc[args.frame],
            None if truth is None else truth.iloc[args.frame],
            markers=None if markers is None else markers[args.frame],
            path=args.out,
            title=f"{args.weights.stem} frame {args.frame} ({times[args.frame]:.2f} s)",
        )
        print(f"wrote {args.out}")
    if args.gif:
        keep = np.flatnonzero(valid)[:: max(1, args.every)]
        if not len(keep):
            raise RetargetError("--gif", f"every frame of {args.weights} is flagged (NaN weights): nothing to animate")
        rate = 1.0 / np.median(np.diff(times)) if len(times) > 1 else 30.0
        render_animation(
            rig,
            weights.iloc[keep],
            None if truth is None else truth.iloc[keep],
            path=args.gif,
            fps=rate / max(1, args.every),
            markers=None if markers is None else markers[keep],
        )
        print(f"wrote {args.gif} ({len(keep)} frames)")


if __name__ == "__main__":
    main()
