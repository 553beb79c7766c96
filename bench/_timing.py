"""Wall-clock timing shared by the benchmarks."""

from __future__ import annotations

import time


def seconds(fn, repeat: int = 1) -> float:
    """Best wall-clock time of ``repeat`` calls of ``fn``."""
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best
