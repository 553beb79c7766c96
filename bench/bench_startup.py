"""CLI start-up: the import time of ``mobilebody.cli`` (which ``--help`` needs), of what ``info`` adds (NumPy, ezc3d,
the C3D reader) and of the stages the other commands load behind their handlers, beside ``import numpy`` alone;
wall times of ``mobilebody --help`` and ``mobilebody info`` on a bundled trial beside ``python -c pass``.  Medians
of 7 fresh interpreters each (issue 30: ≤ 0.15 s of imports).

An import time is the sum of the ``-X importtime`` cumulative times of the statement's top-level imports (the
parent packages included), so ``import mobilebody.cli`` counts ``mobilebody`` too.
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
#: the modules `mobilebody info FILE.c3d` loads: the parser, the C3D reader (NumPy with it), ezc3d (it parses the
#: file), the up axis; tests/test_cli_startup.py checks that info loads no other package
INFO_MODULES = "mobilebody.cli, mobilebody.io.c3d, ezc3d, mobilebody.io.vertical"
TARGET = 0.15

_LINE = re.compile(r"import time:\s+\d+ \|\s+(\d+) \| ( *)(\S+)$")


def import_time(modules: str) -> float:
    """Import time (s) of ``import <modules>`` in a fresh interpreter: the cumulative ``-X importtime`` of each
    top-level import after the interpreter's own start-up (``site``)."""
    run = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {modules}"], capture_output=True,
                         text=True, check=True)
    total, started = 0, False
    for line in run.stderr.splitlines():
        match = _LINE.search(line)
        if match is None or match.group(2):            # not an import line, or nested in another import
            continue
        if started:
            total += int(match.group(1))
        started = started or match.group(3) == "site"
    return total / 1e6


def wall(command: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(command, capture_output=True, check=True)
    return time.perf_counter() - start


def median(f, *args, n: int = 7) -> float:
    return statistics.median(f(*args) for _ in range(n))


def main() -> None:
    cli = [sys.executable, "-m", "mobilebody.cli"]
    bare = median(wall, [sys.executable, "-c", "pass"])
    numpy = median(import_time, "numpy")
    if sys.flags.dont_write_bytecode:
        print("note: PYTHONDONTWRITEBYTECODE is set: the project's modules are compiled from source in every run")
    print(f"python -c pass:                        {bare:6.3f} s wall")
    print(f"import numpy                           {numpy:6.3f} s  (alone, for scale)")
    rows = [("mobilebody.cli", f"--help; target <= {TARGET} s"), (INFO_MODULES, f"info; target <= {TARGET} s"),
            ("mobilebody.pipeline", "behind its commands"), ("mobilebody.model.simulate", "behind its commands"),
            ("mobilebody.validation", "behind its commands")]
    for modules, note in rows:
        seconds = median(import_time, modules)
        name = "(info's imports)" if modules == INFO_MODULES else modules
        print(f"import {name:31s} {seconds:6.3f} s  = {seconds / numpy:4.2f} x numpy  ({note})")
    for label, arguments in (("--help", ["--help"]), (f"info {TRIAL.name}", ["info", str(TRIAL)])):
        seconds = median(wall, cli + arguments)
        print(f"mobilebody {label:27s} {seconds:6.3f} s wall  (python -c pass + {seconds - bare:.3f} s)")


if __name__ == "__main__":
    main()
