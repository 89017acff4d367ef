"""What every benchmark shares: one-core pinning, median timing, cold caches, per-process measurements."""

import os
import statistics
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

T = TypeVar("T")


def pin_one_core() -> int:
    """Run this process (and the BLAS threads it starts later) on one core, as the speed budgets state."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    core = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    return core


def median_time(fn: Callable[[], T], repeats: int) -> tuple[float, T]:
    """Median wall time of `repeats` (>= 1) calls, seconds, and the first call's result."""
    times, results = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        results.append(fn())
        times.append(time.perf_counter() - t0)
    return statistics.median(times), results[0]


def drop_page_cache() -> bool:
    """Empty the kernel's page cache (needs root), so the next reads come from disk; False where not allowed."""
    os.sync()
    try:
        Path("/proc/sys/vm/drop_caches").write_text("3\n")
    except OSError:
        return False
    return True


@dataclass(frozen=True)
class ProcessRun:
    """One command run in a fresh process: wall time, its own CPU time and its own peak resident memory."""

    wall_s: float
    cpu_s: float
    peak_rss_mb: float


def run_process(command: list[str], *, env: dict[str, str] | None = None) -> ProcessRun:
    """Run a command to completion, measuring that process alone (and the children it waited for).

    Raises:
        subprocess.CalledProcessError: the command failed.
    """
    t0 = time.perf_counter()
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    stderr = proc.stderr.read() if proc.stderr else b""
    if proc.returncode != 0:
        raise subprocess.CalledProcessError(proc.returncode, command, stderr=stderr)
    # ru_maxrss is in KiB on Linux
    return ProcessRun(wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024.0)
