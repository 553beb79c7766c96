"""Study: MRI fusion (paper §4) — landmarks on real segmented bones against reference implementations, on the
synthetic MRI phantom against truth, and the fused MobileBody model against the plain one on seeded subjects."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..kinematics import PigParameters, calibrate, plug_in_gait
from ..kinematics.footup import footup
from ..kinematics.frames import angle_about, rotation_angle, unit
from ..kinematics.pig import hip_joint_centre_local
from ..report.mri import head_fit_figure
from ..synthetic import generate
from . import StudyResult

SEEDS = (0, 1, 2, 3, 4)
#: Knee flexion of the second (flexed-knee) scan, deg.
FLEXED_SCAN_DEG = 40.0
FLEXED = "MobileBody + MRI, flexed scan"

#: References from the data READMEs (mm; axes unit vectors): STAPLE's joints of the ICL-MRI subject, and the
#: OpenSim gait2354 femur whose body origin is the hip centre.
ICL_REFERENCE = {"hip": (80.24, -26.64, 18.37), "knee": (66.34, -28.26, -409.45), "ankle": (53.76, -29.31, -833.90),
                 "knee_axis": (0.9995, 0.0326, 0.0013), "ankle_axis": (0.877, -0.480, 0.006)}


def _angle(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.degrees(np.arccos(min(1.0, abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b)))))


def axis_turn_errors(result, session, side: str = "R") -> tuple[float, float]:
    """Errors (deg) of a MobileBody fit's knee and ankle axes (``result.joint_axes``) as turns about the
    tibia-marker line (the model's step 7): medians over the walk of the turn from the true axis (the femur's Y;
    the talocrural axis) to the model's."""
    line = unit(session.walk.marker(side + "KNE") - session.walk.marker(side + "ANK"))
    left = 1.0 if side == "L" else -1.0                       # the model's axes point laterally, the truth's left
    knee = angle_about(left * session.truth[f"R_femur_{side}"][..., 1], result.joint_axes[side + "KneeAxis"], line)
    ankle = angle_about(left * session.truth[f"ankle_axis_{side}"], result.joint_axes[side + "AnkleAxis"], line)
    return float(np.degrees(np.nanmedian(knee))), float(np.degrees(np.nanmedian(ankle)))


