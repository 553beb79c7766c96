"""Study: Plug-in-Gait (MobileBody) against Vicon Nexus outputs stored in the bundled trials."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from .. import datasets
from ..io import read_c3d, read_subject
from ..kinematics import PigParameters, calibrate, plug_in_gait
from ..kinematics.conventions import ANGLE_NAMES
from . import StudyResult

#: Bundled Vicon-processed trials: (name, motion, static, subject file, marker diameter m, flat foot, suffix).
CASES = (
    ("pycgm (Nexus 2.6, stairs)", "pycgm-movement", "pycgm-static", "pycgm-vsk", None, False, ""),
    ("btk set A (Nexus 1.4, flat foot)", "btk-a-motion", "btk-a-static", None, 0.016, True, ""),
    ("btk set B, flat foot", "btk-b-motion-ff", "btk-b-static-ff", None, None, True, "V"),
    ("btk set B, no flat foot", "btk-b-motion-noff", "btk-b-static-noff", None, None, False, "V"),
)
ORIGINS = ["PELO"] + [f"{s}{seg}O" for s in "LR" for seg in ("FE", "TI", "FO", "TO")]


def load_case(data: Path, case: tuple, force_plates: bool = False):
    """Motion and static trial of a bundled Vicon case (a row of ``CASES``) and Plug-in-Gait calibrated on the
    static trial with our own offsets (the stored ones forgotten)."""
    _, motion_name, static_name, subject_name, diameter, flat, _ = case
    static = read_c3d(data / datasets.BUNDLED[static_name], force_plates=False)
    motion = read_c3d(data / datasets.BUNDLED[motion_name], force_plates=force_plates)
    return motion, static, _calibrated(motion, static, subject_name, diameter, flat)


def _calibrated(motion, static, subject_name, diameter, flat):
    subject = read_subject(datasets.path(subject_name)) if subject_name else motion.subject
    p = PigParameters.from_subject(subject, marker_diameter=diameter, flat_foot=flat)
    p = replace(p, static_plantar_flexion=(0.0, 0.0), static_rotation_offset=(0.0, 0.0))
    if subject_name is None:   # the static trial's own PROCESSING values (0 = computed in calibration)
        p = replace(p, inter_asis=static.subject.get("InterAsisDistance") or 0.0,
                    asis_trochanter=(static.subject.get("LeftAsisTrocanterDistance") or 0.0,
                                     static.subject.get("RightAsisTrocanterDistance") or 0.0))
    return calibrate(static, p)


def pig_vs_vicon(data: Path, progress: Callable[[str], None]):
    from matplotlib.figure import Figure

    # deferred: report.summary loads matplotlib
    from ..report.summary import table_figure

    result = StudyResult("Plug-in-Gait vs Vicon")
    rows = []
    curves = None
    for case in CASES:
        label, motion_name, suffix = case[0], case[1], case[-1]
        progress(f"PiG {motion_name}")
        motion, static, p = load_case(data, case)
        for kind, trial, is_static in (("motion", motion, False), ("static", static, True)):
            out = plug_in_gait(trial, p, static=is_static)
            joints = {}
            for name in ANGLE_NAMES:
                reference = trial.outputs.get(name + suffix)
                if reference is None:
                    continue
                ours = np.degrees(out.angles[name])
                both = np.isfinite(reference).all(axis=1) & np.isfinite(ours).all(axis=1)
                joint = name[1:].replace("Angles", "")
                joints[joint] = max(joints.get(joint, 0.0), float(np.abs(ours[both] - reference[both]).max()))
            origin_error = max(float(np.nanmax(np.abs(out.segment_points[n] - trial.marker(n)))) * 1000
                               for n in ORIGINS if n in trial.labels)
            result.metrics[f"{label} / {kind}"] = {"max_abs_deg": {k: round(v, 5) for k, v in joints.items()},
                                                   "max_origin_mm": round(origin_error, 5)}
            rows.append([label, kind] + [f"{joints.get(j, float('nan')):.4f}" for j in
                                         ("Pelvis", "Hip", "Knee", "Ankle", "FootProgress")] + [f"{origin_error:.4f}"])
            if curves is None and kind == "motion":
                curves = (label, trial, out, suffix)
    worst = {j: max(m["max_abs_deg"].get(j, 0.0) for m in result.metrics.values())
             for j in ("Pelvis", "Hip", "Knee", "Ankle", "FootProgress")}
    result.metrics["worst_max_abs_deg"] = worst
    result.metrics["worst_origin_mm"] = max(m["max_origin_mm"] for k, m in result.metrics.items()
                                            if isinstance(m, dict) and "max_origin_mm" in m)
    result.figures["pig_vs_vicon_table"] = table_figure(
        "Plug-in-Gait: MobileBody vs Vicon Nexus (max |difference| over all frames)",
        ["trial", "trial kind", "pelvis °", "hip °", "knee °", "ankle °", "foot prog. °", "bone origins mm"], rows,
        ["Both sides, all three components. Calibration (IAD, static offsets) computed by MobileBody from the "
         "static trial.", "Targets: hip/knee/ankle <= 0.01°, pelvis/foot progression <= 0.05°, origins <= 0.1 mm."],
        widths=[0.27, 0.09, 0.09, 0.09, 0.09, 0.09, 0.11, 0.12])
    label, trial, out, suffix = curves
    fig = Figure(figsize=(8.27, 9))
    for k, component in enumerate(("flexion", "adduction (varus)", "internal rotation")):
        ax = fig.add_subplot(3, 1, k + 1)
        for side, colour in (("L", "tab:red"), ("R", "tab:green")):
            ax.plot(trial.time, trial.outputs[f"{side}KneeAngles{suffix}"][:, k], color=colour, lw=3, alpha=0.35,
                    label=f"{side} Vicon Nexus")
            ax.plot(trial.time, np.degrees(out.angles[f"{side}KneeAngles"][:, k]), color=colour, lw=0.8, ls="--",
                    label=f"{side} MobileBody")
        ax.set_ylabel(f"knee {component} (°)")
        if k == 0:
            ax.set_title(f"Knee angles, {label}", fontsize=10)
            ax.legend(fontsize=7, ncol=2)
    ax.set_xlabel("time (s)")
    result.figures["pig_knee_curves"] = fig
    # deferred: the viewer's renderer loads OpenCV
    from ..report.viewer import scene_from, stance_and_swing, stills_figure

    scene = scene_from(trial, {"Plug-in-Gait (MobileBody)": out.segment_points})
    result.figures["pig_skeleton_stills"] = stills_figure(scene, stance_and_swing(trial),
                                                          f"Plug-in-Gait bones on the markers, {label}")
    result.headline = ["Plug-in-Gait vs Nexus, worst max |diff|: " +
                       ", ".join(f"{j} {v:.4f}°" for j, v in worst.items()) +
                       f"; bone origins {result.metrics['worst_origin_mm']:.4f} mm"]
    return result
