"""The throwaway cluster of scripts/cluster.sh (single-node SLURM + PostgreSQL on 127.0.0.1) as a pytest fixture.

`cluster` (session scope) starts it once for the test session and stops it at the end, unless it was already
running (a developer's own `scripts/cluster.sh up`), which it leaves as it was. Where the cluster cannot be
started (not root, no apt-get), the tests that use it skip, except under CI=true, where they fail: CI's
.ci/run installs and starts everything they need. Each test uses its own study name and sweep folder, so
tests never see each other's trials.
"""

from __future__ import annotations

import ipaddress
import os
import re
import subprocess
import uuid
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "cluster.sh"
STATE = Path(os.environ.get("RETARGET_LAB_CLUSTER_DIR", "/tmp/retarget-lab-cluster"))
# The pid files of the cluster's servers (scripts/cluster.sh); PostgreSQL's names its postmaster on line 1.
DAEMONS = {
    "slurmctld": STATE / "slurm" / "slurmctld.pid",
    "slurmd": STATE / "slurm" / "slurmd.pid",
    "slurmdbd": STATE / "slurm" / "slurmdbd.pid",
    "mariadbd": STATE / "mariadb" / "mariadbd.pid",
    "postgres": STATE / "postgres" / "data" / "postmaster.pid",
    "munged": Path("/run/munge/munged.pid"),  # a Unix socket only
}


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


def daemon_pids() -> dict[str, int]:
    """The pid of each running server of the cluster, by name."""
    return {name: int(path.read_text().split()[0]) for name, path in DAEMONS.items() if path.exists()}


def listening(pid: int) -> list[tuple[str, int]]:
    """(address, port) of every TCP socket process `pid` listens on and every UDP socket it has bound, read from
    /proc (no `ss` needed): its fds name the sockets' inodes, /proc/net/{tcp,tcp6,udp,udp6} their addresses."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        match = re.fullmatch(r"socket:\[(\d+)\]", os.readlink(fd)) if fd.is_symlink() else None
        if match:
            inodes.add(match.group(1))
    found = []
    for table, state in (("tcp", "0A"), ("tcp6", "0A"), ("udp", "07"), ("udp6", "07")):  # LISTEN; UDP: unconnected
        path = Path("/proc/net") / table
        rows = path.read_text().splitlines()[1:] if path.exists() else []
        for row in rows:
            fields = row.split()
            if fields[3] == state and fields[9] in inodes:
                found.append(_address(fields[1]))
    return found


def _address(text: str) -> tuple[str, int]:
    """/proc/net/tcp's `0100007F:1AA3` -> ("127.0.0.1", 6819): the address in 32-bit words of host (little-endian)
    byte order, the port in hex."""
    hexaddr, hexport = text.split(":")
    words = [bytes.fromhex(hexaddr[i : i + 8])[::-1] for i in range(0, len(hexaddr), 8)]
    return str(ipaddress.ip_address(b"".join(words))), int(hexport, 16)
