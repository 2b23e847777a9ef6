"""`retarget-lab-export-session OUT_DIR`: write the embedded session as a capture-session folder.

The result is a complete example of the folder format (docs/session_format.md) that
`retarget-lab data=session data.path=OUT_DIR` trains on exactly as on the embedded default.
"""

from __future__ import annotations

from retarget_lab.cli.arguments import OneLineParser
from retarget_lab.errors import exit_on_error
from retarget_lab.experiments.options import seed


@exit_on_error
def main(argv: list[str] | None = None) -> None:
    parser = OneLineParser(prog="retarget-lab-export-session", description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", metavar="OUT_DIR", help="folder to create (must be empty or absent)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the embedded session (data.seed)")
    parser.add_argument("--overwrite", action="store_true", help="replace the session files in a non-empty folder")
    args = parser.parse_args(argv)
    seed("--seed", args.seed)  # numpy's range: a larger one was a traceback from deep inside the generator

    from retarget_lab.data.embedded import make_session
    from retarget_lab.io import save_session

    session = make_session(seed=args.seed)
    root = save_session(session, args.out_dir, overwrite=args.overwrite)
    frames = sum(len(t) for t in session.takes.values())
    print(
        f"wrote {session.name!r} to {root}: {len(session.takes)} takes ({frames} frames at {session.rate:g} Hz), "
        f"{len(session.marker_names)} markers, {len(session.labels)} labelled frames, "
        f"{len(session.shape_names)} blendshapes"
    )
    print(f"train on it with: retarget-lab data=session data.path={root}")


if __name__ == "__main__":
    main()
