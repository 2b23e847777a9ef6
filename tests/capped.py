"""Run a snippet of Python in a fresh process under a memory cap (RLIMIT_AS) and a time cap, for the tests of
bounded resources: an input that made the code allocate gigabytes or loop for minutes fails these caps.

The memory cap is `memory_gb` above the address space the process holds once `setup` (the imports) has run:
torch alone maps more than a gigabyte of address space it never touches, so an absolute cap would measure
the imports, not the input."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CAP = """
import resource
_vm = next(int(line.split()[1]) * 1024 for line in open("/proc/self/status") if line.startswith("VmSize:"))
_cap = _vm + int({memory_gb} * 2**30)
resource.setrlimit(resource.RLIMIT_AS, (_cap, _cap))
resource.setrlimit(resource.RLIMIT_CPU, ({cpu}, {cpu}))
"""


def run_capped(
    code: str, memory_gb: float = 1.0, seconds: float = 60.0, setup: str = ""
) -> subprocess.CompletedProcess:
    """`python -c setup + code`, `code` with at most `memory_gb` more address space and `seconds` of CPU time
    (and twice that of wall time)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "tests"), str(ROOT / "tests" / "fixtures")])}
    program = setup + CAP.format(memory_gb=memory_gb, cpu=int(seconds) + 1) + code
    return subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=seconds * 2, env=env)
