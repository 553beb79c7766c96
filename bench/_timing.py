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


def timings(fn, repeat: int = 9) -> list[float]:
    """Wall-clock times (s) of ``repeat`` calls of ``fn`` after one warm-up call (for medians and spreads)."""
    fn()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times
