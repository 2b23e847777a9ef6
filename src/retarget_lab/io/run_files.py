"""Writing one run's outputs: every file goes to a temporary name first and is renamed into place, so an
interrupted run never leaves a file that looks complete but is not."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from retarget_lab.errors import RetargetError

METRICS = "metrics.json"
CURVES = "curves.parquet"  # a run's ANN curves; curves.csv with curves_format=csv
CURVE_FORMATS = ("parquet", "csv")
PREDICTIONS = "predictions.csv"
SHAPE_SEARCH = "shape_search.csv"
# The logger of a run's warnings (shape parameter on its grid's edge, epoch minimum at the last epoch). A sweep
# sends it to each job's log file only and prints one count instead (hydra_plugins' _quiet_jobs): one line per
# trial would flood its console. A name without dots, so that a Hydra override can address it.
TRIAL_WARNINGS_LOGGER = "retarget_lab_warnings"


def current_umask() -> int:
    """The process's umask, read without changing it where the OS allows (Linux: /proc/self/status). os.umask can
    only be read by setting it, which would race with the threads of a population job; it is the fallback."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def shared_mode(directory: bool = False) -> int:
    """The mode open() and mkdir() give a new file or folder under the umask (0644 / 0755 under the usual 022):
    what a temporary file or folder gets before it is renamed into place (mkstemp and mkdtemp make them private,
    and colleagues on a shared server could not read the outputs)."""
    return (0o777 if directory else 0o666) & ~current_umask()


def atomic_write(path: Path, write) -> None:
    """Call `write(tmp_path)` and rename the result onto `path`; on any failure `path` is left untouched.
    The file gets the mode the umask gives new files."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        os.close(fd)
    except OSError as err:
        raise RetargetError(str(path.parent), f"cannot write here: {err.strerror}") from None
    try:
        write(Path(tmp))
        os.chmod(tmp, shared_mode())  # after write: a writer that replaces tmp (matplotlib, ezc3d) keeps it too
        os.replace(tmp, path)
    except OSError as err:
        raise RetargetError(str(path), f"cannot write: {err.strerror}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


class Stage:
    """A staging folder for files that belong together (`staged`): write them under `path`; `replace(name)` marks
    an entry of the destination that the set replaces even when this write has none (a stale file of the set)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.replaced: list[str] = []

    def replace(self, *names: str) -> None:
        self.replaced += [n for n in names if n not in self.replaced]


@contextmanager
def staged(root: Path, inside: bool = False, last: str | None = None) -> Iterator[Stage]:
    """Write a set of files as one: into a staging folder beside `root`'s entries (in root's parent, or in `root`
    itself with `inside`, where root's parent may not be writable), then swapped into `root` only when all are
    complete; `last` is renamed in last (the file that marks the set complete). On any failure `root` is left
    exactly as it was and the staging folder removed; errors name `root`'s paths, not the staging copies."""
    root = Path(root)
    parent = root if inside else root.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        stage = Stage(Path(tempfile.mkdtemp(prefix=f".{root.name or 'out'}.", suffix=".tmp", dir=parent)))
    except OSError as err:
        raise RetargetError(str(parent), f"cannot write here: {err.strerror}") from None
    try:
        yield stage
        names = [*stage.replaced, *(p.name for p in sorted(stage.path.iterdir()) if p.name not in stage.replaced)]
        if last in names:
            names = [n for n in names if n != last] + [last]
        swap_in(stage.path, root, names)
    except RetargetError as err:
        where, problem = (text.replace(str(stage.path), str(root)) for text in (err.where, err.problem))
        raise RetargetError(where, problem) from None
    finally:
        shutil.rmtree(stage.path, ignore_errors=True)


def swap_in(stage: Path, root: Path, names: list[str]) -> None:
    """Move the entries `names` of `stage` into `root`, root's own first moved aside into the stage (and removed
    with it); a rename that fails puts back what was moved, so `root` holds the old set or the new one."""
    old, moved, placed = stage / ".old", [], []
    try:
        root.mkdir(exist_ok=True)
        old.mkdir()
        for name in names:
            if (root / name).exists() or (root / name).is_symlink():
                os.rename(root / name, old / name)
                moved.append(name)
        for name in names:
            if (stage / name).exists():
                os.rename(stage / name, root / name)
                placed.append(name)
    except OSError as err:
        for name in reversed(placed):
            _undo(root / name, stage / name)
        for name in reversed(moved):
            _undo(old / name, root / name)
        raise RetargetError(str(root), f"cannot write: {err.strerror}") from None


def _undo(src: Path, dst: Path) -> None:
    try:
        os.rename(src, dst)
    except OSError:
        pass  # best effort: the error that stopped the swap is the one to report


def unwritable_dir(path: Path) -> str:
    """Why folder `path` cannot be created or written to ("" when it can): its nearest existing ancestor decides."""
    ancestor = Path(path).absolute()
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        return f"{ancestor} is not a folder"
    if not os.access(ancestor, os.W_OK | os.X_OK):
        return f"{ancestor} is not writable"
    return ""


def write_json(path: Path, obj) -> None:
    atomic_write(path, lambda tmp: tmp.write_text(json.dumps(obj, indent=2, default=_plain) + "\n"))


def write_csv(path: Path, frame: pd.DataFrame) -> None:
    """`frame` as CSV, through Arrow's writer (~5x faster than pandas' on a 15 000-row curve table; floats
    round-trip exactly, strings are quoted, NaN is empty)."""
    table = pa.Table.from_pandas(frame, preserve_index=False)
    atomic_write(path, lambda tmp: pa_csv.write_csv(table, tmp))


def write_parquet(path: Path, frame: pd.DataFrame) -> None:
    """`frame` as Parquet (columnar and compressed: a 5000-epoch curve table is ~15x smaller than its CSV, and a
    reader can load only the columns it needs)."""
    table = pa.Table.from_pandas(frame, preserve_index=False)
    atomic_write(path, lambda tmp: pq.write_table(table, tmp))


def check_curves_format(curves_format: str) -> str:
    if curves_format not in CURVE_FORMATS:
        raise RetargetError("curves_format", f"must be {' or '.join(CURVE_FORMATS)}, got {curves_format!r}")
    return curves_format


def save_result(result, out_dir: Path, curves_format: str = "parquet") -> list[Path]:
    """predictions.csv, curves.parquet (ANN; curves.csv with curves_format="csv"), shape_search.csv (RBFN), then
    metrics.json into `out_dir`.

    metrics.json is what marks a run as complete (sweep reports and resumes look for it), so it is written last:
    a run that stops while writing the others leaves no metrics.json.
    """
    out_dir = Path(out_dir)
    check_curves_format(curves_format)
    written = [out_dir / PREDICTIONS]
    write_csv(out_dir / PREDICTIONS, result.predictions)
    if len(result.curves):
        curves = out_dir / f"curves.{curves_format}"
        (write_parquet if curves_format == "parquet" else write_csv)(curves, result.curves)
        written.append(curves)
    if len(result.selection):
        write_csv(out_dir / SHAPE_SEARCH, result.selection)
        written.append(out_dir / SHAPE_SEARCH)
    write_json(out_dir / METRICS, result.metrics)
    written.append(out_dir / METRICS)
    return written


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"cannot serialise {type(value).__name__}")
