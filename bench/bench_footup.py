"""Fitting the MobileBody foot-up model (hip-centre fusion, closure twist, knee coupling split frame by frame) to
10 s and 60 s synthetic walks at 100 Hz and to the bundled btk set A walk, in frames per second (issue 21's floor:
10,000; issue 30's target: 20,000), beside Plug-in-Gait.  One thread; the median of 9 calls after a warm-up, with
the slowest and fastest call's rate (other jobs share the machine)."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


import numpy as np  # noqa: E402
from _timing import timings  # noqa: E402

from mobilebody.kinematics import PigParameters, calibrate, plug_in_gait  # noqa: E402
from mobilebody.kinematics.footup import footup  # noqa: E402
from mobilebody.synthetic import generate  # noqa: E402
from mobilebody.validation.studies import bundled_cases  # noqa: E402


def seconds(fn, repeat: int = 9) -> np.ndarray:
    """Wall-clock times (s) of ``repeat`` calls of ``fn`` after one warm-up call."""
    return np.array(timings(fn, repeat))


def walks():
    """(name, walk, parameters, static) of the benchmark's trials."""
    for strides in (10, 55):
        session = generate(0, strides=strides)
        p = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
        yield f"synthetic seed 0, {strides} strides", session.walk, p, session.static
    case = next(case for case in bundled_cases() if case.name == "btk set A")
    yield "btk set A", case.motion, case.parameters, case.static


def main():
    for name, walk, p, static in walks():
        fit = seconds(lambda: footup(walk, p, static=static))
        pig = seconds(lambda: plug_in_gait(walk, p))
        frames = walk.n_frames
        print(f"{name}: {frames} frames ({walk.duration:.1f} s at {walk.rate:g} Hz): MobileBody fit "
              f"{1000 * np.median(fit):.1f} ms = {frames / np.median(fit):,.0f} frames/s "
              f"({frames / fit.max():,.0f}-{frames / fit.min():,.0f}; target 20,000), Plug-in-Gait "
              f"{1000 * np.median(pig):.1f} ms = {frames / np.median(pig):,.0f} frames/s; MobileBody costs "
              f"{np.median(fit) / np.median(pig):.0f}x Plug-in-Gait")


if __name__ == "__main__":
    main()
