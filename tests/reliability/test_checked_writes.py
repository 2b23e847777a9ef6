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


# ---------------------------------------------------------------------------------------------- retarget outputs
RETARGET = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
from retarget_lab.cli.retarget import main
import retarget_lab.inference.retarget, retarget_lab.io.model_files, torch, sklearn  # imported before the limit
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
sys.argv[0] = "retarget-lab-retarget"
main(sys.argv[1:])
"""


def retarget(*args: str, limit: int = 1 << 40) -> subprocess.CompletedProcess:
    code = RETARGET.format(limit=limit)
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def retarget_inputs(tmp_path_factory, embedded_session) -> Path:
    """A saved RBFN model and two versions of two takes (old/: 200 frames each; new/: t1 of 200 other frames,
    t2 the whole 1320-frame monologue, whose weights CSV is larger than the disk allows below)."""
    from retarget_lab.experiments.run import run_experiment
    from retarget_lab.io import write_trc
    from retarget_lab.io.model_files import save_retargeter

    root = tmp_path_factory.mktemp("retarget")
    rt = run_experiment(embedded_session, model={"name": "rbfn", "shape_search": False}).retargeter
    save_retargeter(rt, root / "model", meta={"units": "mm"})
    s = embedded_session
    markers = list(s.marker_names)
    takes = {
        "old": {"t1": s.takes["neutral"][:200], "t2": s.takes["happy"][:200]},
        "new": {"t1": s.takes["sad"][:200], "t2": s.takes["monologue"]},
    }
    for version, named in takes.items():
        (root / version).mkdir()
        for name, positions in named.items():
            write_trc(root / version / f"{name}.trc", markers, positions, s.rate, units="mm")
    return root


@pytest.mark.parametrize("limit", [150_000, 750_000])
def test_a_failed_retarget_leaves_the_old_set_whole(retarget_inputs, tmp_path, limit) -> None:
    """A full disk halfway through the outputs: the new t1's files (100 and 143 KB) fit, the new t2's do not (150 KB:
    its CSV, 651 KB, fails; 750 KB: its CSV is written, its JSON, 902 KB, fails). The folder keeps the old set
    byte for byte (before, the files written were renamed in one by one: the new t2.csv beside the old t2.json,
    which apply_weights.py keys), and no staging folder is left."""
    root, out = retarget_inputs, tmp_path / "out"
    first = retarget(root / "model", root / "old" / "t1.trc", root / "old" / "t2.trc", "--out", out)
    assert first.returncode == 0, first.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == ["apply_weights.py", "t1.csv", "t1.json", "t2.csv", "t2.json"]
    before = snapshot(out)
    sizes = {p.name: p.stat().st_size for p in out.iterdir()}
    assert max(sizes.values()) < limit  # the old set itself fits: only the new t2's outputs are too large
    failed = retarget(root / "model", root / "new" / "t1.trc", root / "new" / "t2.trc", "--out", out, limit=limit)
    assert failed.returncode == 2, failed.stderr[-2000:]
    lines = failed.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {out / 't2.'}") and "File too large" in lines[0]
    assert snapshot(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    again = retarget(root / "model", root / "new" / "t1.trc", root / "new" / "t2.trc", "--out", out)
    assert again.returncode == 0, again.stderr[-2000:]
    assert snapshot(out) != before and sorted(p.name for p in out.iterdir()) == sorted(before)
