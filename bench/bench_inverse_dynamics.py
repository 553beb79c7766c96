"""Inverse dynamics of the 24-DOF lower body, 10k frames: the vectorised kinetostatic path beside Exudyn's
KinematicTree (mass matrix and right-hand side evaluated per frame), and the Plug-in-Gait-style Newton–Euler
pass on a real trial (target >= 200k frames/s for the kinetostatic path, issue 30)."""

from __future__ import annotations

import time

from _timing import seconds

import numpy as np

from mobilebody.model.kinetostatics import Wrench
from mobilebody.model.lowerbody import ExudynLowerBody, kinetostatic_inverse_dynamics, standard_lower_body

FRAMES = 10_000
EXUDYN_FRAMES = 500      # Exudyn is timed on a subset and scaled: a per-frame loop through its Python API


def main():
    body = standard_lower_body(75.0, 1.75)
    rng = np.random.default_rng(0)
    q, qd, qdd = rng.uniform(-0.6, 0.6, (FRAMES, 24)), rng.normal(size=(FRAMES, 24)), rng.normal(size=(FRAMES, 24))
    q[:, 2] += 1.0
    loads = {i: Wrench(rng.normal(scale=300, size=(FRAMES, 3)), rng.normal(scale=30, size=(FRAMES, 3))) for i in (0, 1)}
    kinetostatic_inverse_dynamics(body, q[:10], qd[:10], qdd[:10])
    ours = seconds(lambda: kinetostatic_inverse_dynamics(body, q, qd, qdd, loads), repeat=3)
    model = ExudynLowerBody(body)
    sub = slice(0, EXUDYN_FRAMES)
    sub_loads = {i: Wrench(w.f[sub], w.tau[sub]) for i, w in loads.items()}
    start = time.perf_counter()
    theirs = model.inverse_dynamics(q[sub], qd[sub], qdd[sub], sub_loads)
    exudyn_time = (time.perf_counter() - start) * FRAMES / EXUDYN_FRAMES
    Q = kinetostatic_inverse_dynamics(body, q[sub], qd[sub], qdd[sub], sub_loads)
    difference = np.abs(Q - theirs).max() / np.abs(theirs).max()
    print(f"24-DOF inverse dynamics, {FRAMES} frames: kinetostatic {ours:.3f} s ({FRAMES / ours:,.0f} frames/s, "
          f"target >= 200,000), Exudyn KinematicTree {exudyn_time:.2f} s ({FRAMES / exudyn_time:,.0f} frames/s, "
          f"timed on {EXUDYN_FRAMES}); ratio {exudyn_time / ours:.0f}x; max relative difference {difference:.1e}")
    _real_trial()


def _real_trial():
    from pathlib import Path

    from mobilebody.io import read_c3d
    from mobilebody.kinematics import PigParameters, calibrate, plug_in_gait
    from mobilebody.model.inverse_dynamics import leg_inverse_dynamics

    data = Path(__file__).resolve().parent.parent / "data" / "btkdata"
    motion = read_c3d(data / "PiG_Motion3_FF.c3d")
    parameters = calibrate(read_c3d(data / "PiG_Calibration3_FF.c3d"), PigParameters.from_subject(motion.subject))
    pig = plug_in_gait(motion, parameters)
    plates = motion.force_plates_at_marker_rate()
    elapsed = seconds(lambda: leg_inverse_dynamics(motion, pig, parameters.body_mass, plates), repeat=5)
    print(f"Plug-in-Gait kinetics (both legs, plate assignment included) on {motion.n_frames} frames: "
          f"{elapsed * 1000:.1f} ms ({motion.n_frames / elapsed:,.0f} frames/s)")


if __name__ == "__main__":
    main()
