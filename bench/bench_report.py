"""`make report` (``mobilebody validate --jobs 2``) end to end, against each study run alone in one process one
after the other (what ``--jobs 1`` spends on the studies).  Target: 2 minutes here (issue 30)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_S = 120.0


def studies_alone() -> list[tuple[str, float]]:
    """Wall time of each study, one after the other in this process (one BLAS thread, as in a worker)."""
    import matplotlib

    matplotlib.use("Agg")
    from mobilebody import datasets
    from mobilebody.validation import STUDIES

    times = []
    for study in STUDIES:
        start = time.perf_counter()
        study.run(datasets.data_dir(), lambda label: None)
        times.append((study.name, time.perf_counter() - start))
    return times


def report_wall(jobs: int) -> float:
    """Wall time of ``mobilebody validate --jobs`` into a temporary folder (a fresh interpreter, as make runs it)."""
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "mobilebody.cli", "validate", "--out", out, "--quiet",
                        "--jobs", str(jobs)], check=True, env={**os.environ, "MPLBACKEND": "Agg"})
        wall = time.perf_counter() - start
        assert (Path(out) / "validation.pdf").exists()
    return wall


if __name__ == "__main__":
    os.environ.update({name: "1" for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")})
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    wall = report_wall(2)
    print(f"mobilebody validate --jobs 2: {wall:6.1f} s   (target <= {TARGET_S:.0f} s: "
          f"{'met' if wall <= TARGET_S else 'NOT met'})")
    alone = studies_alone()
    total = sum(t for _, t in alone)
    for name, t in sorted(alone, key=lambda item: -item[1]):
        print(f"  {name:34s} {t:6.1f} s alone")
    print(f"studies one after the other: {total:6.1f} s; --jobs 2 end to end is {total / wall:.2f}x faster "
          f"(the longest study alone {max(t for _, t in alone):.1f} s bounds it, the PDF is drawn after)")
