"""The throwaway cluster of scripts/cluster.sh (single-node SLURM + PostgreSQL on 127.0.0.1) as a pytest fixture.

`cluster` (session scope) starts it once for the test session and stops it at the end, unless it was already
running (a developer's own `scripts/cluster.sh up`), which it leaves as it was. Where the cluster cannot be
started (not root, no apt-get), the tests that use it skip, except under CI=true, where they fail: CI's
.ci/run installs and starts everything they need. Each test uses its own study name and sweep folder, so
tests never see each other's trials.
"""

from __future__ import annotations

import os
import subprocess
import uuid
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "cluster.sh"


@dataclass(frozen=True)
class Cluster:
    url: str  # the throwaway database, postgresql://...@127.0.0.1:PORT/retarget

    def study(self, prefix: str) -> str:
        """A study name no other test (or earlier session on a kept cluster) uses."""
        return f"{prefix}_{uuid.uuid4().hex[:8]}"

    def psql(self, sql: str) -> str:
        """Run `sql` as the throwaway user; its output (tuples only)."""
        return _script_env(["psql", self.url, "-qtA", "-c", sql]).stdout.strip()


def _script_env(args: list[str], timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout, check=True)


def _cannot(why: str) -> None:
    if os.environ.get("CI") == "true":
        pytest.fail(f"the test cluster is needed under CI=true: {why}")
    pytest.skip(f"the test cluster is not available: {why}")


def _script(command: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SCRIPT), command], capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="session", name="cluster")
def cluster_fixture():  # a test module imports this (pytest finds it there) and asks for `cluster`
    if os.geteuid() != 0:
        _cannot("scripts/cluster.sh runs the daemons as root")
    running = _script("status").returncode == 0
    started = _script("up")
    if started.returncode != 0:
        _cannot(f"scripts/cluster.sh up failed: {started.stderr.strip()}")
    yield Cluster(url=started.stdout.strip().splitlines()[-1])
    if not running:
        _script("down")


def slurm(*args: str) -> str:
    """A SLURM command's output (squeue, scontrol, scancel, ...)."""
    return _script_env(list(args), timeout=60).stdout


def pg_ctl(action: str) -> None:
    """Stop, start or restart the cluster's PostgreSQL server (a server fault, as an operator would cause it)."""
    data = Path(os.environ.get("RETARGET_LAB_CLUSTER_DIR", "/tmp/retarget-lab-cluster")) / "postgres" / "data"
    bins = sorted(Path("/usr/lib/postgresql").glob("*/bin/pg_ctl"))
    cmd = ["runuser", "-u", "postgres", "--", str(bins[-1]), "-D", str(data), "-m", "fast", "-w", action]
    if action in ("start", "restart"):
        cmd += ["-l", str(data.parent / "server.log")]
    _script_env(cmd, timeout=60)
