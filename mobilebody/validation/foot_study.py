"""Study: the two-segment elastic foot identified on measured stances (paper §3.2, Fig. 9) — measured and
simulated hind-foot angle about the transversal axis, identified parameters with standard deviations."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..kinematics import plug_in_gait
from ..model.foot import MEASURED_DESIGN, identify_stance, stance_data
from ..model.inverse_dynamics import leg_inverse_dynamics
from ..model.simulate import neutral_foot_rotation, simulate_walk, simulation_window
from ..report.simulation import simulation_figure
from . import StudyResult
from .pig_study import CASES, load_case


def foot_study(data: Path, progress: Callable[[str], None]):
    from matplotlib.figure import Figure

    # deferred: report.summary loads matplotlib
    from ..report.summary import table_figure

    result = StudyResult("foot contact")
    label = CASES[1][0]                                                     # btk set A
    motion, static, p = load_case(data, CASES[1], force_plates=True)
    pig, static_pig = plug_in_gait(motion, p), plug_in_gait(static, p, static=True)
    kinetics = leg_inverse_dynamics(motion, pig, p.body_mass)
    fig = Figure(figsize=(8.27, 9))
    rows, feet = [], {}
    for k, side in enumerate("LR"):
        progress(f"foot {side}")
        stance = stance_data(motion, pig, kinetics, static, static_pig, side)
        fit = identify_stance(stance, p.body_mass)
        feet[side] = fit.foot
        time = motion.time[stance.frames]
        ax = fig.add_subplot(2, 1, k + 1)
        ax.plot(time, np.degrees(stance.hind_angle), "k", lw=2, alpha=0.5, label="measured (heel → ankle line)")
        ax.plot(time, np.degrees(fit.pose[:, 1]), "tab:blue", lw=1, ls="--", label="simulated (static equilibrium)")
        ax.set_ylabel(f"{side} hind-foot angle, toe down + (°)", fontsize=8)
        ax.set_title(f"{label}, {side} stance: RMS {np.degrees(fit.angle_rms):.2f}°, ankle height RMS "
                     f"{fit.height_rms * 1000:.1f} mm", fontsize=9)
        ax.legend(fontsize=7)
        result.metrics[side] = {"hind_angle_rms_deg": float(np.degrees(fit.angle_rms)),
                                "ankle_height_rms_mm": float(fit.height_rms * 1000), "instants": int(len(time)),
                                "evaluations": fit.evaluations,
                                "parameters": dict(zip(MEASURED_DESIGN, fit.foot.design(MEASURED_DESIGN).tolist())),
                                "std": dict(zip(MEASURED_DESIGN, fit.std.tolist()))}
        for name, value, sd in zip(MEASURED_DESIGN, fit.foot.design(MEASURED_DESIGN), fit.std):
            unit, scale = ("N·m/rad", 1.0) if name == "joint_stiffness" else ("mm", 1000.0)
            rows.append([side, name, f"{value * scale:.1f}", f"{sd * scale:.1f}", unit])
    ax.set_xlabel("time (s)")
    result.figures["foot_hind_angle"] = fig
    result.figures["foot_parameters"] = table_figure(
        "Elastic foot identified by eq. 25 (btk set A)", ["side", "parameter", "value", "std", "unit"], rows,
        ["Design vector: fore-foot joint stiffness, forward offsets of the circles and the joint, joint and circle "
         "heights; std from the Gauss–Newton covariance at the optimum. Paper's tolerance: 5° RMS."],
        widths=[0.08, 0.3, 0.2, 0.2, 0.15])
    progress("forward simulation")

    plates = motion.force_plates_at_marker_rate()
    start, stop, _ = simulation_window(motion, plates)
    simulation = simulate_walk(motion, pig, p.body_mass, feet, start=start, stop=stop, plates=plates,
                               foot_rotation={s: neutral_foot_rotation(static, static_pig, s) for s in "LR"})
    result.metrics["simulation"] = {k: v for k, v in simulation.metrics.items()}
    result.figures["foot_simulation"] = simulation_figure(
        simulation, p.body_mass, f"{label}: forward simulation of a gait cycle, identified feet")
    worst = max(result.metrics[s]["hind_angle_rms_deg"] for s in "LR")
    result.metrics["worst_hind_angle_rms_deg"] = worst
    sim = result.metrics["simulation"]
    result.headline = [f"Elastic foot (btk A): hind-foot angle RMS L {result.metrics['L']['hind_angle_rms_deg']:.2f}°"
                       f", R {result.metrics['R']['hind_angle_rms_deg']:.2f}° (paper: within 5°)",
                       f"forward simulation of a gait cycle: vertical GRF RMS L {sim['L']['vertical_grf_rms_bw']:.2f}, "
                       f"R {sim['R']['vertical_grf_rms_bw']:.2f} BW; real-time factor {sim['real_time_factor']:.2f}"]
    return result
