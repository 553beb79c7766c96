"""Registration of MRI landmarks to the marker model and Gaussian fusion of the two (paper §4.5: "blending
techniques using Gaussian error interpolation can be used to interpolate between the motion capturing model and
the geometrical MRI model").

Registration.  The pelvis markers sit on the skin over the bony spines: a marker's centre is the marker radius
plus the soft tissue (about 10 mm over the ASIS, 20 mm over the PSIS, literature.md) in front of the ASIS /
behind the PSIS.  Virtual markers placed that way on the MRI pelvis define, by Plug-in-Gait's pelvis definition,
the same frame as the real markers; the MRI hip centres (the femoral-head sphere on the scanned side, the
acetabular sphere on the other) expressed in it are hip centres in the marker pelvis frame.  How well the virtual
marker geometry (inter-ASIS distance, pelvic depth) matches the static trial's measures the registration error.
The femur length is the distance from the head centre to the centre between the condyles, the shank length from
there to the centre of the ankle cylinder: frame-free, no registration needed.  So is the tibial torsion, the
angle about the shank between the condyle (knee) axis and the talar (ankle) axis: the MobileBody model holds it
as the difference of its two axis turns (:func:`~mobilebody.kinematics.footup.footup`, step 7), which the walk's
medial markers give only through their soft-tissue artefact.  The femur's length and condylar width and the
shank's length also scale the thigh's and shank's mass properties in the inverse dynamics
(:meth:`MriModel.bone_geometry`, :func:`~mobilebody.model.inverse_dynamics.bone_segment`).

Fusion.  Each source gives an estimate and a standard deviation; the fused value is the inverse-variance
weighted mean ``x = (x_m/σ_m² + x_c/σ_c²) / (1/σ_m² + 1/σ_c²)`` with ``σ² = 1/(1/σ_m² + 1/σ_c²)`` (the
Gaussian error interpolation of two measurements).  The motion-capture hip centre's σ is the scatter of the
centre transformation technique's hip path in the pelvis frame: soft-tissue artefact makes its error systematic,
so it does not shrink with the number of frames.  The knee and ankle axes enter as their turns about the
tibia-marker line: the markers give both turns, the MRI their difference (:func:`fuse_axis_turns`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputFileError, MobileBodyError
from ..kinematics.conventions import SIDES, pelvis_frame, sacrum_marker
from ..kinematics.footup import femur_axis_turn, footup, gaussian_fusion
from ..kinematics.frames import angle_about, unit
from ..kinematics.pig import PigParameters
from ..model.inverse_dynamics import BoneGeometry
from ..trial import Trial

if TYPE_CHECKING:
    from ..kinematics.footup import MobileBodyModel
from .landmarks import BoneLandmarks, Landmark, orientation_matrix
from .registration import _scan_frames

__all__ = ["MriModel", "mri_model", "fuse", "fuse_axis_turns", "tibial_torsion", "torsion_pose_change",
           "gaussian_fusion", "footup_with_mri", "read_landmarks_json", "landmarks_to_json", "SKIN_ASIS", "SKIN_PSIS",
           "SCREW_HOME_SLOPE"]

#: Soft tissue between bony landmark and skin (m): literature.md, Plug-in-Gait marker placement notes.
SKIN_ASIS, SKIN_PSIS = 0.010, 0.020
#: The knee's axial rotation per unit flexion (rad/rad) taken as one standard deviation of the tibial torsion's
#: change between the scan's knee pose and the walk's when no flexed-knee scan measures it: the screw-home
#: rotation, which the synthetic subjects draw from 0.15–0.25.
SCREW_HOME_SLOPE = 0.2


@dataclass
class MriModel:
    """MRI-derived parameters in the marker model's terms (metres; pelvis-frame coordinates are Plug-in-Gait's)."""

    hip_centre: dict = field(default_factory=dict)        # side → (3,) in the marker pelvis frame
    hip_centre_sd: dict = field(default_factory=dict)     # side → m (per coordinate)
    femur_length: dict = field(default_factory=dict)      # side → (value, sd)
    shank_length: dict = field(default_factory=dict)      # side → (value, sd)
    registration: dict = field(default_factory=dict)      # geometry check against the static trial
    side: str = "R"
    knee_coupling: dict = field(default_factory=dict)     # side → registration.KneeCoupling (flexed-knee scan)
    shank_axes: dict = field(default_factory=dict)        # side → knee/ankle centres and axes (patient axes, m)
    condyle_width: dict = field(default_factory=dict)     # side → (value, sd): the femur's width along the knee axis

    def bone_geometry(self) -> dict:
        """The scan's bones for the segments' mass properties: side → ``thigh``/``shank`` →
        :class:`~mobilebody.model.inverse_dynamics.BoneGeometry` (femur: head centre → condyle centre and the
        condylar width; shank: condyle centre → ankle centre, no width: the landmarks hold no shank width).  The
        scan's own values, not the fused ones: the fusion's other source, the markers' closure, is the kinematics'
        estimate of the joint-centre distance, biased by soft-tissue artefact, not a measure of the bone."""
        out = {}
        for s in SIDES:
            bones = {}
            if s in self.femur_length:
                width = self.condyle_width.get(s)
                bones["thigh"] = BoneGeometry(self.femur_length[s][0], None if width is None else width[0])
            if s in self.shank_length:
                bones["shank"] = BoneGeometry(self.shank_length[s][0])
            if bones:
                out[s] = bones
        return out


def mri_model(landmarks: dict[str, BoneLandmarks], static: Trial | None = None,
              parameters: PigParameters | None = None, side: str = "R", orientation: str = "RAS",
              skin_asis: float = SKIN_ASIS, skin_psis: float = SKIN_PSIS) -> MriModel:
    """Register the MRI landmarks (:func:`~mobilebody.mri.landmarks.extract_landmarks`, source frame with the
    given ``orientation``) to the marker pelvis frame.  With a ``static`` trial the registration is checked
    against its marker geometry and the disagreement enters the hip centres' σ."""
    if "pelvis" not in landmarks:
        raise MobileBodyError("MRI fusion needs the pelvis (ASIS, PSIS) to register the hip centres")
    M = orientation_matrix(orientation)
    pelvis = {k: M @ v.value for k, v in landmarks["pelvis"].landmarks.items()}
    radius = (parameters.marker_diameter / 2) if parameters is not None else 0.007
    R_bone, _ = pelvis_frame(pelvis["LASIS"], pelvis["RASIS"], 0.5 * (pelvis["LPSIS"] + pelvis["RPSIS"]))
    forward = R_bone[:, 0]
    virtual = {"LASI": pelvis["LASIS"] + (skin_asis + radius) * forward,
               "RASI": pelvis["RASIS"] + (skin_asis + radius) * forward,
               "LPSI": pelvis["LPSIS"] - (skin_psis + radius) * forward,
               "RPSI": pelvis["RPSIS"] - (skin_psis + radius) * forward}
    sacrum = 0.5 * (virtual["LPSI"] + virtual["RPSI"])
    R_v, origin_v = pelvis_frame(virtual["LASI"], virtual["RASI"], sacrum)
    width_v = float(np.linalg.norm(virtual["LASI"] - virtual["RASI"]))
    depth_v = float(np.linalg.norm(origin_v - sacrum))
    registration = {"virtual_inter_asis_m": width_v, "virtual_depth_m": depth_v}
    mismatch = 0.0
    if static is not None:
        lasi, rasi = static.marker("LASI"), static.marker("RASI")
        sac = sacrum_marker(static)
        width_m = float(np.nanmean(np.linalg.norm(lasi - rasi, axis=1)))
        depth_m = float(np.nanmean(np.linalg.norm(0.5 * (lasi + rasi) - sac, axis=1)))
        registration.update(static_inter_asis_m=width_m, static_depth_m=depth_m)
        # a width or depth disagreement of Δ shifts a hip centre by about Δ/2
        mismatch = 0.5 * float(np.hypot(width_v - width_m, depth_v - depth_m))
        registration["geometry_mismatch_m"] = 2 * mismatch
    model = MriModel(registration=registration, side=side)
    femur = landmarks.get("femur")
    for s in SIDES:
        if femur is not None and s == side:
            centre = femur.landmarks["femoral_head_centre"]
        elif s + "HJC" in landmarks["pelvis"].landmarks:
            centre = landmarks["pelvis"].landmarks[s + "HJC"]
        else:
            continue
        model.hip_centre[s] = R_v.T @ (M @ centre.value - origin_v)
        # the spines' localisation: an ASIS error moves the origin by half of it; a PSIS error δ tilts the frame
        # by δ/2 over the pelvic depth, which moves a hip centre ~2/3 of the depth away by about δ/3
        marks = landmarks["pelvis"].landmarks
        spine_sd = float(np.hypot(marks["LASIS"].uncertainty / np.sqrt(2.0), marks["LPSIS"].uncertainty / 3.0))
        model.hip_centre_sd[s] = float(np.sqrt(centre.uncertainty ** 2 + spine_sd ** 2 + mismatch ** 2))
    if femur is not None:
        L = femur.landmarks["femur_length"]
        model.femur_length[side] = (float(L.value), float(max(L.uncertainty, 1e-3)))
        if "condyle_width" in femur.landmarks:
            width = femur.landmarks["condyle_width"]
            model.condyle_width[side] = (float(width.value), float(max(width.uncertainty, 1e-3)))
        shank = landmarks.get("tibia") or landmarks.get("foot")
        if shank is not None and "ankle_centre" in shank.landmarks:
            knee = femur.landmarks["condyle_centre"]
            ankle = shank.landmarks["ankle_centre"]
            model.shank_length[side] = (float(np.linalg.norm(knee.value - ankle.value)),
                                        float(np.hypot(knee.uncertainty, ankle.uncertainty) + 1e-3))
            axis = shank.landmarks.get("ankle_axis")
            if "knee_axis" in femur.landmarks and axis is not None:
                tibia = landmarks.get("tibia")
                flexion = None
                if tibia is not None and "knee_axis" in tibia.landmarks:
                    flexion = float(_scan_frames(landmarks, side, M, "the scan's knee flexion")[4][0])
                model.shank_axes[side] = {
                    "knee_centre": M @ knee.value, "knee_axis": M @ femur.landmarks["knee_axis"].value,
                    "ankle_centre": M @ ankle.value, "ankle_axis": M @ axis.value,
                    # each axis's σ carries the segmentation's floor (landmarks.AXIS_SD_FLOOR)
                    "sd": float(np.hypot(femur.landmarks["knee_axis"].uncertainty, axis.uncertainty)),
                    "scan_knee_flexion": flexion}
    return model


