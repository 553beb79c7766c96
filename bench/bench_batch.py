"""Batch throughput: serial vs a 2-process pool vs a Dask LocalCluster of 2 workers, and the cost of a rerun.

    .venv/bin/python bench/bench_batch.py [TRIALS]      (default 48 synthetic walks of 8 strides: a small lab archive)

Each configuration processes the same archive into a fresh output folder (Plug-in-Gait, Kalman filter, inverse
dynamics, scores); the rerun goes into the serial run's folder, where nothing changed.  Times include the
pool's or cluster's start-up (a Dask LocalCluster's is about 3 s here: the workers are spawned and import the
pipeline, then close), so the ratios grow with the archive; the steady rate (between the first and the last
result) leaves the start-up out.  The figures the issue asks for: pool ≥ 1.8 × serial, Dask ≥ 1.6 ×, rerun < 5 %.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from mobilebody.pipeline.batch import run_batch
from mobilebody.synthetic.lab import generate, write_session


def build(root: Path, trials: int) -> None:
    for k in range(trials):
        paths = write_session(generate(600 + k, strides=8), root / f"P{k:02d}" / "visit1")
        for name in ("truth", "truth_json"):
            paths[name].unlink()


def timed(root: Path, out: Path, **options) -> tuple[float, int, float]:
    """Wall time, trials computed, and the steady rate (trials/s between the first and the last result)."""
    finishes = []

    def progress(done, failed, left, eta):
        if done:
            finishes.append(time.perf_counter())

    start = time.perf_counter()
    result = run_batch(root, out, progress=progress, **options)
    assert not result.failed, [o.error for o in result.failed]
    steady = (len(finishes) - 1) / (finishes[-1] - finishes[0]) if len(finishes) > 1 else float("nan")
    return time.perf_counter() - start, len(result.computed), steady


def main(trials: int = 48) -> None:
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        build(folder / "root", trials)
        # warm-up: imports and the first C3D read out of the serial figure
        timed(folder / "root", folder / "warm", jobs=1)
        serial, n, serial_rate = timed(folder / "root", folder / "serial", jobs=1)
        pool, _, pool_rate = timed(folder / "root", folder / "pool", jobs=2)
        try:
            import distributed  # noqa: F401
            dask, _, dask_rate = timed(folder / "root", folder / "dask", jobs=2, scheduler="dask")
        except ImportError:
            dask = dask_rate = float("nan")
        rerun, recomputed, _ = timed(folder / "root", folder / "serial", jobs=2)
    print(f"{n} trials of 8 strides (synthetic, 100 Hz, plates), Plug-in-Gait + Kalman + inverse dynamics + scores")
    print("  configuration              wall time   trials/s   x serial (target)    steady trials/s   x serial")
    for name, wall, rate, target in (("serial (--jobs 1)", serial, serial_rate, None),
                                     ("process pool (--jobs 2)", pool, pool_rate, 1.8),
                                     ("Dask LocalCluster (2)", dask, dask_rate, 1.6)):
        goal = f"(>= {target})" if target else ""
        print(f"  {name:<26} {wall:7.2f} s   {n / wall:8.2f}   {serial / wall:5.2f} {goal:<10}   {rate:12.2f}"
              f"     {rate / serial_rate:5.2f}")
    print(f"  no-change rerun            {rerun:7.2f} s   {recomputed} recomputed   {100 * rerun / serial:5.1f} % of "
          f"the serial run (target < 5 %)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 48)
