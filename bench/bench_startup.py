"""CLI start-up: the import time of ``mobilebody.cli`` (which ``--help`` and ``info`` need) and of the stages the
other commands load behind their handlers, beside ``python -c pass``; wall times of ``mobilebody --help`` and
``mobilebody info`` on a bundled trial.  Medians of 7 fresh interpreters each (issue 30: ≤ 0.15 s of imports).
"""

from __future__ import annotations

import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TRIAL = ROOT / "data" / "btkdata" / "FunctionalWalk.c3d"


def import_time(module: str) -> float:
    """Cumulative import time of ``module`` (s) in a fresh interpreter, from ``-X importtime``."""
    run = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"], capture_output=True,
                         text=True, check=True)
    pattern = re.compile(r"import time:\s+\d+ \|\s+(\d+) \| " + re.escape(module) + r"$")
    return max(int(m.group(1)) for line in run.stderr.splitlines() if (m := pattern.search(line))) / 1e6


def wall(command: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(command, capture_output=True, check=True)
    return time.perf_counter() - start


def median(f, *args, n: int = 7) -> float:
    return statistics.median(f(*args) for _ in range(n))


def main() -> None:
    cli = [sys.executable, "-m", "mobilebody.cli"]
    bare = median(wall, [sys.executable, "-c", "pass"])
    print(f"python -c pass:                    {bare:6.3f} s wall")
    for module in ("mobilebody.cli", "mobilebody.pipeline", "mobilebody.model.simulate", "mobilebody.validation"):
        print(f"import {module:27s} {median(import_time, module):6.3f} s  "
              + ("(--help, info; target <= 0.15 s)" if module == "mobilebody.cli" else "(behind its commands)"))
    print(f"mobilebody --help:                 {median(wall, cli + ['--help']):6.3f} s wall")
    print(f"mobilebody info {TRIAL.name}:  {median(wall, cli + ['info', str(TRIAL)]):6.3f} s wall")


if __name__ == "__main__":
    main()
