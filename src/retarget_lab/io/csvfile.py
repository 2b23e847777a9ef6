"""Reading a CSV file as rows of strings, with the one-line errors every loader of the project gives; the strict
parsing of the numbers in CSV and TRC cells.

Python's `int()` and `float()` read more than a capture file means: `int("8_4")` is 84, `int("+5")` and
`int(" 5")` are 5, `int("٥")` (an Arabic-Indic digit) is 5, `float("1_0")` is 10. A frame number or a coordinate
written like that is a corrupt file, not a number, so `whole_number` and `decimal` accept only ASCII digits
(and, for decimals, a sign, a point and an exponent; `nan` and `inf` spelled out).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

from retarget_lab.errors import RetargetError
from retarget_lab.io.safefile import MAX_TEXT_BYTES, read_text, regular_file

CELL_BYTES = 64  # a number cell: repr(float) is at most 24 characters; the rest is room for padding


@dataclass(frozen=True)
class CsvShape:
    """What a CSV file must contain: `columns` columns (`what` says which, for the message) and at most `rows`
    data rows. A header up to about twice as wide is still parsed, so the caller's own header check can name a
    duplicate or unknown column; anything wider is refused unread. The file's byte size is bounded by the same
    numbers: `CELL_BYTES` a cell plus `header_bytes` for the names."""

    rows: int
    columns: int
    what: str
    header_bytes: int = 1 << 16

    @property
    def max_columns(self) -> int:
        return 2 * self.columns + 16

    @property
    def max_bytes(self) -> int:
        return self.header_bytes + (self.rows + 1) * self.max_columns * CELL_BYTES


def read_csv_rows(path: Path, shape: CsvShape | None = None) -> tuple[list[str], list[list[str]]]:
    """(header with stripped names, data rows) of `path`; a missing, unreadable or empty file is a RetargetError.

    With `shape`, the file's size, its header's width and its number of rows (blank lines aside) are checked
    against it before the rows are parsed, and parsing stops at the first row too many: a file costs no more
    than what it must contain.
    """
    where = str(path)
    size = regular_file(path, where, MAX_TEXT_BYTES)  # a FIFO or /dev/zero would block or read forever
    if shape and size > shape.max_bytes:
        raise RetargetError(where, f"is {size} bytes; {shape.what} of {shape.rows} rows fits in {shape.max_bytes}")
    try:
        text = read_text(path, where, MAX_TEXT_BYTES, encoding="utf-8-sig")
    except UnicodeDecodeError as err:
        raise RetargetError(where, f"not a readable CSV file ({type(err).__name__})") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader, None)
        if header is None:
            raise RetargetError(where, "empty file")
        if shape and len(header) > shape.max_columns:
            raise RetargetError(where, f"has {len(header)} columns; {shape.what} has {shape.columns}")
        rows, filled = [], 0
        for row in reader:
            rows.append(row)
            filled += any(c.strip() for c in row)
            if shape and filled > shape.rows:
                raise RetargetError(where, f"has more than {shape.rows} rows; {shape.what} has at most {shape.rows}")
    except csv.Error as err:
        raise RetargetError(where, f"not a readable CSV file ({type(err).__name__})") from None
    return [h.strip() for h in header], rows


def shown(text: str, width: int = 24) -> str:
    """A cell as an error message quotes it: repr, cut to about `width` characters (a cell can be megabytes)."""
    return repr(text if len(text) <= width else text[: width - 4] + "...")


def whole_number(text: str) -> int | None:
    """The value of a cell of ASCII digits only (no sign, space, underscore or other script's digits), else None."""
    # at most 18 digits: int() refuses more than 4300 with a ValueError, and no take has 10**18 frames
    return int(text) if text.isascii() and text.isdigit() and len(text) <= 18 else None


def decimal(text: str) -> float | None:
    """float(text) for an ASCII decimal (spaces around it allowed, `nan` and `inf` spelled out), else None: no
    underscores between digits, no other script's digits."""
    if not text.isascii() or "_" in text:
        return None
    try:
        return float(text)
    except ValueError:
        return None