def tibial_torsion(knee_centre, knee_axis, ankle_centre, ankle_axis, d_knee: float, d_ankle: float) -> float:
    """The tibial torsion as the MobileBody model holds it (rad): the angle from the knee axis to the ankle axis
    (both pointing laterally) about the tibia-marker line, which runs through the lateral knee and ankle markers
    placed at ``d_knee`` and ``d_ankle`` along the axes (eq. 28 read backwards): the model's ankle turn minus its
    knee turn (:func:`~mobilebody.kinematics.footup.footup`)."""
    knee_axis, ankle_axis = unit(np.asarray(knee_axis, float)), unit(np.asarray(ankle_axis, float))
    line = unit((knee_centre + d_knee * knee_axis) - (ankle_centre + d_ankle * ankle_axis))
    return float(angle_about(knee_axis, ankle_axis, line))


def torsion_pose_change(coupling, flexion_from: float, flexion_to: float, side: str) -> float:
    """Change (rad) of the tibial torsion between two knee flexions: the knee axis is the femur's, so the knee's
    coupled rotation (``coupling``, :class:`~mobilebody.mri.registration.KneeCoupling`) turns it against the
    tibia's ankle axis.  The turn is the femur's Y seen from the tibia about the tibia's long axis."""
    turn = femur_axis_turn(coupling, np.array([flexion_from, flexion_to]), side)
    return float(turn[0] - turn[1])


