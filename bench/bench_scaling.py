"""Scaling table (issue 30): time and peak memory of each stage at 1k, 10k and 100k frames, and the time and memory
exponents between 10k and 100k (target <= 1.1: linear in the trial's length).

Each stage and length runs in a fresh interpreter (one core): the time is the best of two calls, beside the
first call's (what a command-line run sees: its memory is touched for the first time, which costs more on some
machines than the arithmetic), the memory the peak of the arrays the call allocates beyond its input
(``tracemalloc``, which NumPy reports to), beside the input's own size.  Inputs are tiled from a real or
synthetic walk (the seams do not matter for the cost).

``python bench/bench_scaling.py [stage ...]`` (about 2 minutes).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

from mobilebody.threads import worker_threads

HERE = Path(__file__).resolve().parent
SIZES = (1_000, 10_000, 100_000)


def _tiled_markers(walk, frames: int):
    """A walk's markers repeated to ``frames`` frames, each copy moved on by the walk's own travel."""
    import numpy as np

    reps = int(np.ceil(frames / walk.n_frames))
    travel = np.nanmean(walk.markers[-1] - walk.markers[0], axis=0)
    travel[2] = 0.0
    copies = [walk.markers + k * travel for k in range(reps)]
    return np.concatenate(copies)[:frames]


def _smooth(frames):
    sys.path.insert(0, str(HERE))
    from bench_smoothing import trial

    from mobilebody.preprocess import smooth

    x, rate = trial(T=frames)
    return x.nbytes, lambda: smooth(x, rate)


def _butterworth(frames):
    sys.path.insert(0, str(HERE))
    from bench_smoothing import trial

    from mobilebody.preprocess import butterworth_smooth

    x, rate = trial(T=frames)
    return x.nbytes, lambda: butterworth_smooth(x, rate)


def _pig_inputs(frames):
    from mobilebody import datasets
    from mobilebody.io import read_c3d, read_subject
    from mobilebody.kinematics import PigParameters, calibrate

    motion = read_c3d(datasets.path("pycgm-movement"), force_plates=False)
    static = read_c3d(datasets.path("pycgm-static"), force_plates=False)
    subject = PigParameters.from_subject(read_subject(datasets.path("pycgm-vsk")))
    return replace(motion, markers=_tiled_markers(motion, frames)), calibrate(static, subject)


def _plug_in_gait(frames):
    from mobilebody.kinematics import plug_in_gait

    trial, calibrated = _pig_inputs(frames)
    return trial.markers.nbytes, lambda: plug_in_gait(trial, calibrated)


def _footup(frames):
    from mobilebody.kinematics import PigParameters, calibrate
    from mobilebody.kinematics.footup import footup
    from mobilebody.synthetic import generate

    session = generate(0, strides=10)
    walk = replace(session.walk, markers=_tiled_markers(session.walk, frames))
    p = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    return walk.markers.nbytes, lambda: footup(walk, p, static=session.static)


def _inverse_dynamics(frames):
    import numpy as np

    from mobilebody.model.kinetostatics import Wrench
    from mobilebody.model.lowerbody import (
        kinetostatic_inverse_dynamics,
        standard_lower_body,
    )

    body = standard_lower_body(75.0, 1.75)
    rng = np.random.default_rng(0)
    q, qd, qdd = rng.uniform(-0.6, 0.6, (frames, 24)), rng.normal(size=(frames, 24)), rng.normal(size=(frames, 24))
    loads = {i: Wrench(rng.normal(scale=300, size=(frames, 3)), rng.normal(scale=30, size=(frames, 3)))
             for i in (0, 1)}
    size = q.nbytes * 3 + sum(w.f.nbytes + w.tau.nbytes for w in loads.values())
    return size, lambda: kinetostatic_inverse_dynamics(body, q, qd, qdd, loads)


def _kinematics(frames, marker_filter: str = "kalman"):
    """The pycgm walk tiled: its markers' occlusions at the trial's ends recur at every copy's."""
    from mobilebody import datasets
    from mobilebody.pipeline.run import KinematicsOptions, run_kinematics
    from mobilebody.pipeline.session import load_session

    session = load_session(datasets.path("pycgm-movement"), datasets.path("pycgm-static"),
                           datasets.path("pycgm-vsk"))
    motion = replace(session.motion, markers=_tiled_markers(session.motion, frames), force_plates=None, events=())
    session = replace(session, motion=motion)
    return motion.markers.nbytes, lambda: run_kinematics(session, KinematicsOptions(filter=marker_filter))


def _kinematics_butterworth(frames):
    return _kinematics(frames, "butterworth")


STAGES = {"smooth (60 markers)": _smooth, "butterworth_smooth (60 markers)": _butterworth,
          "plug_in_gait": _plug_in_gait, "footup (MobileBody fit)": _footup,
          "24-DOF inverse dynamics": _inverse_dynamics,
          "kinematics pipeline (Kalman filter + Plug-in-Gait)": _kinematics,
          "kinematics pipeline (Butterworth + Plug-in-Gait)": _kinematics_butterworth}


def measure(stage: str, frames: int) -> dict:
    """Run in the child: input size, the first call's time and the best of two, traced peak of one more."""
    size, call = STAGES[stage](frames)
    times = []
    for _ in range(2):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    best = min(times)
    tracemalloc.start()
    call()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return {"input": size, "seconds": best, "first": times[0], "peak": peak}


def _child(stage: str, frames: int) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    run = subprocess.run([sys.executable, __file__, "--child", stage, str(frames)], capture_output=True, text=True,
                         env=env)
    if run.returncode != 0:
        return {"error": run.stderr.strip().splitlines()[-1] if run.stderr.strip() else f"exit {run.returncode}"}
    return json.loads(run.stdout.strip().splitlines()[-1])


def main(stages) -> None:
    print(f"threads for the compiled filters: {worker_threads()} (MOBILEBODY_THREADS)")
    print(f"{'stage':50s} {'frames':>8s} {'time s':>8s} {'first s':>8s} {'frames/s':>11s} {'input MB':>9s} "
          f"{'peak MB':>8s} {'peak/input':>10s}")
    for stage in stages:
        rows = {}
        for frames in SIZES:
            row = rows[frames] = _child(stage, frames)
            if "error" in row:
                print(f"{stage:50s} {frames:8d} failed: {row['error']}")
                continue
            print(f"{stage:50s} {frames:8d} {row['seconds']:8.3f} {row['first']:8.3f} {frames / row['seconds']:11,.0f} "
                  f"{row['input'] / 1e6:9.1f} {row['peak'] / 1e6:8.1f} {row['peak'] / row['input']:10.1f}",
                  flush=True)
        a, b = rows[SIZES[1]], rows[SIZES[2]]
        if "error" not in a and "error" not in b:
            span = math.log10(SIZES[2] / SIZES[1])
            print(f"{'':50s} exponents 10k -> 100k: time {math.log10(b['seconds'] / a['seconds']) / span:.2f}, "
                  f"memory {math.log10(b['peak'] / a['peak']) / span:.2f} (target <= 1.1)")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        print(json.dumps(measure(sys.argv[2], int(sys.argv[3]))))
    else:
        chosen = [s for s in STAGES if not sys.argv[1:] or any(a in s for a in sys.argv[1:])]
        main(chosen)
