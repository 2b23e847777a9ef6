"""The one exception type users see.

Every problem caused by input (a file, a marker set, a config value) is raised as `RetargetError` with a
message that names the file or option and the problem on one line. Command-line entry points catch it,
print `error: <message>` to stderr and exit with status 2, without a traceback.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from functools import wraps
from typing import TypeVar

EXIT_USAGE = 2

F = TypeVar("F", bound=Callable[..., object])


class RetargetError(ValueError):
    """Bad input: `str(err)` is a single line that names the file or option and what is wrong."""

    def __init__(self, where: str, problem: str) -> None:
        self.where = where
        self.problem = problem
        super().__init__(f"{where}: {problem}")


def few(items, k: int = 3) -> str:
    """At most k items, then how many more: an error line names a few offenders, never thousands."""
    items = [str(i) for i in items]
    return ", ".join(items[:k]) + (f" and {len(items) - k} more" if len(items) > k else "")


def exit_on_error(func: F) -> F:
    """Decorator for console entry points: a RetargetError becomes one line on stderr and exit status 2."""

    @wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except RetargetError as err:
            print(f"error: {err}", file=sys.stderr)
            sys.exit(EXIT_USAGE)
        except BrokenPipeError:  # the reader went away (`retarget-lab --help | head`): stop quietly, as Unix tools do
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error when Python flushes
            sys.exit(1)

    return wrapper  # type: ignore[return-value]
