"""Reliability, bad input: the corpus in tests/bad_inputs/cases.yaml through the real CLI and the loaders, atomic
writes, and a fuzz test over the loaders and whole session folders.

Every broken file is made at test time from one small valid session folder (see `helpers.compact_session`), so the
repository holds only the manifest. Counts go to `reliability_counts()` (printed, and written as JSON under the
system temp folder) for docs/reliability.md.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import re
import shutil
import struct
import tempfile
import zipfile
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import ezc3d
import numpy as np
import pytest
import yaml
from helpers import TESTS, compact_session, run_cli
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from retarget_lab.cli.preview import read_weights_csv
from retarget_lab.errors import RetargetError, exit_on_error
from retarget_lab.io import load_session, read_c3d, read_labels, read_trc, save_session, write_c3d, write_trc
from retarget_lab.io.model_files import load_retargeter
from retarget_lab.io.run_files import METRICS, atomic_write, save_result, write_json
from retarget_lab.pipeline.session import CaptureSession

CASES_FILE = TESTS / "bad_inputs" / "cases.yaml"
CASES: list[dict[str, Any]] = yaml.safe_load(CASES_FILE.read_text(encoding="utf-8"))
FUZZ_EXAMPLES = 150
COUNTS: dict[str, int] = {}


def reliability_counts(**counts: int) -> None:
    """Record measured counts (printed with -s, and merged into $TMP/retarget_lab_reliability/inputs.json)."""
    COUNTS.update(counts)
    out = Path(tempfile.gettempdir()) / "retarget_lab_reliability" / "inputs.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    old = json.loads(out.read_text()) if out.is_file() else {}
    out.write_text(json.dumps({**old, **COUNTS}, indent=2, sort_keys=True) + "\n")
    print(f"reliability counts: {counts}")


# ---------------------------------------------------------------------------------------------- the valid session
@pytest.fixture(scope="session")
def valid_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The session folder, plus what the other commands take: a model trained on it (model/, RBFN) and the
    weights it gives for the neutral take (weights.csv). load_session ignores both."""
    from retarget_lab.experiments.run import run_experiment
    from retarget_lab.inference.retarget import retarget_take, write_weights_csv
    from retarget_lab.io.model_files import save_retargeter

    session = compact_session()
    folder = save_session(session, tmp_path_factory.mktemp("valid") / "session")
    rt = run_experiment(session, model={"name": "rbfn", "shape_search": False}).retargeter
    save_retargeter(rt, folder / "model", meta={"units": "mm"})
    take = retarget_take(rt, session.takes["neutral"], list(session.marker_names), session.rate)
    write_weights_csv(take, folder / "weights.csv")
    return folder


# ---------------------------------------------------------------------------------------------- recipes
def _raw_c3d(path: Path, labels: list[str], positions: np.ndarray, rate: float) -> None:
    """Write a take with ezc3d directly, past write_c3d's checks (NaN coordinates stay NaN)."""
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = labels
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    points = np.ones((4, len(labels), len(positions)))
    points[:3] = positions.transpose(2, 1, 0)
    c3d["data"]["points"] = points
    path.unlink()
    c3d.write(str(path))


def write_bytes(path: Path, data: str) -> None:
    path.write_bytes(data.encode("utf-8"))


def truncate(path: Path, size: int) -> None:
    path.write_bytes(path.read_bytes()[:size])


def set_byte(path: Path, offset: int, value: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset] = value
    path.write_bytes(bytes(data))


def set_u16(path: Path, offset: int, value: int) -> None:
    data = bytearray(path.read_bytes())
    struct.pack_into("<H", data, offset, value)
    path.write_bytes(bytes(data))


def replace_bytes(path: Path, old: str, new: str) -> None:
    path.write_bytes(path.read_bytes().replace(old.encode(), new.encode(), 1))


