"""The console scripts' argument parser: argparse's usage errors as one `error:` line, exit status 2.

argparse prints its usage block and then `prog: error: ...` (two or more lines) for a missing argument, an
unknown flag or `--seed abc`; every other bad input of the project is one line `error: <where>: <problem>`
(retarget_lab/errors.py), so the parsers of every command raise that instead.
"""

from __future__ import annotations

import argparse

from retarget_lab.errors import RetargetError


class OneLineParser(argparse.ArgumentParser):
    """argparse's usage errors (a missing argument, `--smooth abc`) as one RetargetError line, not usage + error."""

    def error(self, message: str):  # type: ignore[override]
        where, sep, problem = message.partition(": ")
        if where.startswith("argument ") and sep:
            raise RetargetError(where.removeprefix("argument ").split("/")[0], problem)
        raise RetargetError(self.prog, message)
