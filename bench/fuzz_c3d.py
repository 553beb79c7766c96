"""Mutated real C3D files through the command line: no crash, no hang, no traceback (issue 25).

    python bench/fuzz_c3d.py [N_INFO [N_KINEMATICS [SEED]]]     # default 1000 200 0

Each mutation (byte flips, zeroed 512-byte blocks, truncations, header words, parameter-section bytes) of a
bundled Vicon/c3d.org file goes through ``mobilebody info`` (and a share through ``kinematics --model pig``, its
default filter and kinetics) in
its own process with a 30 s limit.  Outcomes: ``ok`` (exit 0), ``error`` (exit 1 with one ``error:`` line),
``crash`` (killed by a signal), ``hang`` (over 30 s), ``traceback``.  For ``kinematics`` an exit 0 whose angles
differ from the unmutated file's by more than 1° without a warning on stderr is ``silent``.
"""

from __future__ import annotations

import collections
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
DATA = ROOT / "data"
SOURCES = sorted(p for p in DATA.rglob("*.c3d") if p.stat().st_size < 3_000_000)
KINEMATIC = [DATA / "btkdata/PiG_Motion3_noFF.c3d", DATA / "c3d-org/sample09/PlugInC3D.c3d"]
LIMIT = 30.0


def mutate(data: bytes, rng: np.random.Generator) -> tuple[bytes, str]:
    """One seeded mutation of a file's bytes and what it was."""
    raw = bytearray(data)
    parameter_start = (raw[0] - 1) * 512 if raw[0] else 512
    kind = rng.choice(["flip", "zero", "truncate", "header", "parameters"])
    if kind == "flip":
        for position in rng.integers(0, len(raw), rng.integers(1, 12)):
            raw[position] ^= 1 << int(rng.integers(0, 8))
    elif kind == "zero":
        block = int(rng.integers(0, max(len(raw) // 512, 1)))
        raw[block * 512:(block + 1) * 512] = bytes(min(512, len(raw) - block * 512))
    elif kind == "truncate":
        raw = raw[:int(rng.integers(0, len(raw)))]
    elif kind == "header":
        word = int(rng.integers(0, 256))
        value = int(rng.choice([0, 1, 0x7FFF, 0x8000, 0xFFFF, int(rng.integers(0, 0x10000))]))
        raw[2 * word:2 * word + 2] = value.to_bytes(2, "little")
    else:
        end = min(len(raw), parameter_start + 512 * max(raw[parameter_start + 2] if parameter_start + 2 < len(raw)
                                                        else 1, 1))
        for position in rng.integers(parameter_start, max(end, parameter_start + 1), rng.integers(1, 6)):
            if position < len(raw):
                raw[position] = int(rng.integers(0, 256))
    return bytes(raw), str(kind)


def run(argv: list[str]) -> tuple[str, str]:
    try:
        result = subprocess.run([sys.executable, "-m", "mobilebody.cli", *argv], capture_output=True, encoding="utf-8", errors="replace",
                                timeout=LIMIT, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return "hang", ""
    if result.returncode < 0:
        return "crash", f"signal {-result.returncode}"
    if "Traceback" in result.stderr:
        return "traceback", result.stderr.strip().splitlines()[-1]
    if result.returncode == 0:
        return "ok", result.stderr + "\n--stdout--\n" + result.stdout
    lines = [x for x in result.stderr.strip().splitlines() if "error:" in x]
    return ("error", lines[-1]) if lines else ("traceback", result.stderr.strip()[-200:])


def angles(folder: Path) -> np.ndarray | None:
    path = folder / "angles.csv"
    return np.genfromtxt(path, delimiter=",", skip_header=1) if path.exists() else None


def main(n_info: int = 1000, n_kinematics: int = 200, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    outcomes: dict[str, collections.Counter] = {"info": collections.Counter(), "kinematics": collections.Counter()}
    examples: dict[str, list] = collections.defaultdict(list)
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        references = {}
        for source in KINEMATIC:
            out = folder / f"ref_{source.stem}"
            run(["kinematics", str(source), "--model", "pig", "--out", str(out)])
            references[source] = angles(out)
        jobs = []
        for i in range(n_info + n_kinematics):
            command = "info" if i < n_info else "kinematics"
            source = SOURCES[int(rng.integers(len(SOURCES)))] if command == "info" else \
                KINEMATIC[int(rng.integers(len(KINEMATIC)))]
            data, kind = mutate(source.read_bytes(), rng)
            path = folder / f"m{i:05d}.c3d"
            path.write_bytes(data)
            jobs.append((command, source, path, kind))

        def one(job):
            command, source, path, kind = job
            if command == "info":
                return job, run(["info", str(path)])
            out = path.with_suffix("")
            outcome, text = run(["kinematics", str(path), "--model", "pig", "--out", str(out)])
            if outcome == "ok":
                mine, theirs = angles(out), references[source]
                warned = bool(text.split("--stdout--")[0].strip())
                if mine is None or theirs is None or mine.shape != theirs.shape:
                    silent = not warned
                else:
                    with np.errstate(invalid="ignore"):
                        changed = bool(np.nanmax(np.abs(mine[:, 2:] - theirs[:, 2:]), initial=0) > 1.0)
                    # frames that lost their angles must show in the console's count
                    lost = bool((np.isnan(mine) & ~np.isnan(theirs)).any()) and "100.0 %" in text
                    silent = (changed and not warned) or lost
                if silent:
                    outcome = "silent"
            return job, (outcome, text)

        with ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:
            for (command, source, path, kind), (outcome, text) in pool.map(one, jobs):
                outcomes[command][outcome] += 1
                if outcome in ("crash", "hang", "traceback", "silent") and len(examples[outcome]) < 8:
                    examples[outcome].append((command, source.name, kind, path.name, text[:160]))
    for command, counter in outcomes.items():
        print(f"{command:10s} " + ", ".join(f"{k} {v}" for k, v in sorted(counter.items())))
    print_examples(examples)
    return {"outcomes": outcomes, "examples": dict(examples)}


def print_examples(examples: dict) -> None:
    """The first cases of each bad outcome, one line each."""
    for outcome, cases in examples.items():
        print(f"-- {outcome}")
        for case in cases:
            print("   ", *case)


if __name__ == "__main__":
    arguments = [int(a) for a in sys.argv[1:4]]
    main(*arguments)
