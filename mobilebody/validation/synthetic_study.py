"""Study: Plug-in-Gait against the known truth of seeded synthetic subjects (soft-tissue artefact scale 1)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..kinematics import PigParameters, calibrate, plug_in_gait
from ..kinematics.footup import footup
from ..kinematics.frames import rotation_angle
from ..synthetic import generate
from . import StudyResult

SEEDS = tuple(range(10))


def pig_vs_truth(data: Path, progress: Callable[[str], None]):
    from matplotlib.figure import Figure

    # deferred: report.summary loads matplotlib
    from ..report.summary import table_figure

    result = StudyResult("synthetic: Plug-in-Gait vs truth")
    rows, knee, knee_fu, tibia, hip = [], [], [], [], []
    example = None

    def orientation_error(Ra, Rb):
        return np.degrees(rotation_angle(Ra, Rb))

    for seed in SEEDS:
        progress(f"synthetic subject {seed}")
        session = generate(seed, strides=6)
        calibrated = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
        out = plug_in_gait(session.walk, calibrated)
        fu = footup(session.walk, calibrated, static=session.static)
        for side in "LR":
            truth_knee = session.truth[f"angle_{side}KneeAngles"]
            knee_fu.append(np.degrees(np.sqrt(np.mean((fu.angles[side + "KneeAngles"] - truth_knee) ** 2, axis=0))))
            R_true = session.truth[f"R_tibia_{side}"]
            tibia.append([np.sqrt(np.mean(orientation_error(r.frames[f"{side} tibia"], R_true) ** 2)) for r in (out, fu)])
            hip.append([1000 * np.mean(np.linalg.norm(r.joint_centres[side + "HJC"] - session.truth[side + "HJC"],
                                                      axis=1)) for r in (out, fu)])
        metrics = {}
        for joint in ("Pelvis", "Hip", "Knee", "Ankle"):
            errors = [np.degrees(out.angles[f"{s}{joint}Angles"] - session.truth[f"angle_{s}{joint}Angles"])
                      for s in "LR"]
            metrics[joint] = np.sqrt(np.mean(np.concatenate(errors) ** 2, axis=0))
        knee.append(metrics["Knee"])
        result.metrics[f"seed {seed}"] = {j: [round(float(x), 3) for x in v] for j, v in metrics.items()}
        rows.append([str(seed)] + [" / ".join(f"{x:.1f}" for x in metrics[j]) for j in ("Pelvis", "Hip", "Knee",
                                                                                       "Ankle")])
        if example is None:
            example = (session, out)
    mean = np.mean(knee, axis=0)
    mean_fu = np.mean(knee_fu, axis=0)
    tibia_mean, hip_mean = np.mean(tibia, axis=0), np.mean(hip, axis=0)
    result.metrics["mean_knee_rms_deg"] = [round(float(x), 3) for x in mean]
    result.metrics["mobilebody_mean_knee_rms_deg"] = [round(float(x), 3) for x in mean_fu]
    result.metrics["tibia_orientation_rms_deg"] = {"pig": round(float(tibia_mean[0]), 3),
                                                   "mobilebody": round(float(tibia_mean[1]), 3)}
    result.metrics["hip_centre_error_mm"] = {"davis": round(float(hip_mean[0]), 2), "ctt": round(float(hip_mean[1]), 2)}
    result.figures["synthetic_models_table"] = table_figure(
        "Synthetic subjects: Plug-in-Gait vs MobileBody against the truth (means over 20 legs)",
        ["quantity", "Plug-in-Gait", "MobileBody", "change"],
        [[f"knee {c} RMS (deg)", f"{a:.2f}", f"{b:.2f}", f"{100 * (b / a - 1):+.0f} %"]
         for c, a, b in zip(("flexion", "ab/adduction", "rotation"), mean, mean_fu)]
        + [["tibia orientation RMS (deg)", f"{tibia_mean[0]:.2f}", f"{tibia_mean[1]:.2f}",
            f"{100 * (tibia_mean[1] / tibia_mean[0] - 1):+.0f} %"],
           ["hip centre error (mm; Davis vs CTT)", f"{hip_mean[0]:.1f}", f"{hip_mean[1]:.1f}",
            f"{100 * (hip_mean[1] / hip_mean[0] - 1):+.0f} %"]],
        ["MobileBody: knee/ankle axis from foot and tibia markers, revolute knee, centre transformation technique "
         "(Davis prior), hip-closure fit of the model parameters."], widths=[0.4, 0.18, 0.18, 0.14])
    result.figures["synthetic_pig_table"] = table_figure(
        "Synthetic subjects: Plug-in-Gait error against the bone truth (RMS, deg; flexion / ab-adduction / rotation)",
        ["seed", "pelvis", "hip", "knee", "ankle"], rows,
        [f"Mean knee RMS error over {len(SEEDS)} subjects: " + " / ".join(f"{x:.2f}" for x in mean) +
         " deg (published: flexion 2-4, ab/adduction 2-5, rotation 3-8).",
         "STA scale 1, 0.5 mm noise, landmark misplacement, true hip centres 10-25 mm from Davis, oblique ankle."],
        widths=[0.08, 0.22, 0.22, 0.22, 0.22])
    session, out = example
    fig = Figure(figsize=(8.27, 9))
    for k, component in enumerate(("flexion", "adduction", "internal rotation")):
        ax = fig.add_subplot(3, 1, k + 1)
        ax.plot(session.walk.time, np.degrees(session.truth["angle_LKneeAngles"][:, k]), label="truth (bone)")
        ax.plot(session.walk.time, np.degrees(out.angles["LKneeAngles"][:, k]), label="Plug-in-Gait (skin markers)")
        ax.set_ylabel(f"L knee {component} (°)")
        if k == 0:
            ax.set_title(f"Synthetic subject {session.seed}: knee angles", fontsize=10)
            ax.legend(fontsize=7)
    ax.set_xlabel("time (s)")
    result.figures["synthetic_knee_curves"] = fig
    result.headline = ["synthetic subjects, knee RMS error vs truth (flex / add / rot): Plug-in-Gait " +
                       " / ".join(f"{x:.2f}" for x in mean) + " deg, MobileBody " +
                       " / ".join(f"{x:.2f}" for x in mean_fu) + " deg"]
    return result
