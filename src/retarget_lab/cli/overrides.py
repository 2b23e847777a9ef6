"""For a Hydra app's console entry: malformed overrides as one `error:` line and exit status 2.

Hydra parses the command line before any sweeper runs and reports a grammar error as several lines and exit
status 1. `check_overrides(sys.argv[1:])`, called before the `@hydra.main` function, parses the overrides the
same way first (with Hydra's own argument and override parsers) and raises RetargetError instead.
"""

from __future__ import annotations

from collections.abc import Sequence

from hydra._internal.utils import get_args_parser
from hydra.core.override_parser.overrides_parser import OverridesParser

from retarget_lab.errors import RetargetError


def check_overrides(argv: Sequence[str]) -> None:
    """Raise RetargetError naming the first override in `argv` that Hydra's grammar rejects."""
    overrides = get_args_parser().parse_known_args(list(argv))[0].overrides
    parser = OverridesParser.create()
    for text in overrides:
        try:
            parser.parse_override(text)
        except Exception as err:
            problem = " ".join(str(err).split())
            raise RetargetError(text.split("=", 1)[0], f"cannot parse '{text}': {problem}") from None