def fuse_axis_turns(turns, turns_sd, torsion: float, torsion_sd: float):
    """Knee and ankle axis turns (rad) from the markers' two turns ``turns = (k, a)`` with σ ``turns_sd`` and the
    MRI's torsion ``a − k`` with σ ``torsion_sd``: the weighted least-squares solution of the three measurements
    (Gaussian error interpolation with a constraint), and its σ per turn.  The disagreement
    ``r = torsion − (a − k)`` is shared in proportion to the variances: ``k −= σ_k² r / S``, ``a += σ_a² r / S``,
    ``S = σ_k² + σ_a² + σ_τ²``."""
    (k, a), (sd_k, sd_a) = turns, turns_sd
    S = sd_k ** 2 + sd_a ** 2 + torsion_sd ** 2
    r = torsion - (a - k)
    fused = np.array([k - sd_k ** 2 * r / S, a + sd_a ** 2 * r / S])
    sd = np.sqrt([sd_k ** 2 - sd_k ** 4 / S, sd_a ** 2 - sd_a ** 4 / S])
    return fused, sd


def fuse(mri: MriModel, motion_model: MobileBodyModel) -> dict:
    """Fused hip centres (pelvis frame), femur and tibia lengths, knee and ankle axis turns from the MRI model and
    a plain MobileBody fit's identified model (:class:`~mobilebody.kinematics.footup.MobileBodyModel`); returns
    per side the fused values, the two sources and their weights."""
    out = {}
    for s in SIDES:
        entry = {}
        leg = motion_model.legs.get(s)
        if s in mri.hip_centre and leg is not None:
            x_c = np.asarray(leg.hip.pelvis, dtype=float)
            sd_c = float(leg.hip.scatter if leg.hip.scatter is not None else 0.02)
            x, sd = gaussian_fusion(mri.hip_centre[s], mri.hip_centre_sd[s], x_c, sd_c)
            w_mri = sd_c ** 2 / (sd_c ** 2 + mri.hip_centre_sd[s] ** 2)
            entry["hip_centre"] = {"fused_m": x.tolist(), "sd_m": float(sd), "mri_m": mri.hip_centre[s].tolist(),
                                   "mri_sd_m": mri.hip_centre_sd[s], "motion_m": x_c.tolist(), "motion_sd_m": sd_c,
                                   "mri_weight": float(w_mri)}
        # a length's motion-capture σ is its fluctuation over the trial: the closure's for the femur, the
        # knee–ankle distance's for the tibia
        for name, lengths in (("femur_length", mri.femur_length), ("tibia_length", mri.shank_length)):
            if s in lengths and leg is not None:
                L_m, sd_m = lengths[s]
                L_c, scatter = (leg.femur_length, leg.closure_length_rms) if name == "femur_length" else \
                    (leg.tibia_length, leg.tibia_length_rms)
                sd_c = max(float(scatter), 1e-3)
                L, sd = gaussian_fusion(L_m, sd_m, L_c, sd_c)
                entry[name] = {"fused_m": float(L), "sd_m": float(sd), "mri_m": L_m, "mri_sd_m": sd_m,
                               "motion_m": L_c, "motion_sd_m": sd_c}
        turns = _fused_turns(mri, motion_model, s)
        if turns is not None:
            entry["axis_turns"] = turns
        if entry:
            out[s] = entry
    return out


