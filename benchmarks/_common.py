"""Shared benchmark helpers: a clean BLAS environment, the machine description, peak memory."""

from __future__ import annotations

import os
import platform
import resource
import sys

SLOW_BLAS_VARS = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")


def clean_blas_env() -> None:
    """Re-run this script without OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE (they slow numpy on these machines).
    Must run before numpy is imported; changes this benchmark's own process only."""
    if any(v in os.environ for v in SLOW_BLAS_VARS):
        env = {k: v for k, v in os.environ.items() if k not in SLOW_BLAS_VARS}
        env["BENCH_UNSET_BLAS_VARS"] = ",".join(v for v in SLOW_BLAS_VARS if v in os.environ)
        os.execve(sys.executable, [sys.executable, *sys.argv], env)


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def print_machine() -> None:
    from threadpoolctl import threadpool_info

    load = os.getloadavg()
    print(f"machine: {os.cpu_count()} CPUs, {cpu_model()}, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    unset = os.environ.get("BENCH_UNSET_BLAS_VARS")
    print(f"unset for this process: {unset or 'nothing (neither OPENBLAS_CORETYPE nor OPENBLAS_L2_SIZE was set)'}")
    for pool in threadpool_info():
        print(
            f"  threadpool: {pool['internal_api']} {pool.get('version')} {pool.get('architecture', '')} "
            f"threads={pool['num_threads']}"
        )


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far (Linux reports ru_maxrss in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