def mri_fusion_study(data: Path, progress: Callable[[str], None]):
    from matplotlib.figure import Figure

    # deferred: mri loads cv2 (mri.segmentation)
    from ..mri.fusion import footup_with_mri, mri_model

    # deferred: mri loads cv2 (mri.segmentation)
    from ..mri.landmarks import extract_landmarks, orientation_matrix

    # deferred: mri loads cv2 (mri.segmentation)
    from ..mri.registration import knee_coupling

    # deferred: mri loads cv2 (mri.segmentation)
    from ..mri.segmentation import segment_bones

    # deferred: mri loads cv2 (mri.segmentation)
    from ..mri.sources import load_mri_source

    # deferred: report.summary loads matplotlib
    from ..report.summary import table_figure

    # deferred: synthetic.mri imports mri, which loads cv2
    from ..synthetic.mri import KNEE_SCAN_BONES, PHANTOM_ORIENTATION, mri_phantom

    result = StudyResult("MRI fusion")
    # ---- real bones against reference implementations
    progress("ICL-MRI bones (STAPLE)")
    icl = load_mri_source(data / "staple-icl-mri" / "npz", "RAS")
    ref = {k: np.asarray(v) / (1.0 if "axis" in k else 1000.0) for k, v in ICL_REFERENCE.items()}
    femur, foot = icl.landmarks["femur"].landmarks, icl.landmarks["foot"].landmarks
    real = {"ICL femoral head (sphere), mm": 1000 * np.linalg.norm(femur["femoral_head_centre"].value - ref["hip"]),
            "ICL femoral head (superquadric), mm": 1000 * np.linalg.norm(
                femur["femoral_head_centre_superquadric"].value - ref["hip"]),
            "ICL acetabulum vs STAPLE hip, mm": 1000 * np.linalg.norm(
                icl.landmarks["pelvis"].landmarks["RHJC"].value - ref["hip"]),
            "ICL knee centre, mm": 1000 * np.linalg.norm(femur["condyle_centre"].value - ref["knee"]),
            "ICL knee axis, deg": _angle(femur["knee_axis"].value, ref["knee_axis"]),
            "ICL ankle centre, mm": 1000 * np.linalg.norm(foot["ankle_centre"].value - ref["ankle"]),
            "ICL ankle axis, deg": _angle(foot["ankle_axis"].value, ref["ankle_axis"])}
    progress("OpenSim femur")
    opensim = load_mri_source(data / "opensim-models" / "Geometry" / "femur_r.vtp", "ASR")
    head = opensim.landmarks["femur"].landmarks
    real["OpenSim femoral head (sphere), mm"] = 1000 * np.linalg.norm(head["femoral_head_centre"].value)
    real["OpenSim femoral head (superquadric), mm"] = 1000 * np.linalg.norm(
        head["femoral_head_centre_superquadric"].value)
    result.metrics["real_bones"] = {k: round(float(v), 3) for k, v in real.items()}
    result.figures["mri_icl_head_fit"] = head_fit_figure(
        next(v for k, v in icl.surfaces.items() if k.startswith("femur")), icl.landmarks["femur"],
        orientation_matrix("RAS"), "ICL-MRI femoral head (STAPLE data)")

    # ---- phantom landmarks and fusion on seeded subjects
    pairs = (("femur", "femoral_head_centre", "RHJC"), ("femur", "femoral_head_centre_superquadric", "RHJC"),
             ("pelvis", "RHJC", "RHJC"), ("pelvis", "LHJC", "LHJC"), ("femur", "condyle_centre", "RKJC"),
             ("foot", "ankle_centre", "RAJC"), ("pelvis", "RASIS", "RASIS"), ("pelvis", "LASIS", "LASIS"),
             ("pelvis", "RPSIS", "RPSIS"), ("pelvis", "LPSIS", "LPSIS"),
             ("foot", "talonavicular_centre", "talonavicular_centre"),
             ("foot", "calcaneocuboid_centre", "calcaneocuboid_centre"))
    landmark_errors = {f"{b}.{k}": [] for b, k, _ in pairs}
    landmark_errors.update({"femur.knee_axis (deg)": [], "foot.ankle_axis (deg)": [], "foot.chopart_axis (deg)": [],
                            "femur length": []})
    fusion_rows = {name: [] for name in ("Plug-in-Gait", "MobileBody", "MobileBody + MRI", FLEXED)}
    coupling_errors = {"extended scan ab/adduction (deg)": [], "extended scan rotation (deg)": [],
                       "ab/adduction slope (deg/deg)": [], "rotation slope (deg/deg)": []}
    hip_local = {name: [] for name in ("Davis (Plug-in-Gait)", "CTT (MobileBody)", "MRI registered",
                                       "fused (MobileBody + MRI)")}
    weights, example = [], None
    turn_errors = {name: [] for name in ("MobileBody", "MobileBody + MRI", FLEXED)}
    for seed in SEEDS:
        progress(f"synthetic subject {seed}: MRI phantom")
        session = generate(seed, strides=6)
        phantom = mri_phantom(session)
        segmentation = segment_bones(phantom.image, phantom.spacing, phantom.origin)
        landmarks = extract_landmarks(segmentation.surfaces, "R", PHANTOM_ORIENTATION)
        truth = phantom.landmarks
        for b, k, t in pairs:
            landmark_errors[f"{b}.{k}"].append(1000 * np.linalg.norm(landmarks[b].landmarks[k].value - truth[t]))
        landmark_errors["femur.knee_axis (deg)"].append(_angle(landmarks["femur"].landmarks["knee_axis"].value,
                                                               truth["knee_axis"]))
        for axis in ("ankle_axis", "chopart_axis"):
            landmark_errors[f"foot.{axis} (deg)"].append(_angle(landmarks["foot"].landmarks[axis].value,
                                                                truth[axis]))
        landmark_errors["femur length"].append(1000 * abs(float(landmarks["femur"].landmarks["femur_length"].value)
                                                          - truth["femur_length"]))
        progress(f"synthetic subject {seed}: models")
        parameters = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
        model = mri_model(landmarks, session.static, parameters, "R", PHANTOM_ORIENTATION)
        plain = footup(session.walk, parameters, static=session.static)
        outputs = {"Plug-in-Gait": plug_in_gait(session.walk, parameters), "MobileBody": plain,
                   "MobileBody + MRI": footup_with_mri(session.walk, parameters, model, static=session.static,
                                                       plain=plain)}
        progress(f"synthetic subject {seed}: flexed-knee scan")
        flexed = mri_phantom(session, knee_flexion=np.radians(FLEXED_SCAN_DEG), bones=KNEE_SCAN_BONES)
        coupling = knee_coupling(segmentation.surfaces, segment_bones(flexed.image, flexed.spacing,
                                                                      flexed.origin).surfaces,
                                 landmarks, "R", PHANTOM_ORIENTATION)
        outputs[FLEXED] = footup_with_mri(session.walk, parameters, replace(model, knee_coupling={"R": coupling}),
                                          static=session.static, plain=plain)
        true_ext, true_flex = truth["knee_angles"], flexed.landmarks["knee_angles"]
        true_slope = (true_flex[1:] - true_ext[1:]) / (true_flex[0] - true_ext[0])
        for key, value in zip(coupling_errors, [np.degrees(abs(coupling.extended[1] - true_ext[1])),
                                                np.degrees(abs(coupling.extended[2] - true_ext[2])),
                                                *np.abs(coupling.slope - true_slope)]):
            coupling_errors[key].append(float(value))
        true_hip = session.subject.hip_centre[1]
        hip_local["Davis (Plug-in-Gait)"].append(1000 * np.linalg.norm(hip_joint_centre_local(parameters, "R")
                                                                       - true_hip))
        hip_local["CTT (MobileBody)"].append(1000 * np.linalg.norm(outputs["MobileBody"].model.legs["R"].hip.pelvis
                                                                   - true_hip))
        hip_local["MRI registered"].append(1000 * np.linalg.norm(model.hip_centre["R"] - true_hip))
        hip_local["fused (MobileBody + MRI)"].append(1000 * np.linalg.norm(
            outputs["MobileBody + MRI"].model.legs["R"].hip.pelvis - true_hip))
        weights.append(outputs["MobileBody + MRI"].model.mri_fusion["per_side"]["R"]["hip_centre"]["mri_weight"])
        for name in turn_errors:
            turn_errors[name].append(axis_turn_errors(outputs[name], session))
        for name, out in outputs.items():
            knee = np.degrees(np.sqrt(np.mean((out.angles["RKneeAngles"] - session.truth["angle_RKneeAngles"]) ** 2,
                                              axis=0)))
            tibia = np.degrees(np.sqrt(np.mean(rotation_angle(out.frames["R tibia"], session.truth["R_tibia_torsioned_R"]) ** 2)))
            femur_error = np.degrees(np.sqrt(np.mean(rotation_angle(out.frames["R femur"],
                                                                    session.truth["R_femur_R"]) ** 2)))
            hip_lab = 1000 * np.mean(np.linalg.norm(out.joint_centres["RHJC"] - session.truth["RHJC"], axis=1))
            hip_angles = np.degrees(np.sqrt(np.mean((out.angles["RHipAngles"] - session.truth["angle_RHipAngles"])
                                                    ** 2, axis=0)))
            fusion_rows[name].append(list(knee) + [tibia, femur_error, hip_lab] + list(hip_angles))
        if example is None:
            example = (session, outputs)
    lm_mean = {k: (float(np.mean(v)), float(np.max(v))) for k, v in landmark_errors.items()}
    result.metrics["phantom_landmark_error"] = {k: {"mean": round(m, 3), "max": round(x, 3)}
                                                for k, (m, x) in lm_mean.items()}
    hip_mean = {k: float(np.mean(v)) for k, v in hip_local.items()}
    result.metrics["hip_centre_error_pelvis_frame_mm"] = {k: round(v, 2) for k, v in hip_mean.items()}
    table = {k: np.mean(v, axis=0) for k, v in fusion_rows.items()}
    result.metrics["right_leg"] = {k: {"knee_rms_deg": [round(float(x), 3) for x in v[:3]],
                                       "tibia_orientation_rms_deg": round(float(v[3]), 3),
                                       "femur_orientation_rms_deg": round(float(v[4]), 3),
                                       "hip_centre_lab_mm": round(float(v[5]), 2),
                                       "hip_rms_deg": [round(float(x), 3) for x in v[6:9]]} for k, v in table.items()}
    result.metrics["mri_weight_mean"] = round(float(np.mean(weights)), 3)
    turn_rms = {k: np.sqrt(np.mean(np.square(v), axis=0)) for k, v in turn_errors.items()}
    result.metrics["axis_turn_error_rms_deg"] = {k: {"knee": round(float(v[0]), 3), "ankle": round(float(v[1]), 3)}
                                                 for k, v in turn_rms.items()}
    coupling_mean = {k: (float(np.mean(v)), float(np.max(v))) for k, v in coupling_errors.items()}
    result.metrics["knee_coupling_error"] = {k: {"mean": round(m, 4), "max": round(x, 4)}
                                             for k, (m, x) in coupling_mean.items()}

    result.figures["mri_real_bones_table"] = table_figure(
        "MRI landmarks on real segmented bones against reference implementations",
        ["quantity", "error"], [[k, f"{v:.2f}"] for k, v in real.items()],
        ["ICL-MRI: STAPLE's joint centres/axes (data/staple-icl-mri/README.md); OpenSim femur_r.vtp: the body "
         "origin is the hip centre.", "The acetabulum and the femoral head are separate spheres (joint space)."],
        widths=[0.6, 0.3])
    result.figures["mri_phantom_landmarks_table"] = table_figure(
        f"MRI phantom: landmarks from the segmented image against truth ({len(SEEDS)} subjects)",
        ["landmark", "mean error", "max error"],
        [[k, f"{m:.2f}", f"{x:.2f}"] for k, (m, x) in lm_mean.items()],
        ["mm unless marked deg; 2 × 2 × 4 mm voxels, T1-like contrast, opencv segmentation of the marrow, "
         "sub-voxel edges, 2 mm cortical offset.", "Spines: tips of the ilium's corners (soft-weighted, 1 mm)."],
        widths=[0.5, 0.2, 0.2])
    rows = [[k, f"{v:.1f}"] for k, v in hip_mean.items()]
    rows += [[f"{name}: knee flex / add / rot RMS (deg)", " / ".join(f"{x:.2f}" for x in v[:3])]
             for name, v in table.items()]
    rows += [[f"{name}: tibia / femur orientation RMS (deg)", f"{v[3]:.2f} / {v[4]:.2f}"] for name, v in table.items()]
    rows += [[f"{name}: knee / ankle axis turn RMS (deg)", f"{v[0]:.2f} / {v[1]:.2f}"]
             for name, v in turn_rms.items()]
    rows += [[f"{name}: hip centre in the lab, per frame (mm)", f"{v[5]:.1f}"] for name, v in table.items()]
    rows += [[f"{name}: hip flex / add / rot RMS (deg)", " / ".join(f"{x:.2f}" for x in v[6:9])]
             for name, v in table.items()]
    rows += [[f"knee coupling from the two scans: {k} error, mean / max", f"{m:.3f} / {x:.3f}"]
             for k, (m, x) in coupling_mean.items()]
    result.figures["mri_fusion_table"] = table_figure(
        f"MRI fusion on synthetic subjects (right leg, {len(SEEDS)} subjects, STA scale 1)",
        ["quantity", "value"], [["hip centre error in the pelvis frame (mm)", ""]] + rows,
        [f"MRI weight of the fused hip centre (mean): {np.mean(weights):.2f}. The lab-frame hip error includes "
         "the pelvis markers' soft-tissue artefact, which no hip-centre model removes.",
         "The MobileBody knee is revolute: fusing the hip centre and the femur and tibia lengths (which place the "
         "knee centre by the closed chain) changes flexion, not the secondary rotations.",
         "Axis turns: the knee and ankle axes about the tibia-marker line against the femur's Y and the talocrural "
         "axis; the MRI's tibial torsion (condyle against talar axis) is fused with the markers' two turns.",
         f"A second scan at {FLEXED_SCAN_DEG:.0f} deg knee flexion (femur and tibia registered onto the extended "
         "scan by ICP) gives the knee's ab/adduction and rotation per degree of flexion; with it the femur "
         "follows that coupling (last model)."], widths=[0.62, 0.3])
    session, outputs = example
    fig = Figure(figsize=(8.27, 9))
    for k, component in enumerate(("flexion", "ab/adduction", "internal rotation")):
        ax = fig.add_subplot(3, 1, k + 1)
        ax.plot(session.walk.time, np.degrees(session.truth["angle_RKneeAngles"][:, k]), color="k", lw=2,
                label="truth (bone)")
        for name, style in (("Plug-in-Gait", "--"), ("MobileBody", "-"), ("MobileBody + MRI", "-"), (FLEXED, "-.")):
            ax.plot(session.walk.time, np.degrees(outputs[name].angles["RKneeAngles"][:, k]), style, lw=1,
                    label=name)
        ax.set_ylabel(f"R knee {component} (°)")
        if k == 0:
            ax.set_title(f"Synthetic subject {session.seed}: knee angles with MRI fusion (paper Fig. 18)",
                         fontsize=10)
            ax.legend(fontsize=7)
    ax.set_xlabel("time (s)")
    result.figures["mri_knee_angles"] = fig
    result.headline = [
        "MRI: femoral head vs references ICL {:.2f} mm, OpenSim {:.2f} mm; hip centre in the pelvis frame: Davis "
        "{:.1f}, CTT {:.1f}, MRI {:.1f}, fused {:.1f} mm".format(
            real["ICL femoral head (sphere), mm"], real["OpenSim femoral head (sphere), mm"],
            *hip_mean.values()),
        "MRI: knee ab/adduction / rotation RMS error {:.2f} / {:.2f} deg with a flexed-knee scan (MobileBody "
        "{:.2f} / {:.2f} deg)".format(*table[FLEXED][1:3], *table["MobileBody"][1:3]),
        "MRI: knee / ankle axis turn RMS error {:.2f} / {:.2f} deg with the MRI's tibial torsion (MobileBody "
        "{:.2f} / {:.2f} deg)".format(*turn_rms["MobileBody + MRI"], *turn_rms["MobileBody"])]
    return result
