"""Study: MRI fusion (paper §4) — landmarks on real segmented bones against reference implementations, on the
synthetic MRI phantom against truth, the fused MobileBody model against the plain one on seeded subjects, and the
foot's MRI prior in eq. 25 on one subject's known-truth stance."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..kinematics import KinematicResult, PigParameters, calibrate, plug_in_gait
from ..kinematics.footup import footup
from ..kinematics.frames import angle_about, rotation_angle, unit
from ..kinematics.pig import hip_joint_centre_local
from ..model.foot_spatial import identify_spatial_stance, initial_spatial_foot
from ..mri.foot import foot_prior
from ..mri.fusion import MriModel, footup_with_mri, mri_model
from ..mri.landmarks import BoneLandmarks, extract_landmarks, orientation_matrix
from ..mri.registration import KneeCoupling, knee_coupling
from ..mri.segmentation import segment_bones
from ..mri.sources import load_mri_source
from ..report.mri import head_fit_figure
from ..report.summary import table_figure
from ..synthetic import SyntheticSession, generate
from ..synthetic.foot import BODY_MASS, phantom_foot_stance
from ..synthetic.mri import KNEE_SCAN_BONES, PHANTOM_ORIENTATION, mri_phantom
from . import StudyResult

SEEDS = (0, 1, 2, 3, 4)
#: The subject (one of ``SEEDS``) whose foot the foot chain identifies: tests/test_foot_spatial.py's and notebook
#: 07's; one subject, as eq. 25 with its starts takes some ten seconds a stance.
FOOT_SEED = 3
#: Knee flexion of the second (flexed-knee) scan, deg.
FLEXED_SCAN_DEG = 40.0
FLEXED = "MobileBody + MRI, flexed scan"

#: References from the data READMEs (mm; axes unit vectors): STAPLE's joints of the ICL-MRI subject, and the
#: OpenSim gait2354 femur whose body origin is the hip centre.
ICL_REFERENCE = {"hip": (80.24, -26.64, 18.37), "knee": (66.34, -28.26, -409.45), "ankle": (53.76, -29.31, -833.90),
                 "knee_axis": (0.9995, 0.0326, 0.0013), "ankle_axis": (0.877, -0.480, 0.006)}

#: The phantom's points scored against its truth: (bone, MRI landmark, true landmark).
_PHANTOM_POINTS = (("femur", "femoral_head_centre", "RHJC"), ("femur", "femoral_head_centre_superquadric", "RHJC"),
                   ("pelvis", "RHJC", "RHJC"), ("pelvis", "LHJC", "LHJC"), ("femur", "condyle_centre", "RKJC"),
                   ("foot", "ankle_centre", "RAJC"), ("pelvis", "RASIS", "RASIS"), ("pelvis", "LASIS", "LASIS"),
                   ("pelvis", "RPSIS", "RPSIS"), ("pelvis", "LPSIS", "LPSIS"),
                   ("foot", "talonavicular_centre", "talonavicular_centre"),
                   ("foot", "calcaneocuboid_centre", "calcaneocuboid_centre"))
#: Every scored phantom landmark, in the table's order: the points (mm), the axes (deg), the femur length (mm).
_PHANTOM_KEYS = tuple(f"{b}.{k}" for b, k, _ in _PHANTOM_POINTS) + (
    "femur.knee_axis (deg)", "foot.ankle_axis (deg)", "foot.chopart_axis (deg)", "femur length")
#: The models fitted to every subject's walk, in the tables' order; the last three carry knee and ankle axes.
_MODELS = ("Plug-in-Gait", "MobileBody", "MobileBody + MRI", FLEXED)
_AXIS_MODELS = _MODELS[1:]
#: The hip centres scored in the pelvis frame, in the table's order.
_HIP_METHODS = ("Davis (Plug-in-Gait)", "CTT (MobileBody)", "MRI registered", "fused (MobileBody + MRI)")
_COUPLING_KEYS = ("extended scan ab/adduction (deg)", "extended scan rotation (deg)",
                  "ab/adduction slope (deg/deg)", "rotation slope (deg/deg)")
#: The foot chain's estimates of the circles, in the table's order.
_FOOT_ESTIMATES = ("eq. 25 + MRI prior", "MRI prior alone", "segmented scan's prior alone")
#: Columns of a right-leg error row (see :func:`_right_leg_errors`). The row stays a flat list so that the
#: mean over subjects is one reduction over a (subjects, 9) array.
_KNEE, _TIBIA, _FEMUR, _HIP_LAB, _HIP = slice(0, 3), 3, 4, 5, slice(6, 9)


@dataclass(frozen=True)
class _RealBones:
    """The MRI landmarks on real segmented bones against the reference implementations."""

    #: quantity -> error, in the unit its name gives (mm or deg)
    errors: dict[str, float]
    #: the ICL-MRI femoral head's fit (paper Fig. 13)
    head_fit: Figure


@dataclass(frozen=True)
class _PhantomScan:
    """One seeded synthetic subject and the landmarks extracted from its segmented MRI phantom (extended knee)."""

    session: SyntheticSession
    #: the phantom's true landmarks (points m, axes unit vectors, ``knee_angles`` rad, ``femur_length`` m)
    truth: dict
    #: segmented bone name -> surface points (m)
    surfaces: dict[str, np.ndarray]
    landmarks: dict[str, BoneLandmarks]


@dataclass(frozen=True)
class _Fits:
    """The models fitted to one subject's walk, with the MRI model and the knee coupling they use."""

    parameters: PigParameters
    #: the MRI landmarks registered onto the static trial
    model: MriModel
    #: the knee's coupled secondary motion from the extended and the flexed scan
    coupling: KneeCoupling
    #: the flexed scan's true knee angles (flexion, ab/adduction, rotation; rad)
    flexed_knee_angles: np.ndarray
    #: model name (``_MODELS``) -> its fit to the walk
    outputs: dict[str, KinematicResult]


