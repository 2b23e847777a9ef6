"""Reading a CSV file as rows of strings, with the one-line errors every loader of the project gives."""

from __future__ import annotations

import csv
from pathlib import Path

from retarget_lab.errors import RetargetError
from retarget_lab.io.safefile import MAX_TEXT_BYTES, regular_file


def read_csv_rows(path: Path) -> tuple[list[str], list[list[str]]]:
    """(header with stripped names, data rows) of `path`; a missing, unreadable or empty file is a RetargetError."""
    where = str(path)
    regular_file(path, where, MAX_TEXT_BYTES)  # a FIFO or /dev/zero would block or read forever
    try:
        with Path(path).open(newline="", encoding="utf-8-sig") as f:
            rows = list(csv.reader(f))
    except FileNotFoundError:
        raise RetargetError(where, "file not found") from None
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise RetargetError(where, f"not a readable CSV file ({type(err).__name__})") from None
    if not rows:
        raise RetargetError(where, "empty file")
    return [h.strip() for h in rows[0]], rows[1:]