def raw_c3d(
    path: Path,
    rename: dict[str, str] | None = None,
    nan_markers: list[str] | str | None = None,
    rate: float | None = None,
) -> None:
    labels, positions, take_rate, _ = read_c3d(path)
    labels = [(rename or {}).get(s, s) for s in labels]
    if nan_markers == "all":
        positions[:] = np.nan
    for name in nan_markers if isinstance(nan_markers, list) else []:
        positions[:, labels.index(name)] = np.nan
    _raw_c3d(path, labels, positions, rate or take_rate)


def drop_marker(path: Path, marker: str) -> None:
    labels, positions, rate, units = read_c3d(path)
    i = labels.index(marker)
    write_c3d(path, labels[:i] + labels[i + 1 :], np.delete(positions, i, axis=1), rate, units)


def trc_edit(
    path: Path,
    line: int | None = None,
    append: str | None = None,
    cut_cells: int | None = None,
    cell: int | None = None,
    value: str | None = None,
    value_line: str | None = None,
    empty: bool = False,
) -> None:
    """Replace the take's C3D by a TRC file (`path`), then break one line of it (lines count from 1)."""
    c3d = path.with_suffix(".c3d")
    write_trc(path, *read_c3d(c3d))
    c3d.unlink()
    if empty:
        path.write_bytes(b"")
        return
    lines = path.read_text().split("\n")
    assert line is not None
    text = lines[line - 1]
    if append is not None:
        text += append
    if cut_cells is not None:
        text = "\t".join(text.split("\t")[:-cut_cells])
    if cell is not None:
        cells = text.split("\t")
        cells[cell] = value
        text = "\t".join(cells)
    if value_line is not None:
        text = value_line
    lines[line - 1] = text
    path.write_text("\n".join(lines))


def _labels_rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as f:
        return list(csv.reader(f))


def _write_rows(path: Path, rows: list[list[str]]) -> None:
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerows(rows)
    path.write_text(out.getvalue())


def labels_set(
    path: Path,
    column: str | None = None,
    value: str | None = None,
    row: int = 0,
    copy_row: int | None = None,
    all_rows: bool = False,
) -> None:
    """Set one cell (data rows count from 0, i.e. row r is on line r + 2), or copy a whole row over another."""
    rows = _labels_rows(path)
    header, data = rows[0], rows[1:]
    if copy_row is not None:
        data[row] = list(data[copy_row])
    else:
        for r in range(len(data)) if all_rows else [row]:
            data[r][header.index(column)] = value
    _write_rows(path, [header, *data])


def labels_drop_cell(path: Path, row: int = 0) -> None:
    """Drop the last cell of one data row (row r is on line r + 2): a row shorter than the header."""
    rows = _labels_rows(path)
    rows[row + 1] = rows[row + 1][:-1]
    _write_rows(path, rows)


def labels_add_column(path: Path, name: str, value: str) -> None:
    rows = _labels_rows(path)
    _write_rows(path, [rows[0] + [name], *(r + [value] for r in rows[1:])])


def labels_drop_column(path: Path, name: str) -> None:
    rows = _labels_rows(path)
    i = rows[0].index(name)
    _write_rows(path, [r[:i] + r[i + 1 :] for r in rows])


def layout_set(path: Path, key: str, value: Any, name: str | list[str] | None = None) -> None:
    layout = yaml.safe_load(path.read_text())
    if name is None:
        layout[key] = value
    for n in [name] if isinstance(name, str) else name or []:
        layout[key][n] = value
    path.write_text(yaml.safe_dump(layout, sort_keys=False))


def rename_shape(path: Path, old: str, new: str) -> None:
    """Rename a blendshape everywhere a user would (path: session.yaml): its key in session.yaml, its column in
    labels.csv and in any truth/*.csv, so the folder is consistent and only the name is at fault."""
    text = path.read_text()
    layout = yaml.safe_load(text)
    layout["shapes"] = {new if s == old else s: r for s, r in layout["shapes"].items()}
    path.write_text(yaml.safe_dump(layout, sort_keys=False))
    for table in [path.parent / "labels.csv", *sorted((path.parent / "truth").glob("*.csv"))]:
        rows = _labels_rows(table)
        _write_rows(table, [[new if h == old else h for h in rows[0]], *rows[1:]])