@dataclass(frozen=True)
class _SubjectScores:
    """One subject's errors, in the report's units (mm, deg) as scored: the means over subjects are taken of these
    values."""

    #: phantom landmark (``_PHANTOM_KEYS``) -> error, mm or deg
    landmarks: dict[str, float]
    #: knee-coupling quantity (``_COUPLING_KEYS``) -> error, deg or deg/deg
    coupling: dict[str, float]
    #: hip-centre method (``_HIP_METHODS``) -> error in the pelvis frame, mm
    hip_centre: dict[str, float]
    #: the MRI's weight in the fused right hip centre
    mri_weight: float
    #: model (``_AXIS_MODELS``) -> median knee and ankle axis turn errors, deg
    axis_turns: dict[str, tuple[float, float]]
    #: model (``_MODELS``) -> right-leg error row (columns ``_KNEE`` … ``_HIP``)
    right_leg: dict[str, list[float]]


@dataclass(frozen=True)
class _Summary:
    """The subjects' errors summarised, in the report's units (mm, deg)."""

    #: phantom landmark -> (mean, max) error
    landmarks: dict[str, tuple[float, float]]
    #: hip-centre method -> mean error in the pelvis frame, mm
    hip_centre: dict[str, float]
    #: model -> mean right-leg error row, (9,)
    right_leg: dict[str, np.ndarray]
    #: mean MRI weight of the fused hip centre
    mri_weight: float
    #: model -> RMS over subjects of the (knee, ankle) axis turn errors, (2,) deg
    axis_turns: dict[str, np.ndarray]
    #: knee-coupling quantity -> (mean, max) error
    coupling: dict[str, tuple[float, float]]


@dataclass(frozen=True)
class _FootChain:
    """Eq. 25 with the MRI prior on subject ``FOOT_SEED``'s known-truth stance
    (:func:`~mobilebody.synthetic.foot.phantom_foot_stance`)."""

    #: estimate (``_FOOT_ESTIMATES``) -> heel and first-metatarsal circle centres' errors, mm
    errors: dict[str, tuple[float, float]]
    #: eq. 25's pitch RMS (deg) and ankle height RMS (mm) with the MRI prior
    pose_rms: tuple[float, float]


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



def _mean_max(values) -> tuple[float, float]:
    """Mean and maximum of one error over the subjects."""
    return float(np.mean(values)), float(np.max(values))


