"""The text a command prints about a processed trial: what was fitted, from where, and what to look at."""

from __future__ import annotations

import numpy as np

from ..preprocess import describe_gaps
from ..preprocess.smoothing import PREFILTERED_SLOPE

__all__ = ["kinematics_lines", "mri_fusion_lines"]


def mri_fusion_lines(model) -> list[str]:
    """The MRI fusion's weights, axis turns and knee coupling of a MobileBody result's ``model``
    (:class:`~mobilebody.kinematics.footup.MobileBodyModel`; None for Plug-in-Gait)."""
    lines = []
    fusion = None if model is None else model.mri_fusion
    if not fusion:
        return lines
    for side, entry in fusion["per_side"].items():
        if "hip_centre" in entry:
            h = entry["hip_centre"]
            lines.append(f"{side} hip centre: MRI weight {h['mri_weight']:.2f} (σ MRI {h['mri_sd_m'] * 1000:.1f} mm, "
                         f"motion {h['motion_sd_m'] * 1000:.1f} mm), fused "
                         + ", ".join(f"{v * 1000:.1f}" for v in h["fused_m"]) + " mm in the pelvis frame")
        if "axis_turns" in entry:
            t = entry["axis_turns"]
            scan = "an unknown knee flexion" if t["scan_knee_flexion_deg"] is None else \
                f"{t['scan_knee_flexion_deg']:.0f} deg knee flexion"
            pose = f"carried to the walk's knee pose by {t['pose_change_deg']:+.1f}" if side in fusion.get(
                "knee_coupling", {}) else f"scanned at {scan}, the walk's median is " \
                f"{t['walk_knee_flexion_deg']:.0f} deg"
            lines.append(f"{side} knee/ankle axes: MRI tibial torsion {t['mri_torsion_deg']:+.1f} deg "
                         f"(σ {t['mri_torsion_sd_deg']:.1f}; {pose}), markers "
                         f"{t['motion_deg'][1] - t['motion_deg'][0]:+.1f} deg; turns fused {t['fused_deg'][0]:+.1f} / "
                         f"{t['fused_deg'][1]:+.1f} deg (markers {t['motion_deg'][0]:+.1f} / "
                         f"{t['motion_deg'][1]:+.1f})")
    for side, c in fusion.get("knee_coupling", {}).items():
        ext, slope = c["extended_deg"], c["slope_deg_per_deg"]
        lines.append(f"{side} knee coupling (flexed-knee scan, {c['flexed_deg'][0]:.1f} deg): ab/adduction "
                     f"{ext[1]:+.2f} deg and rotation {ext[2]:+.2f} deg at {ext[0]:.1f} deg flexion, changing by "
                     f"{10 * slope[0]:+.2f} and {10 * slope[1]:+.2f} deg per 10 deg of flexion")
    return lines


def smoothing_lines(trial, result, max_gap: float) -> list[str]:
    """What ``mobilebody smooth`` prints: the points smoothed, noise and cut-off, gaps bridged and left open."""
    present = np.isfinite(trial.markers[..., 0]).any(axis=0)
    lines = [f"smoothed {int(present.sum())} of {len(trial.labels)} points of {trial.source} "
             f"({trial.n_frames} frames at {trial.rate:g} Hz)"]
    if present.any():
        lines.append(f"measurement noise {np.median(result.measurement_noise[present]) * 1e3:.2f} mm (median), "
                     f"equivalent cut-off {np.median(result.cutoff[present]):.1f} Hz (median)")
    if result.noise_slope < PREFILTERED_SLOPE:
        lines.append(f"the noise spectrum falls as f^{result.noise_slope:.0f} at the top of the band: the file's "
                     f"markers are low-pass filtered already, and next to nothing is removed")
    lines.append(f"gaps bridged: {len(result.bridged_gaps)}")
    edges = [g for g in result.unbridged_gaps if present[g.marker] and (g.first == 0 or
                                                                          g.first + g.length >= trial.n_frames)]
    interior = [g for g in result.unbridged_gaps if present[g.marker] and g not in edges]
    if edges:
        lines.append(f"not extrapolated: {len(edges)} stretches before a marker's first or after its last sample "
                     f"({len({g.marker for g in edges})} markers)")
    if interior:
        lines.append(f"gaps left open (longer than {max_gap:g} s):")
        lines += [f"  {line}" for line in describe_gaps(tuple(interior), trial.labels, trial.first_frame,
                                                        trial.n_frames)]
    return lines


def quality_warnings(result) -> list[str]:
    """The implausible stretches of a :class:`~mobilebody.pipeline.PipelineResult` (markers that jump or leave the
    lab, angles that jump or leave their range), one line each: the command line prints them as warnings."""
    return [issue.line() for issue in result.kinematics.quality if issue.problem != "missing"]


def kinematics_lines(result, motion_name: str) -> list[str]:
    """The summary of a :class:`~mobilebody.pipeline.PipelineResult` that ``mobilebody kinematics`` prints."""
    run = result.kinematics
    model = run.result.model
    lines = mri_fusion_lines(model)
    for side, leg in ({} if model is None else model.legs).items():
        sd = leg.hip.sd
        spread = "" if sd is None or not np.all(np.isfinite(sd)) else \
            " (σ " + " / ".join(f"{1000 * v:.1f}" for v in sd) + " mm, pelvis x/y/z)"
        lines.append(f"{side} hip centre: {leg.hip.source}{spread}")
        if leg.axis_note:
            lines.append(f"{side} knee/ankle axes: {leg.axis_note}")
    if result.kinetics is not None:
        lines += list(result.kinetics.kinetics.assignment)
    p = run.result.parameters
    label = "MobileBody (foot-up chains)" if run.model == "mobilebody" else f"Plug-in-Gait ({p.hjc} hip centres)"
    lines.append(f"{label} on {motion_name}{' (static trial: its own outputs)' if run.static else ''}; "
                 f"subject from {run.subject_source}")
    filtered = run.filtered
    lines.append(f"markers filtered: {filtered.method}" + (f", {filtered.bridged} gaps bridged"
                                                           if filtered.method != "none" else ""))
    lines.append(f"InterAsisDistance {p.inter_asis * 1000:.2f} mm, marker diameter {p.marker_diameter * 1000:g} mm, "
                 f"StaticPlantFlex {np.degrees(p.static_plantar_flexion[0]):.3f} / "
                 f"{np.degrees(p.static_plantar_flexion[1]):.3f} deg, StaticRotOff "
                 f"{np.degrees(p.static_rotation_offset[0]):.3f} / {np.degrees(p.static_rotation_offset[1]):.3f} deg")
    valid = np.all([np.isfinite(a).all(axis=1) for a in run.result.angles.values()], axis=0)
    lines.append(f"frames with every angle: {100 * valid.mean():.1f} % ({int(valid.sum())} of {valid.size})")
    lines += [f"  {issue.line()}" for issue in run.quality if issue.problem == "missing"]
    flags = run.result.flags
    flagged = {k: len(v) for k, v in flags.items() if v}
    if flagged:
        lines.append("flagged frames (no output): " + ", ".join(f"{k} {n}" for k, n in flagged.items()))
    return lines
