"""CPU-time measurement shared by the benchmark scripts (``experiments/bench_*.py``)."""

from __future__ import annotations

import time
from typing import Callable


def best_cpu_time(fn: Callable[[], object], repeat: int) -> float:
    """Least CPU time [s] of this process over ``repeat`` calls of ``fn()`` (other load on the machine does not
    count; the minimum is the least disturbed run)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best