def _real_bone_errors(data: Path, progress: Callable[[str], None]) -> _RealBones:
    """The landmarks of the ICL-MRI subject's segmented bones against STAPLE's joints (``ICL_REFERENCE``), and
    the femoral head of OpenSim's femur against its body origin, which is the hip centre (errors in mm, deg)."""
    progress("ICL-MRI bones (STAPLE)")
    icl = load_mri_source(data / "staple-icl-mri" / "npz", "RAS")
    ref = {k: np.asarray(v) / (1.0 if "axis" in k else 1000.0) for k, v in ICL_REFERENCE.items()}
    femur, foot = icl.landmarks["femur"].landmarks, icl.landmarks["foot"].landmarks
    errors = {"ICL femoral head (the chosen fit), mm": 1000 * np.linalg.norm(
                  femur["femoral_head_centre"].value - ref["hip"]),
              "ICL femoral head (sphere), mm": 1000 * np.linalg.norm(
                  femur["femoral_head_centre_sphere"].value - ref["hip"]),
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
    errors["OpenSim femoral head (sphere), mm"] = 1000 * np.linalg.norm(head["femoral_head_centre_sphere"].value)
    errors["OpenSim femoral head (the chosen fit), mm"] = 1000 * np.linalg.norm(head["femoral_head_centre"].value)
    errors["OpenSim femoral head (superquadric), mm"] = 1000 * np.linalg.norm(
        head["femoral_head_centre_superquadric"].value)
    head_fit = head_fit_figure(next(v for k, v in icl.surfaces.items() if k.startswith("femur")),
                               icl.landmarks["femur"], orientation_matrix("RAS"), "ICL-MRI femoral head (STAPLE data)")
    return _RealBones(errors, head_fit)


def _scan_phantom(seed: int, progress: Callable[[str], None]) -> _PhantomScan:
    """Subject ``seed``'s walk and its MRI phantom, segmented, with the landmarks extracted from the segmentation."""
    progress(f"synthetic subject {seed}: MRI phantom")
    session = generate(seed, strides=6)
    phantom = mri_phantom(session)
    segmentation = segment_bones(phantom.image, phantom.spacing, phantom.origin)
    landmarks = extract_landmarks(segmentation.surfaces, "R", PHANTOM_ORIENTATION, segmentation.normals)
    return _PhantomScan(session, phantom.landmarks, segmentation.surfaces, landmarks)


def _phantom_landmark_errors(scan: _PhantomScan) -> dict[str, float]:
    """The extracted landmarks against the phantom's truth: points and the femur length in mm, axes in deg."""
    found, truth = scan.landmarks, scan.truth
    errors = {f"{b}.{k}": 1000 * np.linalg.norm(found[b].landmarks[k].value - truth[t]) for b, k, t in _PHANTOM_POINTS}
    errors["femur.knee_axis (deg)"] = _angle(found["femur"].landmarks["knee_axis"].value, truth["knee_axis"])
    for axis in ("ankle_axis", "chopart_axis"):
        errors[f"foot.{axis} (deg)"] = _angle(found["foot"].landmarks[axis].value, truth[axis])
    errors["femur length"] = 1000 * abs(float(found["femur"].landmarks["femur_length"].value) - truth["femur_length"])
    return errors


def _foot_chain(scan: _PhantomScan, progress: Callable[[str], None]) -> _FootChain:
    """The foot's MRI prior (:func:`~mobilebody.mri.foot.foot_prior`) on a known-truth stance whose circles are the
    phantom bones' (paper §4.4, eq. 25): the circles' errors after eq. 25 with the prior from the landmarks on the
    bones' surfaces, from that prior alone (its triangle standing on the static's floor), and from the prior of
    the segmented scan's landmarks (``scan``, subject ``FOOT_SEED``'s) alone."""
    progress(f"synthetic subject {FOOT_SEED}: foot prior, eq. 25")
    case = phantom_foot_stance(FOOT_SEED)
    stance = case.stance
    bones, segmented = foot_prior(case.landmarks, "R"), foot_prior(scan.landmarks["foot"], "R")
    fit = identify_spatial_stance(stance, BODY_MASS, bones)
    feet = [fit.foot] + [initial_spatial_foot(stance, BODY_MASS, prior.standing(stance.sagittal.neutral_height,
                                                                                 stance.ankle_axis))
                         for prior in (bones, segmented)]
    errors = {name: tuple(1000 * e for e in case.circle_errors(foot)) for name, foot in zip(_FOOT_ESTIMATES, feet)}
    return _FootChain(errors, (float(np.degrees(fit.pose_rms["pitch"])), 1000 * float(fit.pose_rms["ankle_z"])))


def _fit_models(seed: int, scan: _PhantomScan, progress: Callable[[str], None]) -> _Fits:
    """Plug-in-Gait, MobileBody and MobileBody with the MRI fused on subject ``seed``'s walk, then a second scan
    at ``FLEXED_SCAN_DEG`` of knee flexion for the knee's coupling and the fused model that follows it."""
    session = scan.session
    progress(f"synthetic subject {seed}: models")
    parameters = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    model = mri_model(scan.landmarks, session.static, parameters, "R", PHANTOM_ORIENTATION)
    # the fused fits start from the plain fit, which is fitted once
    plain = footup(session.walk, parameters, static=session.static)
    outputs = {"Plug-in-Gait": plug_in_gait(session.walk, parameters), "MobileBody": plain,
               "MobileBody + MRI": footup_with_mri(session.walk, parameters, model, static=session.static,
                                                   plain=plain)}
    progress(f"synthetic subject {seed}: flexed-knee scan")
    # the coupling needs only the knee's bones in the second scan
    flexed = mri_phantom(session, knee_flexion=np.radians(FLEXED_SCAN_DEG), bones=KNEE_SCAN_BONES)
    coupling = knee_coupling(scan.surfaces, segment_bones(flexed.image, flexed.spacing, flexed.origin).surfaces,
                             scan.landmarks, "R", PHANTOM_ORIENTATION)
    outputs[FLEXED] = footup_with_mri(session.walk, parameters, replace(model, knee_coupling={"R": coupling}),
                                      static=session.static, plain=plain)
    return _Fits(parameters, model, coupling, flexed.landmarks["knee_angles"], outputs)


def _coupling_errors(scan: _PhantomScan, fits: _Fits) -> dict[str, float]:
    """The measured knee coupling against the phantoms' true knee angles: the extended scan's ab/adduction and
    rotation (deg), and their slopes over the flexion between the two scans (deg/deg)."""
    coupling, true_ext, true_flex = fits.coupling, scan.truth["knee_angles"], fits.flexed_knee_angles
    true_slope = (true_flex[1:] - true_ext[1:]) / (true_flex[0] - true_ext[0])
    errors = [np.degrees(abs(coupling.extended[1] - true_ext[1])), np.degrees(abs(coupling.extended[2] - true_ext[2])),
              *np.abs(coupling.slope - true_slope)]
    return {key: float(value) for key, value in zip(_COUPLING_KEYS, errors)}


def _hip_centre_errors(scan: _PhantomScan, fits: _Fits) -> dict[str, float]:
    """The right hip centre of each method (``_HIP_METHODS``) against the truth, in the pelvis frame (mm)."""
    true_hip = scan.session.subject.hip_centre[1]               # (left, right)
    plain, fused = fits.outputs["MobileBody"], fits.outputs["MobileBody + MRI"]
    return {"Davis (Plug-in-Gait)": 1000 * np.linalg.norm(hip_joint_centre_local(fits.parameters, "R") - true_hip),
            "CTT (MobileBody)": 1000 * np.linalg.norm(plain.model.legs["R"].hip.pelvis - true_hip),
            "MRI registered": 1000 * np.linalg.norm(fits.model.hip_centre["R"] - true_hip),
            "fused (MobileBody + MRI)": 1000 * np.linalg.norm(fused.model.legs["R"].hip.pelvis - true_hip)}


def _right_leg_errors(out: KinematicResult, session: SyntheticSession) -> list[float]:
    """One fit's right-leg errors over the walk: knee angles' RMS (3, deg), the tibia's and the femur's orientation
    RMS (deg), the hip centre's mean distance in the lab (mm) and the hip angles' RMS (3, deg)."""
    truth = session.truth
    knee = np.degrees(np.sqrt(np.mean((out.angles["RKneeAngles"] - truth["angle_RKneeAngles"]) ** 2, axis=0)))
    tibia = np.degrees(np.sqrt(np.mean(rotation_angle(out.frames["R tibia"], truth["R_tibia_torsioned_R"]) ** 2)))
    femur = np.degrees(np.sqrt(np.mean(rotation_angle(out.frames["R femur"], truth["R_femur_R"]) ** 2)))
    hip_lab = 1000 * np.mean(np.linalg.norm(out.joint_centres["RHJC"] - truth["RHJC"], axis=1))
    hip_angles = np.degrees(np.sqrt(np.mean((out.angles["RHipAngles"] - truth["angle_RHipAngles"]) ** 2, axis=0)))
    return list(knee) + [tibia, femur, hip_lab] + list(hip_angles)


def _score_subject(scan: _PhantomScan, fits: _Fits, landmarks: dict[str, float]) -> _SubjectScores:
    """One subject's scores, with its phantom ``landmarks`` errors scored right after the scan."""
    session, outputs = scan.session, fits.outputs
    return _SubjectScores(
        landmarks=landmarks, coupling=_coupling_errors(scan, fits), hip_centre=_hip_centre_errors(scan, fits),
        mri_weight=outputs["MobileBody + MRI"].model.mri_fusion["per_side"]["R"]["hip_centre"]["mri_weight"],
        axis_turns={name: axis_turn_errors(outputs[name], session) for name in _AXIS_MODELS},
        right_leg={name: _right_leg_errors(out, session) for name, out in outputs.items()})


def _summarise(subjects: list[_SubjectScores]) -> _Summary:
    """Means (and maxima) over the subjects; the axis turns as RMS, since their signs differ between subjects."""
    landmarks = {k: _mean_max([s.landmarks[k] for s in subjects]) for k in _PHANTOM_KEYS}
    hip_centre = {k: float(np.mean([s.hip_centre[k] for s in subjects])) for k in _HIP_METHODS}
    right_leg = {k: np.mean([s.right_leg[k] for s in subjects], axis=0) for k in _MODELS}
    mri_weight = np.mean([s.mri_weight for s in subjects])
    axis_turns = {k: np.sqrt(np.mean(np.square([s.axis_turns[k] for s in subjects]), axis=0)) for k in _AXIS_MODELS}
    coupling = {k: _mean_max([s.coupling[k] for s in subjects]) for k in _COUPLING_KEYS}
    return _Summary(landmarks, hip_centre, right_leg, mri_weight, axis_turns, coupling)


def _foot_metrics(foot: _FootChain) -> dict:
    """The foot chain's JSON metrics (mm, deg)."""
    out = {"seed": FOOT_SEED}
    for name, (heel, medial) in foot.errors.items():
        out[f"foot prior: heel circle error ({name}), mm"] = round(heel, 3)
        out[f"foot prior: first metatarsal circle error ({name}), mm"] = round(medial, 3)
    out["foot prior: pitch RMS (eq. 25 + MRI prior), deg"] = round(foot.pose_rms[0], 3)
    out["foot prior: ankle height RMS (eq. 25 + MRI prior), mm"] = round(foot.pose_rms[1], 3)
    return out


def _metrics(real: _RealBones, summary: _Summary, foot: _FootChain) -> dict:
    """The study's JSON metrics, rounded to the measurements' resolution."""
    return {
        "real_bones": {k: round(float(v), 3) for k, v in real.errors.items()},
        "phantom_landmark_error": {k: {"mean": round(m, 3), "max": round(x, 3)}
                                   for k, (m, x) in summary.landmarks.items()},
        "hip_centre_error_pelvis_frame_mm": {k: round(v, 2) for k, v in summary.hip_centre.items()},
        "right_leg": {k: {"knee_rms_deg": [round(float(x), 3) for x in v[_KNEE]],
                          "tibia_orientation_rms_deg": round(float(v[_TIBIA]), 3),
                          "femur_orientation_rms_deg": round(float(v[_FEMUR]), 3),
                          "hip_centre_lab_mm": round(float(v[_HIP_LAB]), 2),
                          "hip_rms_deg": [round(float(x), 3) for x in v[_HIP]]} for k, v in summary.right_leg.items()},
        "mri_weight_mean": round(float(summary.mri_weight), 3),
        "axis_turn_error_rms_deg": {k: {"knee": round(float(v[0]), 3), "ankle": round(float(v[1]), 3)}
                                    for k, v in summary.axis_turns.items()},
        "knee_coupling_error": {k: {"mean": round(m, 4), "max": round(x, 4)} for k, (m, x) in summary.coupling.items()},
        "foot_prior": _foot_metrics(foot)}


def _landmark_tables(real: _RealBones, summary: _Summary) -> dict[str, Figure]:
    """The report's pages of the landmarks on the real bones and on the phantom."""
    return {
        "mri_real_bones_table": table_figure(
            "MRI landmarks on real segmented bones against reference implementations",
            ["quantity", "error"], [[k, f"{v:.2f}"] for k, v in real.errors.items()],
            ["ICL-MRI: STAPLE's joint centres/axes (data/staple-icl-mri/README.md); OpenSim femur_r.vtp: the body "
             "origin is the hip centre.", "The acetabulum and the femoral head are separate spheres (joint space)."],
            widths=[0.6, 0.3]),
        "mri_phantom_landmarks_table": table_figure(
            f"MRI phantom: landmarks from the segmented image against truth ({len(SEEDS)} subjects)",
            ["landmark", "mean error", "max error"],
            [[k, f"{m:.2f}", f"{x:.2f}"] for k, (m, x) in summary.landmarks.items()],
            ["mm unless marked deg; 2 × 2 × 4 mm voxels, T1-like contrast, opencv segmentation of the marrow, "
             "sub-voxel edges, 2 mm cortical offset.", "Spines: tips of the ilium's corners (soft-weighted, 1 mm)."],
            widths=[0.5, 0.2, 0.2])}


def _fusion_table(summary: _Summary) -> Figure:
    """The report's page of the fused models against the plain ones on the synthetic subjects."""
    legs, turns = summary.right_leg, summary.axis_turns
    rows = [[k, f"{v:.1f}"] for k, v in summary.hip_centre.items()]
    rows += [[f"{name}: knee flex / add / rot RMS (deg)", " / ".join(f"{x:.2f}" for x in v[_KNEE])]
             for name, v in legs.items()]
    rows += [[f"{name}: tibia / femur orientation RMS (deg)", f"{v[_TIBIA]:.2f} / {v[_FEMUR]:.2f}"]
             for name, v in legs.items()]
    rows += [[f"{name}: knee / ankle axis turn RMS (deg)", f"{v[0]:.2f} / {v[1]:.2f}"] for name, v in turns.items()]
    rows += [[f"{name}: hip centre in the lab, per frame (mm)", f"{v[_HIP_LAB]:.1f}"] for name, v in legs.items()]
    rows += [[f"{name}: hip flex / add / rot RMS (deg)", " / ".join(f"{x:.2f}" for x in v[_HIP])]
             for name, v in legs.items()]
    rows += [[f"knee coupling from the two scans: {k} error, mean / max", f"{m:.3f} / {x:.3f}"]
             for k, (m, x) in summary.coupling.items()]
    return table_figure(
        f"MRI fusion on synthetic subjects (right leg, {len(SEEDS)} subjects, STA scale 1)",
        ["quantity", "value"], [["hip centre error in the pelvis frame (mm)", ""]] + rows,
        [f"MRI weight of the fused hip centre (mean): {summary.mri_weight:.2f}. The lab-frame hip error includes "
         "the pelvis markers' soft-tissue artefact, which no hip-centre model removes.",
         "The MobileBody knee is revolute: fusing the hip centre and the femur and tibia lengths (which place the "
         "knee centre by the closed chain) changes flexion, not the secondary rotations.",
         "Axis turns: the knee and ankle axes about the tibia-marker line against the femur's Y and the talocrural "
         "axis; the MRI's tibial torsion (condyle against talar axis) is fused with the markers' two turns.",
         f"A second scan at {FLEXED_SCAN_DEG:.0f} deg knee flexion (femur and tibia registered onto the extended "
         "scan by ICP) gives the knee's ab/adduction and rotation per degree of flexion; with it the femur "
         "follows that coupling (last model)."], widths=[0.62, 0.3])


def _foot_table(foot: _FootChain) -> Figure:
    """The report's page of the foot's MRI prior in eq. 25 on the known-truth stance."""
    rows = [[name, f"{heel:.2f}", f"{medial:.2f}"] for name, (heel, medial) in foot.errors.items()]
    return table_figure(
        f"MRI foot prior in eq. 25 on known truth (synthetic subject {FOOT_SEED}, right foot)",
        ["estimate of the circles", "heel circle error (mm)", "first metatarsal circle error (mm)"], rows,
        ["Truth: an elastic foot whose heel and first metatarsal circles are the phantom bones' (their outlines' "
         "circles on the placed talus and calcaneus), loaded by a stance; its equilibria with 1 mm / 1 deg noise "
         "are the measured pose (mobilebody.synthetic.foot).",
         "The MRI prior: the ankle centre - heel circle - first metatarsal circle triangle, the radii, the heel's "
         "offset along the ankle axis and the heel - metatarsal line's heading (mobilebody.mri.foot), from the "
         "foot's landmarks on the bones' surfaces (1 mm samples); the segmented scan's: from the landmarks of the "
         "segmented phantom image. Prior alone: its triangle standing on the static's floor.",
         f"Eq. 25 with the prior: pitch RMS {foot.pose_rms[0]:.2f} deg, ankle height RMS {foot.pose_rms[1]:.2f} mm "
         "against the measured pose."], widths=[0.4, 0.25, 0.3])


def _knee_angles_figure(session: SyntheticSession, outputs: dict[str, KinematicResult]) -> Figure:
    """The right knee's angles of every model against the bones' truth over one subject's walk (paper Fig. 18)."""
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
    return fig


def _headline(real: _RealBones, summary: _Summary, foot: _FootChain) -> list[str]:
    """The study's lines in the run's summary: the femoral head, the hip centres, the knee coupling, the axes, the
    foot's prior."""
    legs, turns = summary.right_leg, summary.axis_turns
    return [
        "MRI: femoral head (sphere or superquadric, as its halves support) vs references ICL {:.2f} mm, OpenSim "
        "{:.2f} mm; hip centre in the pelvis frame: Davis {:.1f}, CTT {:.1f}, MRI {:.1f}, fused {:.1f} mm".format(
            real.errors["ICL femoral head (the chosen fit), mm"],
            real.errors["OpenSim femoral head (the chosen fit), mm"],
            *summary.hip_centre.values()),
        "MRI: knee ab/adduction / rotation RMS error {:.2f} / {:.2f} deg with a flexed-knee scan (MobileBody "
        "{:.2f} / {:.2f} deg)".format(*legs[FLEXED][1:3], *legs["MobileBody"][1:3]),
        "MRI: knee / ankle axis turn RMS error {:.2f} / {:.2f} deg with the MRI's tibial torsion (MobileBody "
        "{:.2f} / {:.2f} deg)".format(*turns["MobileBody + MRI"], *turns["MobileBody"]),
        "MRI: foot prior on known truth (subject {}): heel / first metatarsal circle error {:.2f} / {:.2f} mm by "
        "eq. 25 with the prior ({:.2f} / {:.2f} mm from the prior alone)".format(
            FOOT_SEED, *foot.errors["eq. 25 + MRI prior"], *foot.errors["MRI prior alone"])]


def mri_fusion_study(data: Path, progress: Callable[[str], None]):
    """The MRI fusion study (paper §4): the landmarks on real segmented bones (``data``) against reference
    implementations, on every seeded subject (``SEEDS``) the phantom's landmarks against truth and the models
    with the MRI fused against the plain ones, and on subject ``FOOT_SEED`` the foot's MRI prior in eq. 25
    (:func:`_foot_chain`). ``progress`` receives a line per stage."""
    real = _real_bone_errors(data, progress)
    subjects, example, foot = [], None, None
    for seed in SEEDS:
        scan = _scan_phantom(seed, progress)
        landmarks = _phantom_landmark_errors(scan)
        fits = _fit_models(seed, scan, progress)
        subjects.append(_score_subject(scan, fits, landmarks))
        if example is None:                      # the first subject's walk makes the knee-angle figure
            example = (scan.session, fits.outputs)
        if seed == FOOT_SEED:
            foot = _foot_chain(scan, progress)
    summary = _summarise(subjects)
    metrics = _metrics(real, summary, foot)
    figures = {"mri_icl_head_fit": real.head_fit, **_landmark_tables(real, summary),
               "mri_fusion_table": _fusion_table(summary), "mri_foot_prior_table": _foot_table(foot)}
    session, outputs = example
    figures["mri_knee_angles"] = _knee_angles_figure(session, outputs)
    return StudyResult("MRI fusion", figures, metrics, _headline(real, summary, foot))