def _fused_turns(mri: MriModel, motion_model: MobileBodyModel, side: str) -> dict | None:
    """The knee and ankle axis turns of side ``side`` fused with the MRI's tibial torsion (degrees in the
    record).  The MRI measures the torsion at the scan's knee flexion, the markers' median at the walk's median
    one; a flexed-knee scan's coupling carries it over, else the screw-home rotation over the flexion difference
    (:data:`SCREW_HOME_SLOPE`) widens its σ."""
    axes_ = mri.shank_axes.get(side)
    leg = motion_model.legs.get(side)
    if axes_ is None or leg is None or leg.axis_turns is None:
        return None
    turns = np.array([leg.axis_turns.knee, leg.axis_turns.ankle])
    turns_sd = np.asarray(leg.axis_turns.sd, dtype=float)
    torsion = tibial_torsion(axes_["knee_centre"], axes_["knee_axis"], axes_["ankle_centre"], axes_["ankle_axis"],
                             leg.d_knee, leg.d_ankle)
    walk_flexion = leg.knee_flexion_median
    coupling = mri.knee_coupling.get(side)
    scan_flexion = coupling.extended[0] if coupling is not None else axes_["scan_knee_flexion"]
    torsion_sd, change = axes_["sd"], 0.0
    if coupling is not None:
        change = torsion_pose_change(coupling, scan_flexion, walk_flexion, side)
    else:
        # an unknown scan pose counts as extended
        torsion_sd = float(np.hypot(torsion_sd, SCREW_HOME_SLOPE * abs(walk_flexion - (scan_flexion or 0.0))))
    fused, sd = fuse_axis_turns(turns, turns_sd, torsion + change, torsion_sd)
    return {"fused_deg": np.degrees(fused).tolist(), "sd_deg": np.degrees(sd).tolist(),
            "motion_deg": np.degrees(turns).tolist(), "motion_sd_deg": np.degrees(turns_sd).tolist(),
            "mri_torsion_deg": float(np.degrees(torsion)), "mri_torsion_sd_deg": float(np.degrees(torsion_sd)),
            "pose_change_deg": float(np.degrees(change)),
            "scan_knee_flexion_deg": None if scan_flexion is None else float(np.degrees(scan_flexion)),
            "walk_knee_flexion_deg": float(np.degrees(walk_flexion))}


