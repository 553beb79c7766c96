"""The bundled normative dataset: the synthetic lab's healthy adults, their true joint angles over gait cycles.

``python -m mobilebody.synthetic.normative [OUT.json]`` regenerates ``mobilebody/io/normative/synthetic-adults.json``
(a test checks that the bundled file is this function's output).  Each subject's mean curve per side is one
sample; the dataset is the mean and SD over the 2 × 20 samples of seeds 1000–1019, seeds no test or study uses.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..io.normative import (
    BUNDLED_NORMATIVE,
    NORMATIVE_ANGLES,
    Normative,
    write_normative,
)
from ..preprocess.gait import cycles, gait_events, normalise
from .lab import generate

__all__ = ["NORMATIVE_SEEDS", "synthetic_normative"]

NORMATIVE_SEEDS = tuple(range(1000, 1020))
_SOURCE = ("MobileBody synthetic gait lab (mobilebody.synthetic.lab), true Vicon-convention joint angles of seeds "
           "1000-1019, 6 strides each; mean and SD over the 40 subject-side mean curves. Not a clinical population: "
           "use your lab's own normative data for patients.")


def synthetic_normative(seeds=NORMATIVE_SEEDS) -> Normative:
    """Mean and SD curves (101 points) of the synthetic subjects' true angles, sides pooled."""
    samples = {angle: [] for angle in NORMATIVE_ANGLES}
    for seed in seeds:          # a few subjects, each vectorised over its frames
        session = generate(seed, strides=6)
        events = gait_events(session.walk)
        for side in "LR":
            spans = cycles(events, side)
            for angle in NORMATIVE_ANGLES:
                curves = normalise(session.truth[f"angle_{side}{angle}"], spans)
                samples[angle].append(curves.mean(axis=0))
    mean = {a: np.mean(v, axis=0) for a, v in samples.items()}
    sd = {a: np.std(v, axis=0, ddof=1) for a, v in samples.items()}
    return Normative("MobileBody synthetic adults", _SOURCE, "BSD-3-Clause (MobileBody's own)", mean, sd)


if __name__ == "__main__":  # pragma: no cover
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else BUNDLED_NORMATIVE
    print(f"wrote {write_normative(out, synthetic_normative())}")
