"""Plug-in-Gait throughput: the pycgm trial tiled to 100k frames, calibration excluded and included, against
a naive per-frame use of the same implementation (one frame per call)."""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from dataclasses import replace  # noqa: E402

import numpy as np  # noqa: E402
from _timing import seconds  # noqa: E402

from mobilebody import datasets  # noqa: E402
from mobilebody.io import read_c3d, read_subject  # noqa: E402
from mobilebody.kinematics import PigParameters, calibrate, plug_in_gait  # noqa: E402


def main(frames: int = 100_000):
    motion = read_c3d(datasets.path("pycgm-movement"), force_plates=False)
    static = read_c3d(datasets.path("pycgm-static"), force_plates=False)
    subject = PigParameters.from_subject(read_subject(datasets.path("pycgm-vsk")))
    reps = int(np.ceil(frames / motion.n_frames))
    tiled = replace(motion, markers=np.tile(motion.markers, (reps, 1, 1))[:frames])
    calibrated = calibrate(static, subject)
    plug_in_gait(motion, calibrated)                  # warm-up
    best = seconds(lambda: plug_in_gait(tiled, calibrated), repeat=3)
    with_cal = seconds(lambda: plug_in_gait(tiled, calibrate(static, subject)), repeat=3)
    n_naive = 200
    single = [replace(motion, markers=motion.markers[i:i + 1]) for i in range(n_naive)]
    naive = seconds(lambda: [plug_in_gait(t, calibrated) for t in single])
    print(f"pycgm trial tiled to {frames} frames (lower-body Plug-in-Gait, both sides, angles + bones)")
    print(f"vectorised, calibration excluded: {frames / best:12,.0f} frames/s  ({best:.3f} s)")
    print(f"vectorised, calibration included: {frames / with_cal:12,.0f} frames/s  ({with_cal:.3f} s; "
          f"static trial {static.n_frames} frames)")
    print(f"naive, one frame per call:         {n_naive / naive:12,.0f} frames/s")
    print(f"speed-up over per-frame: {(frames / best) / (n_naive / naive):.0f}x   "
          f"(target >= 200k frames/s; open-source replicas: ~18k vectorised, ~1.2k per frame)")


if __name__ == "__main__":
    main()