def rename_region(path: Path, old: str, new: str) -> None:
    """Rename a region in session.yaml (path), for its markers and its blendshapes alike."""
    layout = yaml.safe_load(path.read_text())
    for key in ("markers", "shapes"):
        layout[key] = {n: new if r == old else r for n, r in layout[key].items()}
    path.write_text(yaml.safe_dump(layout, sort_keys=False))


def model_rename(path: Path, shape: list[str] | None = None, region: list[str] | None = None) -> None:
    """Rename a blendshape ([old, new]) or a region in a saved model's model.json (path) everywhere it is named,
    as a user editing it by hand would: the model stays consistent, only the name is at fault."""
    manifest = json.loads(path.read_text())
    lay = manifest["layout"]
    if shape:
        old, new = shape
        lay["shape_names"] = [new if s == old else s for s in lay["shape_names"]]
        lay["shape_regions"] = {new if s == old else s: r for s, r in lay["shape_regions"].items()}
    if region:
        old, new = region
        for key in ("marker_regions", "shape_regions"):
            lay[key] = {n: new if r == old else r for n, r in lay[key].items()}
        manifest["regions"] = [new if r == old else r for r in manifest["regions"]]
        for key in ("transforms", "models"):
            manifest[key] = {new if r == old else r: v for r, v in manifest[key].items()}
    path.write_text(json.dumps(manifest))


def occlude_split(path: Path, split: str, marker: str) -> None:
    """Make `marker` missing in every labelled frame of `split` (path: the session folder)."""
    rows = [r for r in csv.DictReader((path / "labels.csv").open(newline="")) if r["split"] == split]
    for take in {r["take"] for r in rows}:
        c3d = path / "takes" / f"{take}.c3d"
        labels, positions, rate, _ = read_c3d(c3d)
        positions[[int(r["frame"]) for r in rows if r["take"] == take], labels.index(marker)] = np.nan
        _raw_c3d(c3d, labels, positions, rate)


def append_text(path: Path, text: str) -> None:
    path.write_text(path.read_text() + text)


def make_fifo(path: Path) -> None:
    """Replace the file by a FIFO (a reader that opened it would block forever)."""
    path.unlink()
    os.mkfifo(path)


def scale_take(path: Path, factor: float) -> None:
    """The take's coordinates times `factor`, its declared units unchanged (a take in cm that says mm)."""
    labels, positions, rate, units = read_c3d(path)
    write_c3d(path, labels, positions * factor, rate, units)


def model_edit(path: Path, key: list, value: Any) -> None:
    """Set one value of model.json (path: the model folder's model.json), by its key path."""
    manifest = json.loads(path.read_text())
    node = manifest
    for k in key[:-1]:
        node = node[k]
    node[key[-1]] = value
    path.write_text(json.dumps(manifest))


def model_edits(path: Path, edits: list, drop: list | None = None) -> None:
    """Several model_edit's ([key path, value] each) and keys dropped (key paths), in one model.json (path)."""
    for key, value in edits:
        model_edit(path, key, value)
    manifest = json.loads(path.read_text())
    for key in drop or []:
        node = manifest
        for k in key[:-1]:
            node = node[k]
        del node[key[-1]]
    path.write_text(json.dumps(manifest))


