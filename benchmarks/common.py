"""What every benchmark shares: one-core pinning and median timing."""

import os
import statistics
import time
from collections.abc import Callable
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
