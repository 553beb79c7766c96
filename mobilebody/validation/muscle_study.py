"""Study: muscles (issue 23) against OpenSim 4.6 — moment arms over the walk, static-optimisation forces and joint
reactions over the tutorial's gait cycle — and the knee contact force of a C3D session (btk set A) beside the
range instrumented knee implants measure in walking.

OpenSim's numbers are the bundled fixtures of ``data/opensim-models/reference/make_muscle_reference.py``, so the
study runs without the ``opensim`` package.  Every accuracy figure stands beside a trivial baseline: for moment
arms and forces a zero output, for EMG on/off a constant guess.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import datasets
from ..io.opensim import read_external_loads, read_mot
from ..io.osim import read_force_set, read_osim
from ..model.muscles.analysis import muscle_analysis
from ..model.muscles.dynamics import coordinate_kinematics, external_loads
from ..model.muscles.paths import muscle_paths
from ..pipeline.muscles import c3d_job, contact_force_bw, run_muscles
from . import StudyResult

__all__ = ["muscle_study", "SHOWN_MUSCLES", "SHOWN_ARMS"]

#: the muscles whose static-optimisation forces the figure draws
SHOWN_MUSCLES = ("glut_med1_r", "rect_fem_r", "vas_int_r", "bifemlh_r", "med_gas_r", "soleus_r")
#: (muscle, coordinate) moment arms the figure draws over the walk
SHOWN_ARMS = (("vas_int_r", "knee_angle_r"), ("bifemlh_r", "knee_angle_r"), ("med_gas_r", "ankle_angle_r"),
              ("rect_fem_r", "hip_flexion_r"), ("glut_max2_r", "hip_flexion_r"), ("add_long_r", "hip_adduction_r"))


def _path(data: Path, name: str) -> Path:
    return data / datasets.BUNDLED[name]


def _geometry(data: Path, result: StudyResult) -> tuple:
    reference = np.load(_path(data, "gait2392-paths-reference"))
    paths = muscle_paths(read_osim(_path(data, "gait2392-subject01")))
    metrics = {}
    for poses in ("walk", "random"):
        lengths, arms = paths.lengths_and_moment_arms(reference[f"q_{poses}"])
        theirs = reference[f"moment_arms_{poses}"]
        metrics[poses] = {"poses": int(lengths.shape[0]),
                          "length_max_error_m": float(np.abs(lengths - reference[f"lengths_{poses}"]).max()),
                          "moment_arm_max_error_m": float(np.abs(arms - theirs).max()),
                          "zero_output_max_error_m": float(np.abs(theirs).max())}
    result.metrics["geometry"] = metrics
    return paths, reference


def _tutorial(data: Path, result: StudyResult):
    reference = np.load(_path(data, "gait2392-dynamics-reference"))
    model = read_osim(_path(data, "jr-model")).with_actuators(read_force_set(_path(data, "jr-force-set")))
    times = reference["time"]
    kinematics = coordinate_kinematics(model, read_mot(_path(data, "jr-kinematics")), times)
    forces, _ = read_external_loads(_path(data, "jr-loads"))
    paths = muscle_paths(model)
    loads = external_loads(read_mot(_path(data, "jr-grf")), forces, paths.skeleton, times)
    analysis = muscle_analysis(model, kinematics, loads, paths=paths)
    so = analysis.optimisation
    names = list(reference["actuator_names"])
    theirs = reference["forces"][:, [names.index(n) for n in so.actuators]]
    M = len(model.muscles)
    peak = np.abs(theirs[:, :M]).max(axis=0)
    rms = np.sqrt(np.mean((so.forces[:, :M] - theirs[:, :M]) ** 2, axis=0)) / peak
    zero = np.sqrt(np.mean(theirs[:, :M] ** 2, axis=0)) / peak
    reactions = {}
    for k, name in enumerate(reference["jr_names"]):
        j = analysis.reactions.joints.index(str(name).split("_on_")[0])
        their = reference["jr_force"][:, k]
        size = np.linalg.norm(their, axis=1).max()
        reactions[str(name)] = {"peak_N": float(size), "max_error_percent_of_peak": float(
            100 * np.linalg.norm(analysis.reactions.force[:, j] - their, axis=1).max() / size)}
    result.metrics["static_optimisation"] = {
        "frames": int(times.size), "muscles_within_5_percent": int(np.sum(rms <= 0.05)),
        "median_rms_percent_of_peak": float(100 * np.median(rms)), "worst_rms_percent_of_peak": float(100 * rms.max()),
        "worst_muscle": so.actuators[int(np.argmax(rms))],
        "zero_output_median_rms_percent_of_peak": float(100 * np.median(zero)), "joint_reactions": reactions}
    return model, analysis, reference, theirs


def muscle_study(data: Path, progress: Callable[[str], None]) -> StudyResult:
    # deferred: the report's figures load matplotlib
    from ..report.muscles import PUBLISHED_KNEE_PEAK_BW, comparison_figure

    result = StudyResult("muscles")
    progress("muscles: lengths and moment arms against OpenSim")
    paths, geometry_reference = _geometry(data, result)
    progress("muscles: static optimisation and joint reactions on OpenSim's tutorial")
    model, analysis, reference, theirs = _tutorial(data, result)
    progress("muscles: btk set A through mobilebody muscles")
    c3d = run_muscles(c3d_job(_path(data, "btk-a-motion"), _path(data, "btk-a-static")))
    contact = contact_force_bw(c3d)
    emg = c3d.emg
    result.metrics["set_a"] = {
        "span_s": [float(c3d.job.kinematics.time[0]), float(c3d.job.kinematics.time[-1])],
        "contact_peak_bw": {j: float(np.nanmax(f)) for j, f in contact.items() if j.startswith(("hip", "knee"))},
        "published_knee_peak_bw": list(PUBLISHED_KNEE_PEAK_BW),
        "emg": emg.as_json() if emg is not None else None}

    walk_time, walk_q = geometry_reference["time_walk"], geometry_reference["q_walk"]
    arms = paths.moment_arms(walk_q)
    coordinates, muscles = paths.skeleton.coordinates, paths.muscles
    result.figures["muscles_moment_arms"] = comparison_figure(
        {f"{m} / {c}": (walk_time, arms[:, muscles.index(m), coordinates.index(c)],
                        geometry_reference["moment_arms_walk"][:, muscles.index(m), coordinates.index(c)])
         for m, c in SHOWN_ARMS}, "moment arm (m)",
        "moment arms over the IK walk: MobileBody (line), OpenSim 4.6 (dots)")
    so = analysis.optimisation
    result.figures["muscles_forces"] = comparison_figure(
        {m: (so.time, so.forces[:, so.actuators.index(m)], theirs[:, so.actuators.index(m)]) for m in SHOWN_MUSCLES},
        "force (N)", "static optimisation on OpenSim's tutorial: MobileBody (line), OpenSim 4.6 (dots)")
    weight = sum(b.mass for b in model.bodies) * np.linalg.norm(model.gravity)
    knee = [str(n) for n in reference["jr_names"]].index("knee_r_on_tibia_r_in_tibia_r")
    ours_knee = np.linalg.norm(analysis.reactions.force[:, analysis.reactions.joints.index("knee_r")], axis=1)
    series = {"tutorial knee_r": (so.time, ours_knee / weight,
                                  np.linalg.norm(reference["jr_force"][:, knee], axis=1) / weight)}
    for joint in ("knee_r", "knee_l"):
        series[f"btk set A {joint}"] = (c3d.job.kinematics.time, contact[joint], None)
    result.figures["muscles_knee_contact"] = comparison_figure(
        series, "body weights", "knee contact force: MobileBody (line), OpenSim 4.6 JointReaction (dots); grey: "
        "instrumented implants' walking peaks", band=PUBLISHED_KNEE_PEAK_BW)
    sa = result.metrics["static_optimisation"]
    ga = result.metrics["geometry"]
    peaks = result.metrics["set_a"]["contact_peak_bw"]
    knee = sa["joint_reactions"]["knee_r_on_tibia_r_in_tibia_r"]["max_error_percent_of_peak"]
    result.headline = [
        f"muscles vs OpenSim 4.6: moment arms {max(g['moment_arm_max_error_m'] for g in ga.values()):.0e} m "
        f"(zero {ga['random']['zero_output_max_error_m']:.2f}); SO {sa['muscles_within_5_percent']}/92 <= 5 % "
        f"(median {sa['median_rms_percent_of_peak']:.2f} %, zero {sa['zero_output_median_rms_percent_of_peak']:.0f} %)",
        f"knee reaction {knee:.2f} % of peak; set A knees {peaks['knee_r']:.2f}/{peaks['knee_l']:.2f} BW "
        f"(implants {PUBLISHED_KNEE_PEAK_BW[0]:g}-{PUBLISHED_KNEE_PEAK_BW[1]:g})"]
    return result
