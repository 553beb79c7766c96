"""Study: inverse dynamics — Plug-in-Gait kinetics against Vicon Nexus's stored moments and powers, the 24-DOF
model's eq. 24 torques against the segment-wise Newton–Euler pass, and joint moments against synthetic truth."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..constants import CONTACT_THRESHOLD
from ..kinematics import PigParameters, calibrate, plug_in_gait
from ..model.inverse_dynamics import leg_inverse_dynamics, model_inverse_dynamics
from ..report.kinetics import kinetics_figure
from ..synthetic import generate
from . import StudyResult
from .pig_study import CASES, load_case

JOINTS = ("Hip", "Knee", "Ankle")
PROXIMAL = {"Hip": "pelvis", "Knee": "femur", "Ankle": "tibia"}
DISTAL = {"Hip": "femur", "Knee": "tibia", "Ankle": "foot"}


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x ** 2))) if x.size else float("nan")


def inverse_dynamics_study(data: Path, progress: Callable[[str], None], seeds=(0, 1, 2)):
    # deferred: report.summary loads matplotlib
    from ..report.summary import table_figure

    result = StudyResult("inverse dynamics")
    rows, curves = [], None
    for case in CASES[1:]:                                                  # the trials with plates
        label = case[0]
        progress(f"kinetics {case[1]}")
        motion, static, p = load_case(data, case, force_plates=True)
        pig = plug_in_gait(motion, p)
        kinetics = leg_inverse_dynamics(motion, pig, p.body_mass)
        model = model_inverse_dynamics(motion, pig, p.body_mass)
        ours = kinetics.vicon_outputs()
        metrics = {}
        for side in "LR":
            stance = kinetics.grf[side][:, 2] > CONTACT_THRESHOLD
            for joint in JOINTS:
                reference = motion.outputs[f"{side}{joint}Moment"] / 1000.0          # N·mm/kg → N·m/kg
                mine = ours[f"{side}{joint}Moment"]
                both = stance & np.isfinite(reference).all(axis=1) & np.isfinite(mine).all(axis=1)
                moment = [_rms(mine[both, k] - reference[both, k]) for k in range(3)]
                power_ref = motion.outputs[f"{side}{joint}Power"][:, 2]
                power = _rms((ours[f"{side}{joint}Power"][:, 2] - power_ref)[both & np.isfinite(power_ref)])
                parent = "pelvis" if joint == "Hip" else f"{side} {PROXIMAL[joint]}"
                newton_euler = np.einsum("ti,ti->t", kinetics.moments[side + joint], pig.frames[parent][:, :, 1])
                torque = model[f"{side}_{joint.lower()}_ry"]
                consistency = _rms((torque - newton_euler)[stance & np.isfinite(torque)]) / p.body_mass
                metrics[side + joint] = {"stance_frames": int(both.sum()), "moment_rms_Nm_per_kg": moment,
                                         "power_rms_W_per_kg": power, "model_vs_newton_euler_Nm_per_kg": consistency}
                rows.append([label, side + " " + joint.lower(), f"{both.sum()}"] + [f"{x:.3f}" for x in moment]
                            + [f"{power:.3f}", f"{consistency:.3f}"])
        metrics["assignment"] = kinetics.assignment
        result.metrics[label] = metrics
        if curves is None:
            curves = (label, motion, kinetics, ours)
    worst = max(m[s + j]["moment_rms_Nm_per_kg"][0] for m in result.metrics.values() for s in "LR" for j in JOINTS)
    result.metrics["worst_sagittal_moment_rms_Nm_per_kg"] = worst
    result.figures["kinetics_vs_vicon_table"] = table_figure(
        "Inverse dynamics: MobileBody vs Vicon Nexus over stance (RMS difference)",
        ["trial", "joint", "frames", "sagittal N·m/kg", "frontal N·m/kg", "transverse N·m/kg", "power W/kg",
         "24-DOF vs N–E N·m/kg"], rows,
        ["Moments: internal, proximal on distal segment, in the distal segment's axes, per kg (Nexus's X/Y/Z order "
         "and left-side mirroring: mobilebody.model.inverse_dynamics.VICON_COMPONENTS). Dempster masses as PiG.",
         "Issue 7 target: sagittal <= 0.1 N·m/kg. Last column: eq. 24 flexion torque of the identified 24-DOF "
         "model minus the Newton–Euler moment about the same axis."],
        widths=[0.22, 0.09, 0.07, 0.11, 0.11, 0.12, 0.1, 0.14])
    label, motion, kinetics, ours = curves
    fig = kinetics_figure(motion.time, ours, motion.outputs, f"Kinetics, {label}")
    result.figures["kinetics_curves"] = fig
    synthetic_rows = _synthetic_truth(seeds, progress, result)
    result.figures["kinetics_synthetic_table"] = table_figure(
        f"Inverse dynamics against synthetic truth over stance (seeds {', '.join(map(str, seeds))}; N·m/kg)",
        ["kinematics", "joint", "legs", "sagittal RMS mean", "sagittal RMS max", "frontal RMS mean",
         "peak |truth|"],
        synthetic_rows,
        ["Truth: Newton–Euler on the true bones with the synthetic subject's own masses. 'true bones': our "
         "inverse dynamics fed the true poses (what remains is the foot mass model); 'PiG': fed Plug-in-Gait's "
         "bones from the markers, without and with soft-tissue artefact (joint-centre regression error)."],
        widths=[0.2, 0.1, 0.08, 0.16, 0.16, 0.16, 0.14])
    result.headline = [f"Inverse dynamics vs Nexus (btk A, B): worst sagittal stance RMS {worst:.3f} N·m/kg "
                       f"(target 0.1); synthetic sagittal RMS (with artefact) up to "
                       f"{result.metrics['synthetic_worst_sagittal_Nm_per_kg']:.3f} N·m/kg"]
    return result


def _synthetic_truth(seeds, progress, result) -> list[list[str]]:
    from types import SimpleNamespace

    rows, worst, collected = [], 0.0, {}
    for seed in seeds:
        for sta in (None, 0.0, 1.0):             # None: the true bones drive the inverse dynamics
            progress(f"kinetics synthetic {seed}")
            session = generate(seed, sta_scale=sta or 0.0, strides=3)
            truth = session.truth
            if sta is None:
                frames = {"pelvis": truth["R_pelvis"]}
                frames.update({f"{s} {b}": truth[f"R_{b}_{s}"] for s in "LR" for b in ("femur", "tibia", "foot")})
                bones = SimpleNamespace(frames=frames, joint_centres={s + j: truth[s + j] for s in "LR"
                                                                      for j in ("HJC", "KJC", "AJC")})
            else:
                calibrated = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
                bones = plug_in_gait(session.walk, calibrated)
            mass = session.walk.subject["Bodymass"]
            kinetics = leg_inverse_dynamics(session.walk, bones, mass)
            kind = {None: "true bones", 0.0: "PiG, no artefact", 1.0: "PiG, artefact"}[sta]
            for side in "LR":
                stance = kinetics.grf[side][:, 2] > CONTACT_THRESHOLD
                for joint in JOINTS:
                    error = kinetics.moments[side + joint] - truth[side + joint + "Moment"]
                    R = bones.frames[f"{side} {DISTAL[joint]}"]
                    local = np.einsum("tji,tj->ti", R, error)[stance] / mass
                    true_local = np.einsum("tji,tj->ti", R, truth[side + joint + "Moment"])[stance] / mass
                    sagittal, frontal = _rms(local[:, 1]), _rms(local[:, 0 if joint != "Ankle" else 2])
                    worst = max(worst, sagittal) if sta else worst
                    result.metrics[f"synthetic {seed} {kind} {side}{joint}"] = {
                        "sagittal_rms_Nm_per_kg": sagittal, "frontal_rms_Nm_per_kg": frontal}
                    collected.setdefault((kind, joint), []).append(
                        (sagittal, frontal, np.abs(true_local[:, 1]).max()))
    for (kind, joint), values in collected.items():
        values = np.array(values)
        rows.append([kind, joint.lower(), f"{len(values)}", f"{values[:, 0].mean():.3f}", f"{values[:, 0].max():.3f}",
                     f"{values[:, 1].mean():.3f}", f"{values[:, 2].mean():.2f}"])
    result.metrics["synthetic_worst_sagittal_Nm_per_kg"] = worst
    return rows
