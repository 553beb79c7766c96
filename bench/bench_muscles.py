"""Muscles of the scaled Gait2392 (92 muscles, 23 coordinates): lengths and moment arms of every spanned pair on
OpenSim's own poses, beside OpenSim 4.6 (timed live on a subset when ``opensim`` is installed, else the timing the
fixture script recorded on the same poses); and static optimisation with joint reactions on the "Estimating Joint
Reaction Loads" tutorial, beside OpenSim's StaticOptimization + JointReaction times from the fixture.
Targets (issue 23): geometry >= 100x OpenSim, static optimisation >= 1,000 frames/s."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from _timing import seconds

from mobilebody.io.opensim import read_external_loads, read_mot
from mobilebody.io.osim import read_force_set, read_osim
from mobilebody.model.muscles.analysis import actuator_matrix, muscle_analysis
from mobilebody.model.muscles.dynamics import coordinate_kinematics, external_loads
from mobilebody.model.muscles.optimisation import actuator_set, solve_activations
from mobilebody.model.muscles.paths import muscle_paths

DATA = Path(__file__).resolve().parents[1] / "data" / "opensim-models"
SUBJECT = DATA / "Gait2392_Simbody" / "subject01_simbody.osim"
TUTORIAL = DATA / "Estimating_Joint_Reaction_Loads"
LIVE_POSES = 20


def opensim_geometry_seconds(q: np.ndarray, spans: np.ndarray) -> float | None:
    """OpenSim's time for lengths and the spanned moment arms at poses ``q``, or None without ``opensim``."""
    try:
        import opensim as osim
    except ImportError:
        return None
    model = osim.Model(str(SUBJECT))
    state = model.initSystem()
    coordinates = model.getCoordinateSet()
    muscles = model.getMuscles()
    pairs = [(m, c) for m, c in np.argwhere(spans)]
    start = time.perf_counter()
    for pose in q:
        for c in range(coordinates.getSize()):
            coordinates.get(c).setValue(state, float(pose[c]), False)
        model.realizePosition(state)
        for m in range(muscles.getSize()):
            muscles.get(m).getLength(state)
        for m, c in pairs:
            muscles.get(int(m)).computeMomentArm(state, coordinates.get(int(c)))
    return time.perf_counter() - start


def main():
    reference = np.load(DATA / "reference" / "gait2392_paths.npz")
    model = read_osim(SUBJECT)
    paths = muscle_paths(model)
    q = np.concatenate([reference["q_walk"], reference["q_random"]])
    pairs = int(paths.spans.sum())
    ours = seconds(lambda: paths.lengths_and_moment_arms(q), repeat=5)
    print(f"geometry: {len(q)} poses x 92 muscles ({pairs} spanned pairs): MobileBody {ours * 1e3:.0f} ms "
          f"({len(q) / ours:,.0f} poses/s)")
    fixture = float(reference["opensim_seconds_walk"] + reference["opensim_seconds_random"])
    print(f"  OpenSim 4.6 (fixture script, every one of the 23 coordinates on the same poses): {fixture:.1f} s "
          f"-> {fixture / ours:,.0f}x")
    live = opensim_geometry_seconds(q[:LIVE_POSES], paths.spans)
    if live is not None:
        per_pose = live / LIVE_POSES
        print(f"  OpenSim 4.6 live, spanned pairs only, {LIVE_POSES} poses: {per_pose * 1e3:.0f} ms/pose -> "
              f"{per_pose * len(q) / ours:,.0f}x")

    dynamics = np.load(DATA / "reference" / "gait2392_dynamics.npz")
    so_model = read_osim(TUTORIAL / "subject01_simbody_adjusted_StaticOp.osim").with_actuators(
        read_force_set(TUTORIAL / "gait2392_SO_weak_Residual_Actuators.xml"))
    times = dynamics["time"]
    so_paths = muscle_paths(so_model)
    forces, _ = read_external_loads(TUTORIAL / "foot_floor_loads.xml")
    table, grf = read_mot(TUTORIAL / "subject01_walk1_Kinematics.sto"), read_mot(TUTORIAL / "subject01_walk1_grf.mot")

    def analyse():
        kinematics = coordinate_kinematics(so_model, table, times)
        loads = external_loads(grf, forces, so_paths.skeleton, times)
        return muscle_analysis(so_model, kinematics, loads, paths=so_paths)

    whole = seconds(analyse, repeat=3)
    kinematics = coordinate_kinematics(so_model, table, times)
    loads = external_loads(grf, forces, so_paths.skeleton, times)
    actuators = actuator_set(so_model)
    _, _, _, A, tau = actuator_matrix(so_model, so_paths, kinematics, actuators, loads)
    qp = seconds(lambda: solve_activations(A, tau, actuators.lower, actuators.upper), repeat=5)
    theirs = float(dynamics["so_seconds"] + dynamics["jr_seconds"])
    print(f"static optimisation + joint reactions, {len(times)} frames: MobileBody {whole * 1e3:.0f} ms "
          f"({len(times) / whole:,.0f} frames/s; the QP alone {len(times) / qp:,.0f} frames/s)")
    print(f"  OpenSim 4.6 StaticOptimization + JointReaction (fixture script): {theirs:.1f} s -> "
          f"{theirs / whole:,.0f}x")


if __name__ == "__main__":
    main()
