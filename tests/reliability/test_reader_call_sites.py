"""Every file the tool opens goes through the bounded reader (retarget_lab/io/safefile.py, issue 25 item 1).

The test walks the AST of every module under src/ and lists each call that opens or parses a file: `open()`,
`.open()`, `.read_text()`, `.read_bytes()`, `np.load`/`loadtxt`/`fromfile`, `pd.read_*`, `yaml.*load`,
`json.load`, `OmegaConf.load`, `ezc3d.c3d(path)`, pyarrow's readers and Optuna's file storages. A call is
bounded when
  - it is in io/safefile.py (the reader itself), or
  - an earlier line of the same function calls the reader (`regular_file`, `read_text`, `read_bytes`,
    `is_regular`, `storage_file`, `read_csv_rows`): the file was checked to be a regular file of bounded size, or
  - it opens for writing (a literal mode with w, a or x), or
  - it is in ALLOWED below, with the reason.
Anything else fails the test: a new reader that bypasses the bounded one (as truth/<take>.csv once did: a FIFO
hung the run, a link to /dev/zero read 22 GB).
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src"

GUARDS = {"regular_file", "read_text", "read_bytes", "is_regular", "storage_file", "read_csv_rows"}
ATTRIBUTE_READERS = {"open", "read_text", "read_bytes"}
MODULE_READERS = {
    ("np", "load"),
    ("np", "loadtxt"),
    ("np", "genfromtxt"),
    ("np", "fromfile"),
    ("yaml", "load"),
    ("yaml", "safe_load"),
    ("yaml", "full_load"),
    ("yaml", "unsafe_load"),
    ("json", "load"),
    ("OmegaConf", "load"),
    ("ezc3d", "c3d"),
    ("pq", "ParquetFile"),
    ("pq", "read_table"),
}
NAME_READERS = {"open", "JournalFileBackend", "RDBStorage"}

# (module, function, call): why it needs no bounded reader.
ALLOWED = {
    # files of the package itself (the conf/ YAML and the packed assets), not user input
    ("retarget_lab/defaults.py", "_load", "read_text"),
    ("retarget_lab/defaults.py", "_load", "yaml.load"),
    ("retarget_lab/cli/configs.py", "help_text", "read_text"),
    ("retarget_lab/cli/configs.py", "help_text", "yaml.safe_load"),
    ("retarget_lab/cli/configs.py", "other_commands", "read_text"),  # the package's own console scripts
    # the VALUE of a `data.KEY=VALUE` word in a notebook's DATA parameter (a string, not a file)
    ("retarget_lab/cli/notebook.py", "open_data", "yaml.safe_load"),
    ("retarget_lab/data/rig_asset.py", "load_packed_rig", "np.load"),
    ("retarget_lab/data/rig_asset.py", "load_packed_take", "np.load"),
    # the kernel's own status file (a few hundred bytes)
    ("retarget_lab/io/run_files.py", "current_umask", "read_text"),
    # writers: /dev/null for stdout, the run dir's lock file (opened for append)
    ("retarget_lab/errors.py", "wrapper", "os.open"),
    ("retarget_lab/cli/app.py", "_open_lock", "os.open"),  # O_WRONLY | O_APPEND, checked to be a regular file
    # C3D: _check_structure has checked the file (regular, header, parameter records, data size against the
    # file's size) before ezc3d opens it
    ("retarget_lab/io/c3d.py", "read_c3d", "ezc3d.c3d"),
    # a zip member of arrays.npz whose recorded size was checked against its declared shape just before
    ("retarget_lab/io/model_files.py", "_check_members", "zip.open"),
    # Optuna's storages: _open_storage checks the file with storage_file first (an RDB URL names no file)
    ("retarget_lab/sweep/trial.py", "_open_storage", "RDBStorage"),
}


def _callee(call: ast.Call) -> str | None:
    """The reader a call is, as written ('open', 'np.load', 'read_text', 'zip.open'), or None."""
    f = call.func
    if not call.args and not call.keywords and not (isinstance(f, ast.Attribute) and f.attr in ATTRIBUTE_READERS):
        return None  # ezc3d.c3d(), RDBStorage(): an empty object, nothing read
    if isinstance(f, ast.Name):
        return f.id if f.id in NAME_READERS else None
    if not isinstance(f, ast.Attribute):
        return None
    owner = f.value.id if isinstance(f.value, ast.Name) else f.value.attr if isinstance(f.value, ast.Attribute) else ""
    if (owner, f.attr) in MODULE_READERS or (owner in ("pd", "pandas") and f.attr.startswith("read_")):
        return f"{owner}.{f.attr}"
    if f.attr in ATTRIBUTE_READERS:
        return f"{owner}.{f.attr}" if owner in ("os", "zip") else f.attr
    return None


def _writes(call: ast.Call) -> bool:
    """A literal mode argument that writes ('w', 'a', 'x', 'wb', ...)."""
    modes = [a for a in call.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
    modes += [k.value for k in call.keywords if k.arg == "mode" and isinstance(k.value, ast.Constant)]
    return any(isinstance(m, ast.Constant) and set(str(m.value)) & set("wax") for m in modes)


def _guard_lines(function: ast.AST) -> list[int]:
    return [
        node.lineno
        for node in ast.walk(function)
        if isinstance(node, ast.Call)
        and (
            (isinstance(node.func, ast.Name) and node.func.id in GUARDS)
            or (isinstance(node.func, ast.Attribute) and node.func.attr in GUARDS - {"read_text", "read_bytes"})
        )
    ]


def call_sites() -> list[tuple[str, str, str, int, bool]]:
    """(module, function, callee, line, bounded) for every file-reading call under src/."""
    sites = []
    for path in sorted(SRC.rglob("*.py")):
        module = path.relative_to(SRC).as_posix()
        tree = ast.parse(path.read_text(encoding="utf-8"))
        functions = [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
        for call in (n for n in ast.walk(tree) if isinstance(n, ast.Call)):
            callee = _callee(call)
            if callee is None:
                continue
            inner = [f for f in functions if f.lineno <= call.lineno <= (f.end_lineno or f.lineno)]
            function = max(inner, key=lambda f: f.lineno) if inner else None
            name = function.name if function else "<module>"
            guarded = function is not None and any(line < call.lineno for line in _guard_lines(function))
            bounded = module == "retarget_lab/io/safefile.py" or guarded or _writes(call)
            sites.append((module, name, callee, call.lineno, bounded or (module, name, callee) in ALLOWED))
    return sites


def test_every_file_read_goes_through_the_bounded_reader() -> None:
    sites = call_sites()
    assert len(sites) > 20  # the walk finds the readers at all
    bypass = [f"{m}:{line} {fn}() calls {c}" for m, fn, c, line, ok in sites if not ok]
    assert not bypass, "reads that bypass retarget_lab/io/safefile.py:\n" + "\n".join(bypass)


def test_the_allow_list_names_only_real_call_sites() -> None:
    present = {(m, fn, c) for m, fn, c, _, _ in call_sites()}
    stale = sorted(ALLOWED - present)
    assert not stale, f"ALLOWED entries with no such call any more: {stale}"


def test_the_walk_flags_a_reader_that_bypasses(tmp_path, monkeypatch) -> None:
    """The check itself: an unguarded pd.read_csv and a Path.read_text are flagged, a guarded one is not."""
    package = tmp_path / "retarget_lab"
    package.mkdir()
    (package / "bad.py").write_text(
        "import pandas as pd\n"
        "def read_truth(path):\n    return pd.read_csv(path)\n"
        "def read_name(path):\n    return path.read_text()\n"
        "def read_good(path):\n    regular_file(path)\n    return pd.read_csv(path)\n"
        "def write(path):\n    with open(path, 'w') as f:\n        f.write('x')\n"
    )
    monkeypatch.setitem(globals(), "SRC", tmp_path)
    flagged = {(fn, c) for _, fn, c, _, ok in call_sites() if not ok}
    assert flagged == {("read_truth", "pd.read_csv"), ("read_name", "read_text")}