def model_array(
    path: Path, name: str, scale: float | None = None, dtype: str | None = None, declare: bool = False
) -> None:
    """One array of a saved model's arrays.npz scaled or cast (path: its arrays.npz or model.json); `declare`: its
    new dtype written into model.json too (as one who knows the format would), else model.json is left as it was."""
    npz_path = path.with_name("arrays.npz")
    with np.load(npz_path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    a = arrays[name] * scale if scale is not None else arrays[name]
    arrays[name] = a.astype(dtype) if dtype else a
    np.savez(npz_path, **arrays)
    if declare:
        model_edit(path.with_name("model.json"), ["arrays", name, "dtype"], arrays[name].dtype.str)


def model_extra_array(path: Path, name: str, size: int, use: list | None = None) -> None:
    """A deflated all-zero uint8 member of `size` bytes added to a model's arrays.npz and declared in its
    model.json (path; a few KB on disk, `size` bytes once decompressed); `use`: a key path that references it."""
    with zipfile.ZipFile(path.with_name("arrays.npz"), "a", compression=zipfile.ZIP_DEFLATED) as z:
        with z.open(f"{name}.npy", "w", force_zip64=True) as f:
            np.lib.format.write_array_header_1_0(f, {"descr": "|u1", "fortran_order": False, "shape": (size,)})
            block = bytes(min(size, 1 << 22))
            for start in range(0, size, len(block)):
                f.write(block[: size - start])
    edits = [[["arrays", name], {"shape": [size], "dtype": "|u1"}]]
    model_edits(path.with_name("model.json"), edits + ([[use, {"array": name}]] if use else []))


def weights_nan(path: Path) -> None:
    """Every weight of the weights CSV empty (NaN), as for a take flagged in every frame."""
    rows = _labels_rows(path)
    flags = ("frame", "time", "unstable", "missing_", "implausible_")
    keep = [i for i, h in enumerate(rows[0]) if h.startswith(flags)]
    _write_rows(path, [rows[0], *([c if i in keep else "" for i, c in enumerate(r)] for r in rows[1:])])


def remove(path: Path) -> None:
    shutil.rmtree(path) if path.is_dir() else path.unlink()


RECIPES: dict[str, Callable[..., None]] = {
    f.__name__: f
    for f in (
        write_bytes,
        truncate,
        set_byte,
        set_u16,
        replace_bytes,
        raw_c3d,
        drop_marker,
        trc_edit,
        labels_set,
        labels_drop_cell,
        labels_add_column,
        labels_drop_column,
        layout_set,
        rename_shape,
        rename_region,
        model_rename,
        occlude_split,
        append_text,
        make_fifo,
        scale_take,
        model_edit,
        model_edits,
        model_array,
        model_extra_array,
        weights_nan,
        remove,
    )
}


def build_case(case: dict[str, Any], valid: Path, root: Path) -> tuple[Path, str]:
    """A copy of the valid folder under `root` with the case's defect; returns (folder, expected message)."""
    folder = root / "session"
    shutil.copytree(valid, folder)
    if case.get("recipe"):
        target = folder / case.get("file", case.get("target", "."))  # option cases may break the folder too
        RECIPES[case["recipe"]](target, **(case.get("args") or {}))
    where = str(folder / case["file"]) if "file" in case else case["option"]
    return folder, f"{where}: {case['problem']}".replace("{dir}", str(folder))


def loader_call(case: dict[str, Any], folder: Path, valid: CaptureSession) -> Callable[[], object]:
    path = folder / case["file"]
    return {
        "read_c3d": lambda: read_c3d(path),
        "read_trc": lambda: read_trc(path),
        "read_labels": lambda: read_labels(path, {t: len(a) for t, a in valid.takes.items()}, valid.shape_names),
        "load_session": lambda: load_session(folder),
        "load_retargeter": lambda: load_retargeter(folder / "model"),
        "read_weights": lambda: read_weights_csv(folder / "weights.csv"),
    }[case["loader"]]


# ---------------------------------------------------------------------------------------------- the corpus
def test_corpus_is_well_formed() -> None:
    ids = [c["id"] for c in CASES]
    assert len(ids) == len(set(ids)) and len(ids) >= 25
    for case in CASES:
        assert ("file" in case) != ("option" in case), case["id"]
        assert case.get("recipe") is None or case["recipe"] in RECIPES, case["id"]
        assert "\n" not in case["problem"]
    kinds = {c["id"].split("-")[0] for c in CASES}
    assert {"c3d", "trc", "labels", "yaml", "config", "retarget", "model", "report", "preview"} <= kinds
    reliability_counts(
        corpus_cases=len(CASES),
        corpus_file_cases=sum("file" in c for c in CASES),
        corpus_config_cases=sum("option" in c for c in CASES),
        corpus_loader_checks=sum(bool(c.get("loader")) for c in CASES),
    )


@pytest.mark.parametrize("case", [c for c in CASES if c.get("loader")], ids=lambda c: c["id"])
def test_loader_gives_the_corpus_message(case: dict[str, Any], valid_folder: Path, tmp_path: Path) -> None:
    folder, expected = build_case(case, valid_folder, tmp_path)
    with pytest.raises(RetargetError) as err:
        loader_call(case, folder, compact_session_cached())()
    assert str(err.value) == expected
    if case["loader"] in ("read_c3d", "read_trc", "read_labels"):  # the folder loader: the same file, same words
        with pytest.raises(RetargetError) as err:
            load_session(folder)
        assert str(err.value) == expected


_COMPACT: list[CaptureSession] = []


def compact_session_cached() -> CaptureSession:
    if not _COMPACT:
        _COMPACT.append(compact_session())
    return _COMPACT[0]


@pytest.fixture(scope="module")
def cli_results(valid_folder: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple]:
    """Every corpus case (and the valid folder, as a control) through `retarget-lab`, run in parallel."""
    jobs = {}
    for case in [*CASES, {"id": "valid", "file": ".", "problem": ""}]:
        root = tmp_path_factory.mktemp(case["id"])
        folder, expected = build_case(case, valid_folder, root)
        if case.get("out") == "finished":  # the run dir already holds a finished run
            (root / "out").mkdir()
            (root / "out" / METRICS).write_text('{"objective": 0.1}\n')
        expected = expected.replace("{out}", str(root / "out"))
        jobs[case["id"]] = (folder, root / "out", expected, case.get("overrides") or [], case.get("command"))

    def run(job: tuple) -> tuple:
        folder, out, expected, overrides, command = job
        if command:  # another command: its argv, with {dir} the case's folder and {out} its output folder
            out.mkdir()
            proc = run_cli(command, *(a.replace("{dir}", str(folder)).replace("{out}", str(out)) for a in overrides))
        else:
            proc = run_cli("retarget-lab", "data=session", f"data.path={folder}", f"hydra.run.dir={out}", *overrides)
        return proc, out, expected

    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        return dict(zip(jobs, pool.map(run, jobs.values())))


@pytest.mark.slow
def test_valid_folder_runs(cli_results: dict[str, tuple]) -> None:
    proc, out, _ = cli_results["valid"]
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (out / METRICS).is_file()


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=lambda c: c["id"])
def test_cli_one_line_exit_2_nothing_complete(case: dict[str, Any], cli_results: dict[str, tuple]) -> None:
    proc, out, expected = cli_results[case["id"]]
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-3000:])
    assert proc.stderr.splitlines() == [f"error: {expected}"]
    assert "Traceback" not in proc.stdout + proc.stderr
    assert not (out / METRICS).exists() or case.get("out") == "finished"
    if case.get("out") == "finished":
        assert (out / METRICS).read_text() == '{"objective": 0.1}\n'  # the finished run is left alone
    leftovers = [p.name for p in out.glob(".*.*") if p.is_file()] if out.is_dir() else []
    assert not leftovers  # no temporary file of an atomic write


