"""`retarget-lab-report --paper --quick`: the reproduction report runs its experiments and writes report.md with a
row per claim (paper / embedded / rig / verdict) and valid PNG figures; the rig column comes from the packed rig
(no shared data needed), and `--no-rig` skips it with a note."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import ROOT
from matplotlib.image import imread

from retarget_lab.reproduction.report import CLAIMS, FIGURES
from retarget_lab.reproduction.rules import QUOTES

CLAIM_IDS = [c.id for c in CLAIMS] + [f"{c.id}v" for c in CLAIMS if c.on_val]
VERDICTS = ("holds", "partly", "does not hold", "skipped")


def _run(out: Path, env: dict[str, str], *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "retarget_lab.cli.report", "--paper", "--quick", "--out", str(out), *extra]
    return subprocess.run(cmd, cwd=out.parent, env=env, capture_output=True, text=True, timeout=300)


def _claim_rows(report: str) -> dict[str, list[str]]:
    lines = report.splitlines()
    start = lines.index("| # | claim | paper | embedded | rig | verdict |")
    rows = {}
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split(" | ")]
        rows[cells[0]] = cells
    return rows


def _check_common(out: Path) -> tuple[dict[str, list[str]], dict]:
    report = (out / "report.md").read_text()
    rows = _claim_rows(report)
    assert list(rows) == CLAIM_IDS
    for cid, cells in rows.items():
        assert len(cells) == 6, (cid, cells)
        assert cells[2] and cells[3] and cells[4], (cid, cells)
        assert cells[5].startswith("embedded: **") and "rig: **" in cells[5], cells[5]
        assert any(f"embedded: **{v}**" in cells[5] for v in VERDICTS), cells[5]
    for name in FIGURES:
        path = out / "figures" / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert imread(path).shape[0] > 100, name
        assert f"(figures/{name})" in report
    assert "How our data differ from the paper's" in report and "Verdict rules" in report
    for quote in QUOTES.values():  # every rule quotes the sentence it tests
        assert quote in report
    assert "9 hand-retargeted frames" in report and "not given" not in report
    # the runs' warnings are counted over the seeds in the report, each seed's rows in data/, not on the console
    assert "## Warnings from the runs" in report
    for name in json.loads((out / "claims.json").read_text())["sessions"]:
        assert (out / "data" / f"{name}_warnings.csv").read_text().startswith('"run","region","warning","seed"')
    assert not list(out.rglob(".*.*")), "temporary files left behind"
    claims = json.loads((out / "claims.json").read_text())
    assert [c["id"] for c in claims["claims"]] == CLAIM_IDS and claims["quick"] is True
    n_seeds = len(claims["settings"]["seeds"])
    for c in claims["claims"]:  # every number shown comes with its value per seed
        assert all(len(v) == n_seeds for v in c["values"]["embedded"].values()), c["id"]
    return rows, claims


@pytest.mark.slow
def test_paper_report_quick_with_rig(tmp_path: Path) -> None:
    out = tmp_path / "paper"
    # the rig session comes from the packed asset: no shared data is looked up
    env = {**os.environ, "RETARGET_LAB_ROOT": str(ROOT), "RETARGET_LAB_SHARED": str(tmp_path / "no_shared")}
    done = _run(out, env)
    assert done.returncode == 0, done.stderr
    rows, claims = _check_common(out)
    assert claims["rig_skipped"] is None and len(claims["sessions"]) == 2
    assert "edge of its grid" not in done.stderr and "run warnings, listed in report.md" in done.stderr
    assert "| embedded | RBFN paper, shape chosen on " in (out / "report.md").read_text()
    assert all("rig: **skipped**" not in cells[5] for cells in rows.values())
    assert not rows["P1"][4].startswith("skipped")
    # medians with ranges over the 2 seeds of --quick, and the agreement of the seeds
    assert "[" in rows["P2"][3] and "–" in rows["P2"][3] and "seeds)" in rows["P2"][5]
    assert claims["settings"]["seeds"] == [0, 1]


@pytest.mark.slow
def test_paper_report_quick_without_rig(tmp_path: Path) -> None:
    out = tmp_path / "paper"
    env = {**os.environ, "RETARGET_LAB_ROOT": str(ROOT)}
    done = _run(out, env, "--no-rig", "--seeds", "1")
    assert done.returncode == 0, done.stderr
    assert "rig session skipped" in done.stderr
    rows, claims = _check_common(out)
    assert claims["rig_skipped"] == "--no-rig was given"
    assert all(cells[4].startswith("skipped:") and "rig: **skipped**" in cells[5] for cells in rows.values())
    assert "rig session: **skipped**" in (out / "report.md").read_text()


@pytest.mark.slow
def test_paper_flags_only_with_paper(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "retarget_lab.cli.report", "--quick"]
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "--quick" in done.stderr and "Traceback" not in done.stderr
    cmd = [sys.executable, "-m", "retarget_lab.cli.report", "--paper", "some_sweep"]  # read before anything runs
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.strip() == "error: some_sweep: no such sweep directory"
    cmd = [sys.executable, "-m", "retarget_lab.cli.report", "--paper", "--storage", "sqlite:///x.db"]
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "--paper" in done.stderr
    cmd = [sys.executable, "-m", "retarget_lab.cli.report", "--paper", "--seeds", "0"]
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.strip() == "error: --seeds: must be an integer in [1, 100], got 0"
