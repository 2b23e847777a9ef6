"""Checked writes: every write is checked, ezc3d's included (it reports no error and leaves a short file on a
full disk), nothing partial is renamed into place, and a failed export leaves the folder as it was. The disk
is really full for the writer: a fresh process under RLIMIT_FSIZE (writes past the limit fail with EFBIG)."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXPORT = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG instead of killing us
from retarget_lab.cli.export_session import main
import retarget_lab.data.embedded, retarget_lab.io, ezc3d  # imported before the limit
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
main(sys.argv[1:])
"""


def export(out: Path, *args: str, limit: int = 1 << 40) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", EXPORT.format(limit=limit), str(out), *args], capture_output=True, text=True, timeout=300
    )


def snapshot(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
        for p in sorted(folder.rglob("*"))
    }


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("export") / "session"
    proc = export(out)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out


@pytest.mark.slow
@pytest.mark.parametrize("limit", [20_000, 1_000_000])  # RLIMIT_FSIZE is per file: the largest take fails
def test_a_full_disk_leaves_nothing_behind(tmp_path, limit: int) -> None:
    out = tmp_path / "session"
    proc = export(out, limit=limit)
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in proc.stderr
    assert (
        lines[0].startswith(f"error: {out / 'takes'}/")
        and ": cannot write: the written C3D file is incomplete" in lines[0]
    )
    assert not out.exists() or not any(out.iterdir())
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no staging folder left


@pytest.mark.slow
def test_a_failed_overwrite_leaves_the_folder_as_it_was(exported, tmp_path) -> None:
    import shutil

    out = Path(shutil.copytree(exported, tmp_path / "session"))
    (out / "notes.txt").write_text("mine")
    before = snapshot(out)
    proc = export(out, "--seed", "1", "--overwrite", limit=400_000)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1, proc.stderr[-2000:]
    assert snapshot(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["session"]
    ok = export(out, "--seed", "1", "--overwrite")
    assert ok.returncode == 0 and snapshot(out) != before and (out / "notes.txt").read_text() == "mine"


def test_ezc3d_short_write_is_detected(tmp_path) -> None:
    """write_c3d itself under the limit: one RetargetError line, no file at the destination."""
    code = (
        "import resource, signal, numpy as np\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "from retarget_lab.errors import RetargetError\n"
        "from retarget_lab.io import write_c3d\n"
        "import ezc3d\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (10000, 10000))\n"
        "try:\n"
        f"    write_c3d({str(tmp_path / 't.c3d')!r}, ['a', 'b', 'c'], np.ones((2000, 3, 3)), 120.0)\n"
        "except RetargetError as err:\n"
        "    print(err)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith(f"{tmp_path / 't.c3d'}: cannot write: ")
    assert os.listdir(tmp_path) == []