def footup_with_mri(trial: Trial, parameters: PigParameters, mri: MriModel, *, static: Trial | None = None,
                    plain=None, **options):
    """The MobileBody model with MRI fusion: a plain fit, then the fused hip centres, femur and tibia lengths and
    knee and ankle axis turns fixed in a second fit (the lengths also place the knee by the closed chain,
    :func:`~mobilebody.kinematics.footup.chain_knee_centre`); with a flexed-knee scan (``mri.knee_coupling``)
    the femur follows the knee's coupled ab/adduction and rotation.  Returns the second fit with
    ``model.mri_fusion`` holding the sources and weights.  ``plain``: the plain fit, when already computed
    with the same options."""
    if plain is None:
        plain = footup(trial, parameters, static=static, **options)
    fused = fuse(mri, plain.model)
    hips = {s: np.asarray(v["hip_centre"]["fused_m"]) for s, v in fused.items() if "hip_centre" in v}
    lengths = {name: {s: v[name]["fused_m"] for s, v in fused.items() if name in v}
               for name in ("femur_length", "tibia_length")}
    offsets = {s: np.radians(v["axis_turns"]["fused_deg"]) - np.radians(v["axis_turns"]["motion_deg"])
               for s, v in fused.items() if "axis_turns" in v}
    result = footup(trial, parameters, static=static, hip_centres=hips, femur_lengths=lengths["femur_length"],
                    tibia_lengths=lengths["tibia_length"], knee_secondary=mri.knee_coupling or None,
                    axis_turn_offsets=offsets or None, **options)
    fusion = {"per_side": fused, "registration": mri.registration,
              "knee_coupling": {s: c.as_dict() for s, c in mri.knee_coupling.items()}}
    return replace(result, model=replace(result.model, mri_fusion=fusion))


def landmarks_to_json(landmarks: dict[str, BoneLandmarks], source: str, orientation: str) -> dict:
    """The ``landmarks.json`` document: landmark name → value in mm (axes: unit vectors), uncertainty, fit RMS."""
    bones = {}
    for bone, marks in landmarks.items():
        entries = {}
        for name, mark in marks.landmarks.items():
            scale = 1.0 if mark.kind == "axis" else 1000.0
            entry = {"kind": mark.kind, "value": (np.asarray(mark.value) * scale).tolist(),
                     "uncertainty": mark.uncertainty * (np.degrees(1.0) if mark.kind == "axis" else 1000.0),
                     "uncertainty_unit": "deg" if mark.kind == "axis" else "mm",
                     "fit_rms_mm": None if not np.isfinite(mark.rms) else mark.rms * 1000.0, "method": mark.method}
            if mark.point is not None:
                entry["point"] = (np.asarray(mark.point) * 1000.0).tolist()
            entries[name] = entry
        frame = None if marks.frame is None else {"axes_columns": np.asarray(marks.frame).tolist(),
                                                  "origin_mm": (np.asarray(marks.origin) * 1000).tolist()}
        bones[bone] = {"landmarks": entries, "frame": frame}
        if marks.extra.get("notes"):
            bones[bone]["notes"] = list(marks.extra["notes"])
    return {"source": source, "orientation": orientation, "units": "mm; axes as unit vectors; axis uncertainty in "
            "deg", "bones": bones}


def read_landmarks_json(path: str | Path) -> tuple[dict[str, BoneLandmarks], str]:
    """Landmarks written by ``mobilebody mri landmarks`` back to :class:`BoneLandmarks` (metres) and the
    source's orientation code."""
    path = Path(path)
    try:
        document = json.loads(path.read_text())
        out = {}
        for bone, content in document["bones"].items():
            marks = {}
            for name, e in content["landmarks"].items():
                scale = 1.0 if e["kind"] == "axis" else 1e-3
                sd = e["uncertainty"] * (np.radians(1.0) if e["kind"] == "axis" else 1e-3)
                rms = float("nan") if e.get("fit_rms_mm") is None else e["fit_rms_mm"] * 1e-3
                point = None if "point" not in e else np.asarray(e["point"], dtype=float) * 1e-3
                marks[name] = Landmark(e["kind"], np.asarray(e["value"], dtype=float) * scale, float(sd), rms,
                                       point, e.get("method", ""))
            frame = content.get("frame")
            out[bone] = BoneLandmarks(bone, marks, None if frame is None else np.asarray(frame["axes_columns"]),
                                      None if frame is None else np.asarray(frame["origin_mm"]) * 1e-3)
        return out, document["orientation"]
    except FileNotFoundError:
        raise InputFileError(path, "file not found") from None
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise InputFileError(path, f"not a MobileBody landmarks file ({error.__class__.__name__}: {error})") from None