@pytest.mark.slow
def test_cli_counts(cli_results: dict[str, tuple]) -> None:
    exit_2 = sum(cli_results[c["id"]][0].returncode == 2 for c in CASES)
    reliability_counts(cli_runs=len(cli_results), cli_exit_2=exit_2)
    assert exit_2 == len(CASES)


# ---------------------------------------------------------------------------------------------- atomic writes
class Halfway(RuntimeError):
    pass


def test_atomic_write_keeps_the_old_file_when_the_writer_fails_halfway(tmp_path: Path) -> None:
    path = tmp_path / "metrics.json"
    path.write_text('{"complete": true}\n')

    def writer(tmp: Path) -> None:
        with tmp.open("w") as f:
            f.write('{"complete": fal')
            f.flush()
            raise Halfway("disk pulled")

    with pytest.raises(Halfway):
        atomic_write(path, writer)
    assert path.read_text() == '{"complete": true}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]

    def full_disk(tmp: Path) -> None:
        tmp.write_text("partial")
        raise OSError(28, "No space left on device")

    with pytest.raises(RetargetError) as err:
        atomic_write(path, full_disk)
    assert str(err.value) == f"{path}: cannot write: No space left on device"
    assert path.read_text() == '{"complete": true}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]


def test_atomic_write_into_a_path_below_a_file(tmp_path: Path) -> None:
    (tmp_path / "plain").write_text("x")
    with pytest.raises(RetargetError) as err:
        write_json(tmp_path / "plain" / "run" / "metrics.json", {"a": 1})
    assert str(err.value) == f"{tmp_path / 'plain' / 'run'}: cannot write here: Not a directory"


