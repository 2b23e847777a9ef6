"""Run a snippet of Python in a fresh process under a memory cap (RLIMIT_AS) and a time cap, for the tests of
bounded resources: an input that made the code allocate gigabytes or loop for minutes fails these caps."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_capped(code: str, memory_gb: float = 2.0, seconds: float = 60.0) -> subprocess.CompletedProcess:
    """`python -c code` with at most `memory_gb` of address space and `seconds` of CPU (and wall) time."""

    def limits() -> None:
        cap = int(memory_gb * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
        cpu = int(seconds) + 1
        resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu))

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "tests"), str(ROOT / "tests" / "fixtures")])}
    return subprocess.run(
        [sys.executable, "-c", code], preexec_fn=limits, capture_output=True, text=True, timeout=seconds * 2, env=env
    )
