"""Threads for work that runs in compiled code which releases Python's lock (``scipy.signal``'s filters,
``scipy.fft``): independent series split over the CPUs this process may use.

``MOBILEBODY_THREADS`` sets the number (``1`` runs everything in the calling thread, as a batch whose worker
processes already fill the machine does); by default it is the CPUs available to the process, at most
:data:`MAX_THREADS`.  Results do not depend on it: every series is computed whole by one thread, in the same order
of operations.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

#: more threads than this gain little on the filters' memory-bound loops
MAX_THREADS = 4
ENVIRONMENT_VARIABLE = "MOBILEBODY_THREADS"


def worker_threads() -> int:
    """The number of threads to split work over (at least 1)."""
    setting = os.environ.get(ENVIRONMENT_VARIABLE, "").strip()
    if setting:
        try:
            return max(1, int(setting))
        except ValueError:
            raise ValueError(f"{ENVIRONMENT_VARIABLE} must be a whole number of threads, not {setting!r}") from None
    try:
        available = len(os.sched_getaffinity(0))
    except AttributeError:          # not on Linux
        available = os.cpu_count() or 1
    return max(1, min(MAX_THREADS, available))


_pools: dict[int, ThreadPoolExecutor] = {}
_pools_lock = threading.Lock()


def _pool(threads: int) -> ThreadPoolExecutor:
    """One pool per thread count, kept for the process: a long trial's smoothing runs thousands of rounds, and
    starting threads for each cost more than some rounds' work."""
    with _pools_lock:
        pool = _pools.get(threads)
        if pool is None:
            pool = _pools[threads] = ThreadPoolExecutor(threads, thread_name_prefix="mobilebody")
        return pool


def run_all(tasks, parallel: bool = True) -> None:
    """Run the callables ``tasks`` (no arguments; each writes its own part of a result), over
    :func:`worker_threads` threads when there are several and ``parallel`` (the caller's judgement that the
    work outweighs handing it to threads); the first exception is raised here."""
    tasks = list(tasks)
    threads = min(worker_threads(), len(tasks)) if parallel else 1
    if threads <= 1:
        for task in tasks:
            task()
        return
    futures = [_pool(worker_threads()).submit(task) for task in tasks]
    for future in futures:
        future.result()