@pytest.mark.parametrize("fail_on", ["predictions.csv", "curves.parquet", "shape_search.csv"])
def test_interrupted_save_result_leaves_no_metrics(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fail_on: str
) -> None:
    """metrics.json marks a run complete, so it is written last: a failure before leaves none."""
    import pandas as pd

    import retarget_lab.io.run_files as results

    class Result:
        metrics = {"objective": 0.5}
        predictions = pd.DataFrame({"a": [1]})
        curves = pd.DataFrame({"epoch": [1]})
        selection = pd.DataFrame({"epsilon": [0.1]})

    def failing(write: Callable) -> Callable:
        def write_or_fail(path: Path, frame: pd.DataFrame) -> None:
            if Path(path).name == fail_on:
                atomic_write(path, lambda tmp: (tmp.write_text("half"), (_ for _ in ()).throw(Halfway(fail_on))))
            write(path, frame)

        return write_or_fail

    monkeypatch.setattr(results, "write_csv", failing(results.write_csv))
    monkeypatch.setattr(results, "write_parquet", failing(results.write_parquet))
    with pytest.raises(Halfway):
        save_result(Result(), tmp_path)
    assert not (tmp_path / METRICS).exists()
    assert not (tmp_path / fail_on).exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


# ---------------------------------------------------------------------------------------------- fuzz
FUZZ = settings(
    max_examples=FUZZ_EXAMPLES,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
FUZZ_FILES = ["takes/neutral.c3d", "takes/facs.c3d", "labels.csv", "session.yaml"]
FUZZ_COUNTS_EXAMPLES = 24  # test_fuzz_counts' own seeded mutations (fast tier), besides one control per file


@pytest.fixture(scope="module")
def fuzz_base(valid_folder: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The valid folder's files in memory (plus a TRC version of one take), and a scratch folder."""
    base = {name: (valid_folder / name).read_bytes() for name in FUZZ_FILES}
    scratch = tmp_path_factory.mktemp("fuzz_trc")
    write_trc(scratch / "neutral.trc", *read_c3d(valid_folder / "takes" / "neutral.c3d"))
    base["takes/neutral.trc"] = (scratch / "neutral.trc").read_bytes()
    return base


def _mutate(data: bytes, edits: list[tuple[int, int]], cut: int | None, splice: bytes) -> bytes:
    out = bytearray(data)
    for pos, value in edits:
        if out:
            out[pos % len(out)] = value
    if cut is not None and out:
        out = out[: cut % (len(out) + 1)]
    return bytes(out) + splice


def cli_error_line(call: Callable[[], object]) -> str | None:
    """`call` run as a console entry point runs it (retarget_lab.errors.exit_on_error): None if it returned, else
    what it printed to stderr, once it exited with status 2. Any other exception propagates: a crash."""
    stderr = io.StringIO()
    with contextlib.redirect_stderr(stderr):
        try:
            exit_on_error(call)()
        except SystemExit as exit_:
            assert exit_.code == 2, exit_.code
            return stderr.getvalue()
    assert stderr.getvalue() == ""
    return None


def assert_error_line(printed: str, folder: Path, path: Path | None) -> None:
    """One line, `error: <where>: <problem>`, <where> the file the call read (`path`) or, for load_session, a
    file of the folder (or the folder itself), <problem> a non-empty phrase."""
    assert printed.endswith("\n") and printed.count("\n") == 1, repr(printed[:500])
    inside = re.escape(str(folder)) + r"(?:/[^:\n]*)?"
    where = re.escape(str(path)) if path is not None else inside
    match = re.fullmatch(rf"error: (?P<where>{where}): (?P<problem>\S[^\n]*)\n", printed)
    assert match, repr(printed[:500])


def test_the_fuzzers_error_line_check_refuses_malformed_lines(tmp_path: Path) -> None:
    """What the fuzzers accept: the line a console script prints for a RetargetError naming the file; not two
    lines, another file, an empty problem or an exception of another type."""
    path = tmp_path / "s" / "labels.csv"

    def fails(where: str, problem: str) -> Callable[[], None]:
        def call() -> None:
            raise RetargetError(where, problem)

        return call

    printed = cli_error_line(fails(str(path), "line 2: unknown take 'x'"))
    assert printed == f"error: {path}: line 2: unknown take 'x'\n"
    assert_error_line(printed, tmp_path / "s", path)
    assert cli_error_line(lambda: None) is None
    bad = [
        cli_error_line(fails(str(path), "two\nlines")),
        cli_error_line(fails(str(tmp_path / "elsewhere.csv"), "unknown take 'x'")),
        cli_error_line(fails(str(path), "")),
    ]
    for printed in bad:
        with pytest.raises(AssertionError):
            assert_error_line(printed, tmp_path / "s", path)
    with pytest.raises(ZeroDivisionError):
        cli_error_line(lambda: 1 / 0)


def fuzz_one(valid_folder: Path, scratch: Path, name: str, data: bytes, valid: bytes | None) -> list[str]:
    """Write `data` as file `name` of a copy of the valid folder, then load it with the file's own loader and with
    load_session: each call must load or print one well-formed error line. `valid`: the file's valid bytes (data
    equal to them must load). Returns "loaded" or "error" per call."""
    folder = Path(tempfile.mkdtemp(dir=scratch)) / "s"
    shutil.copytree(valid_folder, folder)
    path = folder / name
    if name.endswith(".trc"):
        (folder / "takes" / "neutral.c3d").unlink()
    path.write_bytes(data)
    session = compact_session_cached()
    direct = {
        ".c3d": lambda: read_c3d(path),
        ".trc": lambda: read_trc(path),
        ".csv": lambda: read_labels(path, {t: len(a) for t, a in session.takes.items()}, session.shape_names),
        ".yaml": lambda: load_session(folder),
    }[path.suffix]
    outcomes = []
    for call, where in ((direct, None if path.suffix == ".yaml" else path), (lambda: load_session(folder), None)):
        printed = cli_error_line(call)
        if printed is not None:
            assert_error_line(printed, folder, where)
        assert printed is None or data != valid, f"the valid {name} did not load: {printed}"
        outcomes.append("loaded" if printed is None else "error")
    shutil.rmtree(folder.parent)
    return outcomes


@pytest.mark.slow
@FUZZ
@given(
    name=st.sampled_from([*FUZZ_FILES, "takes/neutral.trc"]),
    edits=st.lists(st.tuples(st.integers(0, 2**20), st.integers(0, 255)), max_size=6),
    header_edits=st.lists(st.tuples(st.integers(0, 1100), st.integers(0, 255)), max_size=4),
    cut=st.none() | st.integers(0, 2**20),
    splice=st.binary(max_size=16),
)
def test_fuzz_session_folders(
    valid_folder: Path,
    fuzz_base: dict[str, Any],
    tmp_path_factory: pytest.TempPathFactory,
    name: str,
    edits: list,
    header_edits: list,
    cut: int | None,
    splice: bytes,
) -> None:
    """One file of a valid folder mutated (bytes changed, cut short, bytes appended): the file's own loader and
    load_session load it or give one `error: <file>: <problem>` line, and an unchanged file loads. Header edits aim
    at the C3D header and parameter section."""
    data = _mutate(fuzz_base[name], [*edits, *header_edits], cut, splice)
    fuzz_one(valid_folder, tmp_path_factory.getbasetemp(), name, data, fuzz_base[name])


@pytest.mark.slow
@FUZZ
@given(kind=st.sampled_from(["c3d", "trc", "csv", "yaml"]), data=st.binary(max_size=4096))
def test_fuzz_random_bytes_as_each_file(
    valid_folder: Path, fuzz_base: dict[str, Any], tmp_path_factory: pytest.TempPathFactory, kind: str, data: bytes
) -> None:
    """Random bytes as one file of a valid folder: its loader and load_session give one well-formed error line."""
    name = {"c3d": "takes/neutral.c3d", "trc": "takes/neutral.trc", "csv": "labels.csv", "yaml": "session.yaml"}[kind]
    fuzz_one(valid_folder, tmp_path_factory.getbasetemp(), name, data, fuzz_base[name])


def test_fuzz_counts(valid_folder: Path, fuzz_base: dict[str, Any], tmp_path: Path) -> None:
    """A seeded batch of its own (one unchanged control per file, then random mutations): every loader call ends
    in a load or one well-formed error line, the controls load, and the mutations are caught. The counts go to
    reliability_counts()."""
    rng = np.random.default_rng(0)
    names = sorted(fuzz_base)
    batch = [(name, fuzz_base[name]) for name in names]  # the controls
    for _ in range(FUZZ_COUNTS_EXAMPLES):
        name = names[rng.integers(len(names))]
        edits = [(int(rng.integers(0, 2**20)), int(rng.integers(256))) for _ in range(rng.integers(1, 7))]
        header = [(int(rng.integers(0, 1100)), int(rng.integers(256))) for _ in range(rng.integers(0, 5))]
        cut = None if rng.random() < 0.5 else int(rng.integers(0, 2**20))
        batch.append((name, _mutate(fuzz_base[name], [*edits, *header], cut, rng.bytes(rng.integers(0, 17)))))
    outcomes: dict[str, int] = {"loaded": 0, "error": 0, "crash": 0}
    crashes = []
    for name, data in batch:
        try:
            for outcome in fuzz_one(valid_folder, tmp_path, name, data, fuzz_base[name]):
                outcomes[outcome] += 1
        except Exception as err:  # anything but a load or an error line, a malformed line included
            outcomes["crash"] += 1
            crashes.append(f"{name}: {type(err).__name__}: {err}"[:300])
    reliability_counts(
        fuzz_loader_calls=2 * len(batch),
        fuzz_examples_per_test=FUZZ_EXAMPLES,
        fuzz_retarget_errors=outcomes["error"],
        fuzz_loaded=outcomes["loaded"],
        fuzz_crashes=outcomes["crash"],
    )
    assert outcomes["crash"] == 0, crashes
    assert outcomes["loaded"] + outcomes["error"] == 2 * len(batch)
    assert outcomes["loaded"] >= 2 * len(names)  # at least the controls
    assert outcomes["error"] >= 1  # the batch does hit the checks
