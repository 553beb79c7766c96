"""C3D reading and force-plate decoding: time per file, and the vectorised decoder against a per-sample loop.

Prints, for the largest bundled trials, the time of ``read_c3d`` (ezc3d parse + MobileBody's conversion), the
time of the force-plate decoding alone, and the ratio to a naive per-sample Python implementation of the same
TYPE 2 formulas (checked to give the same numbers).
"""

from __future__ import annotations

import time

import ezc3d
import numpy as np

from mobilebody import datasets
from mobilebody.io import read_c3d
from mobilebody.io.c3d import LENGTH_UNITS
from mobilebody.io.forceplates import decode_force_plates, plate_rotation


def best_of(fn, repeat=5):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return min(times), out


def naive_type2(group, analog, scale, threshold=20.0):
    """Per-sample loop over the same equations (the way a direct transcription of the C3D guide reads)."""
    corners = np.transpose(np.asarray(group["CORNERS"]["value"]), (2, 1, 0)) * scale
    origin = np.asarray(group["ORIGIN"]["value"]).T * scale
    channel = np.asarray(group["CHANNEL"]["value"])
    rotation = plate_rotation(corners)
    n, plates = analog.shape[0], corners.shape[0]
    force = np.empty((n, plates, 3))
    cop = np.full((n, plates, 3), np.nan)
    for p in range(plates):
        offset = -origin[p] if origin[p][2] > 0 else origin[p]
        centre = corners[p].mean(axis=0)
        for i in range(n):
            ch = [analog[i, c - 1] for c in channel[:6, p]]
            f = np.array(ch[:3])
            m = np.array(ch[3:]) * scale + np.cross(f, offset)
            force[i, p] = rotation[p] @ f
            if abs(f[2]) >= threshold:
                cop[i, p] = centre + rotation[p] @ np.array([-m[1] / f[2], m[0] / f[2], 0.0])
    return force, cop


def main():
    print(f"{'trial':18s} {'frames':>6s} {'analog':>7s} {'read_c3d':>9s} {'ezc3d only':>10s} {'plates':>8s} "
          f"{'naive':>8s} {'speed-up':>8s}")
    for name in ("pycgm-movement", "btk-c-walk", "btk-a-motion", "c3dorg-09-raw"):
        path = datasets.path(name)
        t_read, trial = best_of(lambda: read_c3d(path))
        t_ezc3d, raw = best_of(lambda: ezc3d.c3d(str(path)))
        group = raw["parameters"]["FORCE_PLATFORM"]
        scale = LENGTH_UNITS[raw["parameters"]["POINT"]["UNITS"]["value"][0].strip()]
        t_plates, plates = best_of(lambda: decode_force_plates(group, trial.analog, trial.analog_rate, scale, name))
        t_naive, (force, cop) = best_of(lambda: naive_type2(group, trial.analog, scale), repeat=1)
        np.testing.assert_allclose(plates.force, force, atol=1e-9)
        np.testing.assert_allclose(plates.cop, cop, atol=1e-9, equal_nan=True)
        print(f"{name:18s} {trial.n_frames:6d} {trial.analog.shape[0]:7d} {t_read * 1e3:8.1f}ms {t_ezc3d * 1e3:9.1f}ms "
              f"{t_plates * 1e3:7.2f}ms {t_naive * 1e3:7.0f}ms {t_naive / t_plates:7.0f}x")


if __name__ == "__main__":
    main()
