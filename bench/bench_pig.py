"""Plug-in-Gait throughput: the pycgm trial tiled to 100k frames, calibration excluded and included, against
a naive per-frame use of the same implementation (one frame per call).

The machine is shared: every figure is the median of ``repeat`` runs, with the spread (min–max) beside it.
Targets (issue 30): at least 1,000,000 frames/s on 100k frames, calibration excluded, and at most 0.3 ms per
one-frame call."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402
from dataclasses import replace  # noqa: E402

import numpy as np  # noqa: E402

from mobilebody import datasets  # noqa: E402
from mobilebody.io import read_c3d, read_subject  # noqa: E402
from mobilebody.kinematics import PigParameters, calibrate, plug_in_gait  # noqa: E402


def times(fn, repeat: int) -> np.ndarray:
    """Wall-clock seconds of each of ``repeat`` calls of ``fn``."""
    out = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return np.array(out)


def spread(seconds: np.ndarray, scale: float = 1.0, unit: str = "s") -> str:
    return (f"median {np.median(seconds) * scale:.3f} {unit}, min {seconds.min() * scale:.3f}, "
            f"max {seconds.max() * scale:.3f}, {seconds.size} runs")


def main(frames: int = 100_000, repeat: int = 7):
    motion = read_c3d(datasets.path("pycgm-movement"), force_plates=False)
    static = read_c3d(datasets.path("pycgm-static"), force_plates=False)
    subject = PigParameters.from_subject(read_subject(datasets.path("pycgm-vsk")))
    reps = int(np.ceil(frames / motion.n_frames))
    tiled = replace(motion, markers=np.tile(motion.markers, (reps, 1, 1))[:frames])
    calibrated = calibrate(static, subject)
    plug_in_gait(motion, calibrated)                  # warm-up
    plug_in_gait(tiled, calibrated)
    excluded = times(lambda: plug_in_gait(tiled, calibrated), repeat)
    included = times(lambda: plug_in_gait(tiled, calibrate(static, subject)), repeat)
    n_naive = 200
    single = [replace(motion, markers=motion.markers[i:i + 1]) for i in range(n_naive)]
    per_call = times(lambda: [plug_in_gait(t, calibrated) for t in single], repeat) / n_naive
    print(f"pycgm trial tiled to {frames} frames (lower-body Plug-in-Gait, both sides, angles + bones)")
    print(f"vectorised, calibration excluded: {frames / np.median(excluded):12,.0f} frames/s  ({spread(excluded)})")
    print(f"vectorised, calibration included: {frames / np.median(included):12,.0f} frames/s  ({spread(included)}; "
          f"static trial {static.n_frames} frames)")
    print(f"naive, one frame per call:         {1 / np.median(per_call):12,.0f} frames/s  "
          f"({spread(per_call, 1e3, 'ms')} per call)")
    print(f"speed-up over per-frame: {np.median(per_call) * frames / np.median(excluded):.0f}x   "
          f"(targets: >= 1,000,000 frames/s and <= 0.3 ms per one-frame call; open-source replicas: ~18k "
          f"vectorised, ~1.2k per frame)")


if __name__ == "__main__":
    main()
