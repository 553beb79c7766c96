"""Mutated TRC trials and subject files through the command line: no crash, hang or traceback (issue 25).

    python bench/fuzz_text.py [N [SEED]]        # default 200 0

Each mutation of a bundled text file (characters replaced, lines dropped or duplicated, numbers turned into
NaN, huge values or words, the file truncated) goes in its own process through ``mobilebody info`` or ``smooth`` (TRC), or
``mobilebody kinematics`` (TRC walk with its static, or a Vicon walk with a mutated ``--subject`` file).
Outcomes as in ``fuzz_c3d.py``: ``ok``, ``error`` (one line), ``crash``, ``hang``, ``traceback``.
"""

from __future__ import annotations

import collections
import os
import re
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fuzz_c3d import DATA, print_examples, run  # noqa: E402

OPENSIM = DATA / "opensim-models/Gait2354_Simbody"
SUBJECTS = [DATA / "pycgm/Test.vsk", DATA / "c3d-org/sample09/42798.mp"]
NUMBER = re.compile(r"-?\d+\.?\d*(?:[eE][-+]?\d+)?")


def mutate_text(text: str, rng: np.random.Generator) -> tuple[str, str]:
    """One seeded mutation of a text file and what it was."""
    lines = text.splitlines(keepends=True)
    kind = str(rng.choice(["chars", "drop", "duplicate", "number", "truncate"]))
    if kind == "chars":
        chars = list(text)
        for position in rng.integers(0, len(chars), rng.integers(1, 20)):
            chars[position] = chr(int(rng.integers(0, 128)))
        return "".join(chars), kind
    if kind in ("drop", "duplicate"):
        k = int(rng.integers(0, len(lines)))
        lines[k:k + 1] = [] if kind == "drop" else [lines[k], lines[k]]
        return "".join(lines), kind
    if kind == "number":
        matches = list(NUMBER.finditer(text))
        if not matches:
            return text, kind
        out = text
        for match in sorted(rng.choice(matches, min(len(matches), int(rng.integers(1, 8))), replace=False),
                            key=lambda m: -m.start()):
            value = str(rng.choice(["nan", "1e308", "-1e12", "inf", "x", "", "0"]))
            out = out[:match.start()] + value + out[match.end():]
        return out, kind
    return text[:int(rng.integers(0, len(text)))], kind


def main(n: int = 200, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    outcomes = collections.Counter()
    examples = collections.defaultdict(list)
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        jobs = []
        for i in range(n):
            which = int(rng.integers(4))
            if which == 0:
                text, kind = mutate_text((OPENSIM / "subject01_walk1.trc").read_text(), rng)
                path = folder / f"t{i:04d}.trc"
                path.write_text(text)
                argv = ["info", str(path)]
            elif which == 1:
                text, kind = mutate_text((OPENSIM / "subject01_walk1.trc").read_text(), rng)
                path = folder / f"w{i:04d}.trc"
                path.write_text(text)
                argv = ["kinematics", str(path), "--static", str(OPENSIM / "subject01_static.trc"), "--markers",
                        "opensim-gait2354", "--out", str(folder / f"o{i:04d}")]
            elif which == 3:
                text, kind = mutate_text((OPENSIM / "subject01_walk1.trc").read_text(), rng)
                path = folder / f"m{i:04d}.trc"
                path.write_text(text)
                argv = ["smooth", str(path), "--out", str(folder / f"o{i:04d}")]
            else:
                source = SUBJECTS[int(rng.integers(len(SUBJECTS)))]
                text, kind = mutate_text(source.read_text(errors="replace"), rng)
                path = folder / f"s{i:04d}{source.suffix}"
                path.write_text(text)
                argv = ["kinematics", str(DATA / "c3d-org/sample09/VER4C3D.c3d"), "--subject", str(path),
                        "--no-kinetics", "--out", str(folder / f"o{i:04d}")]
            jobs.append((argv, kind))
        with ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:
            for (argv, kind), (outcome, text) in zip(jobs, pool.map(lambda job: run(job[0]), jobs)):
                outcomes[(argv[0], Path(argv[1]).suffix if argv[0] == "info" else "", outcome)] += 1
                if outcome in ("crash", "hang", "traceback") and len(examples[outcome]) < 8:
                    examples[outcome].append((argv[0], kind, text[:160]))
    for key, count in sorted(outcomes.items()):
        print(*key, count)
    print_examples(examples)
    return {"outcomes": outcomes, "examples": dict(examples)}


if __name__ == "__main__":
    main(*[int(a) for a in sys.argv[1:3]])
