"""Inverse dynamics of the legs from segment kinematics and force plates, in Plug-in-Gait's output form.

Newton–Euler from the feet up (the kinetostatic force pass of :mod:`mobilebody.model.kinetostatics` applied to
measured segment motion): for each segment the proximal joint supplies ``F_p = m (a_c − g) − F_d`` and
``M_p = I ω̇ + ω × I ω − M_d − (p_p − c) × F_p − (p_d − c) × F_d`` (lab, about the joint centre), where the distal
load is the ground reaction at the COP for the foot and the reaction of the joint below otherwise.

Segments and mass properties follow Plug-in-Gait (Dempster): foot 1.45 % of body mass, CoM half way from the ankle
centre to the toe marker; shank 4.65 %, 43.3 % from the knee centre; thigh 10 %, 43.3 % from the hip centre; radii
of gyration 0.475, 0.302, 0.323 of the segment length about the transverse axes.

Where a scan measures a segment's bone (:class:`BoneGeometry`), the thigh's and shank's mass properties come from
the bone instead of the marker joint centres (:func:`bone_segment`): the table's mass fraction, its CoM fraction of
the bone's length, and the table's mass distribution stretched to the bone's length along the segment and, with a
bone width, to the bone's width across it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..constants import CONTACT_THRESHOLD, DEMPSTER, GRAVITY
from ..errors import MobileBodyError
from ..kinematics.frames import angular_velocity, cardan_yxz_between, time_derivatives
from ..kinematics.motion import SegmentMotion
from ..trial import Trial
from .kinetostatics import FrameState, Wrench
from .lowerbody import (
    COORDINATES,
    LowerBody,
    Segment,
    kinetostatic_inverse_dynamics,
    leg_coordinates,
)

__all__ = ["assign_plates", "leg_inverse_dynamics", "proximal_reaction", "lower_body_from_kinematics",
           "model_coordinates", "model_inverse_dynamics", "coordinate_dynamics", "free_joint_residuals",
           "ModelDynamics", "SEGMENT_PARAMETERS",
           "PigKinetics", "VICON_COMPONENTS", "BoneGeometry", "bone_segment", "REFERENCE_WIDTH_RATIO"]

#: segment → (mass fraction, CoM fraction along its reference line, radii of gyration about the CoM as fractions
#: of the reference length: sagittal, frontal, long axis). Dempster via Winter (Plug-in-Gait, used by
#: :func:`leg_inverse_dynamics`; long-axis radius √0.1 of the transverse one) and Zatsiorsky–Seluyanov by de Leva 1996
#: (thigh HJC → KJC, shank KJC → AJC, foot HEE → TOE).
SEGMENT_PARAMETERS = {
    "dempster": {name: (mass, com, (k, k, k * np.sqrt(0.1))) for name, (mass, com, k) in DEMPSTER.items()},
    "deleva_male": {"thigh": (0.1416, 0.4095, (0.329, 0.329, 0.149)), "shank": (0.0433, 0.4395, (0.251, 0.246, 0.102)),
                    "foot": (0.0137, 0.4415, (0.257, 0.245, 0.124))},
    "deleva_female": {"thigh": (0.1478, 0.3612, (0.369, 0.364, 0.162)),
                      "shank": (0.0481, 0.4352, (0.267, 0.263, 0.092)), "foot": (0.0129, 0.4014, (0.299, 0.279, 0.139))},
}

#: segment → the bone's width over its length in the adults the tables describe, for the segments whose bone a scan
#: gives a width of.  Thigh: the femur's condylar width over its head-centre → condyle-centre length.  Kanz et al.
#: (2015, Anthropologischer Anzeiger 72, Austrian femora) measure the condylar width 79.6 / 71.9 mm and the maximum
#: length 449.7 / 413.9 mm (men / women); the maximum length runs from the head's top to the distal condyles, so the
#: joint-centre length is shorter by the head's radius (half their vertical head diameter, 23.5 / 21.0 mm) and the
#: condyles' (about 21 mm, the ICL femur's ``condyle_radius``): 79.6 / 405.2 = 0.196, 71.9 / 371.9 = 0.193.
REFERENCE_WIDTH_RATIO = {"thigh": 0.195}


@dataclass(frozen=True)
class BoneGeometry:
    """A segment's bone as a scan measures it (m): ``length`` along the table's reference line (thigh: femoral head
    centre → condyle centre; shank: condyle centre → ankle centre), ``width`` across it (thigh: the condylar width
    along the knee axis; None: not measured)."""

    length: float
    width: float | None = None


def bone_segment(row: tuple, body_mass: float, bone: BoneGeometry, width_ratio: float | None = None) -> Segment:
    """Mass properties of a segment from its bone (frame at the proximal joint, z up the bone; the thigh's and
    shank's :class:`~mobilebody.model.lowerbody.Segment`).

    ``row``: the table's (mass fraction, CoM fraction, radii of gyration as fractions of the length: sagittal,
    frontal, long axis), a ``SEGMENT_PARAMETERS`` entry.  The model: the table's segment is a mass distribution
    whose second moments about the CoM along the segment axes, per squared length, are ``s = Σk²/2 − k²``
    (``k²`` the squared radii; the inverse of ``I_x = m(⟨y²⟩ + ⟨z²⟩)`` and its two permutations, exact for any
    body).  The subject's segment is that distribution stretched to the bone: along the bone by its length ``L``,
    across it by ``μ = w / (width_ratio · L)``, the bone's width against the width the table's subjects have at that
    length (``width_ratio``, :data:`REFERENCE_WIDTH_RATIO`; μ = 1 without a width).  So ``⟨z²⟩ = s_z L²``,
    ``⟨x²⟩ = s_x μ² L²``, ``⟨y²⟩ = s_y μ² L²``; the CoM lies at the table's fraction of ``L`` from the proximal
    joint, and the mass stays the table's fraction of body mass: a bone's width says little about the muscle on it,
    and no published regression of segment mass on bone width is used here.  A uniform solid cylinder stays one:
    from a cylinder's row and its diameter-to-length ratio the model gives any other cylinder's inertia exactly.
    """
    fraction, com, radii = row
    length = float(bone.length)
    if not (np.isfinite(length) and length > 0):
        raise ValueError(f"Expected a positive bone length (m), got {bone.length!r}")
    stretch = 1.0
    if bone.width is not None:
        if width_ratio is None:
            raise ValueError("a bone width needs the width-to-length ratio of the table's subjects (width_ratio)")
        if not (np.isfinite(bone.width) and bone.width > 0):
            raise ValueError(f"Expected a positive bone width (m), got {bone.width!r}")
        stretch = float(bone.width) / (width_ratio * length)
    k2 = np.asarray(radii, dtype=float) ** 2
    moments = (0.5 * k2.sum() - k2) * length ** 2 * np.array([stretch ** 2, stretch ** 2, 1.0])
    mass = fraction * body_mass
    return Segment(mass, np.array([0.0, 0.0, -com * length]), mass * (moments.sum() - moments))


#: the segments whose mass properties a :class:`BoneGeometry` can give
BONE_SEGMENTS = ("thigh", "shank")


def _side_bones(bones: Mapping | None, side: str) -> Mapping:
    """The bone geometry of side ``side`` (segment → :class:`BoneGeometry`) from ``bones`` (side → segment →
    geometry), checked."""
    if bones is None:
        return {}
    unknown = set(bones) - {"L", "R"}
    if unknown:
        raise ValueError(f"Expected bone geometry per side 'L'/'R', got {sorted(unknown)}")
    side_bones = bones.get(side) or {}
    for name, bone in side_bones.items():
        if name not in BONE_SEGMENTS:
            raise ValueError(f"no bone-geometry model for the {name!r}: only {BONE_SEGMENTS}")
        if not isinstance(bone, BoneGeometry):
            raise TypeError(f"Expected a BoneGeometry for {side} {name}, got {type(bone).__name__}")
    return side_bones


#: Vicon output label -> for Vicon's X, Y, Z: (component of our distal-axis vector, sign). Our segment axes are
#: Plug-in-Gait's (tibia/femur: X forward, Y medial-left, Z up the bone; foot: Z toe → heel, Y left); Nexus
#: reports moments as sagittal (X), frontal (Y), transverse (Z) with the left side mirrored so that a flexor,
#: abductor or internal-rotator moment has the same sign on both legs. Found by correlating each of our
#: components with each of Vicon's over btk set A and confirmed on set B (tests/test_inverse_dynamics.py).
VICON_COMPONENTS = {
    "LAnkleMoment": ((1, +1), (2, -1), (0, +1)), "RAnkleMoment": ((1, +1), (2, +1), (0, -1)),
    "LKneeMoment": ((1, -1), (0, +1), (2, +1)), "RKneeMoment": ((1, -1), (0, -1), (2, -1)),
    "LHipMoment": ((1, +1), (0, +1), (2, +1)), "RHipMoment": ((1, +1), (0, -1), (2, -1)),
    "LAnkleForce": ((0, -1), (1, +1), (2, -1)), "RAnkleForce": ((0, -1), (1, +1), (2, -1)),
    "LKneeForce": ((0, +1), (1, +1), (2, +1)), "RKneeForce": ((0, +1), (1, +1), (2, +1)),
    "LHipForce": ((0, +1), (1, +1), (2, +1)), "RHipForce": ((0, +1), (1, +1), (2, +1)),
}


@dataclass(frozen=True)
class PigKinetics:
    """Joint forces and moments (lab frame; N, N·m, proximal on distal segment) and the ground reactions used."""

    forces: dict
    forces_distal: dict
    moments: dict
    moments_distal: dict
    powers: dict
    grf: dict
    cop: dict
    assignment: list
    body_mass: float

    def vicon_outputs(self) -> dict[str, np.ndarray]:
        """The outputs under Vicon's names and sign conventions, per kilogram (SI: N/kg, N·m/kg, W/kg).

        Moments and forces are the proximal segment's action on the distal one in the distal segment's axes,
        permuted and signed as Nexus writes them (``VICON_COMPONENTS``); powers are ``M · (ω_distal − ω_proximal)``
        in the Z component, as Nexus stores them (X and Y zero).
        """
        out = {}
        for name, table in VICON_COMPONENTS.items():
            source = self.moments_distal if name.endswith("Moment") else self.forces_distal
            joint = name[:-6] if name.endswith("Moment") else name[:-5]
            values = source[joint] / self.body_mass
            out[name] = np.stack([sign * values[:, k] for k, sign in table], axis=-1)
        for joint, power in self.powers.items():
            out[joint + "Power"] = np.stack([np.zeros_like(power), np.zeros_like(power), power / self.body_mass], -1)
        return out


def assign_plates(trial: Trial, plates, threshold: float = CONTACT_THRESHOLD, reach: float = 0.25) -> tuple[dict, dict, list]:
    """Ground reaction force and COP of each foot (T, 3) from the plates at the marker rate.

    Each loaded interval of a plate goes to the foot whose heel–toe midpoint is nearest the COP (within
    ``reach``); a foot loaded on two plates at once is reported (straddling), and the two wrenches are added.
    """
    T = trial.n_frames
    grf = {s: np.zeros((T, 3)) for s in "LR"}
    moment = {s: np.zeros((T, 3)) for s in "LR"}        # about the lab origin
    on = {s: np.zeros(T, int) for s in "LR"}
    height = {s: np.zeros(T) for s in "LR"}           # surface height of the loaded plate(s)
    report = []
    feet = {s: 0.5 * (trial.marker(s + "HEE") + trial.marker(s + "TOE")) for s in "LR"}
    for p in range(plates.n_plates):
        loaded = np.nan_to_num(plates.vertical_force[:, p]) > threshold
        edges = np.flatnonzero(np.diff(np.concatenate([[0], loaded.astype(int), [0]])))
        for start, stop in zip(edges[0::2], edges[1::2]):
            window = slice(start, stop)
            cop = plates.cop[window, p]
            distance = {s: np.nanmean(np.linalg.norm(feet[s][window, :2] - cop[:, :2], axis=1)) for s in "LR"}
            side = min(distance, key=distance.get)
            if not np.isfinite(distance[side]) or distance[side] > reach:
                report.append(f"plate {p + 1}: load at frames {start + trial.first_frame}-{stop - 1 + trial.first_frame}"
                              " not under a foot; ignored")
                continue
            F = plates.force[window, p]
            M = plates.moment[window, p] + np.cross(plates.centre[p], F)      # about the lab origin
            grf[side][window] += F
            moment[side][window] += M
            on[side][window] += 1
            height[side][window] += plates.centre[p, 2]
            report.append(f"plate {p + 1}: {side} foot, frames {start + trial.first_frame}-{stop - 1 + trial.first_frame}")
    cops = {}
    for s in "LR":
        if (on[s] > 1).any():
            report.append(f"{s} foot on two plates at frames {np.flatnonzero(on[s] > 1)[[0, -1]] + trial.first_frame}")
        F, M = grf[s], moment[s]
        h = height[s] / np.maximum(on[s], 1)
        with np.errstate(invalid="ignore", divide="ignore"):      # M = p × F + free moment along z, p on z = h
            cop = np.stack([(h * F[:, 0] - M[:, 1]) / F[:, 2], (M[:, 0] + h * F[:, 1]) / F[:, 2], h], axis=-1)
        cop[on[s] == 0] = np.nan
        cops[s] = cop
        # keep the moment as a free moment about the COP (vertical)
        moment[s] = np.where(on[s][:, None] > 0, M - np.cross(np.nan_to_num(cop), F), 0.0)
    return {"force": grf, "free_moment": moment, "active": on}, cops, report


def proximal_reaction(m, I_lab, com, a, w, dw, centre, F_d, M_d, p_d) -> tuple[np.ndarray, np.ndarray]:
    """Force and moment (about ``centre``) the proximal joint applies to a segment, Newton–Euler in the lab.

    ``F_d``, ``M_d`` act on the segment at ``p_d`` (the ground reaction at the COP, or the joint below's
    reaction); all arrays (T, 3), ``I_lab`` (T, 3, 3) about the CoM ``com``.
    """
    F_p = m * (a - GRAVITY) - F_d
    Iw = np.einsum("tij,tj->ti", I_lab, w)
    M_p = (np.einsum("tij,tj->ti", I_lab, dw) + np.cross(w, Iw) - M_d
           - np.cross(centre - com, F_p) - np.cross(p_d - com, F_d))
    return F_p, M_p


def _interior(x: np.ndarray) -> np.ndarray:
    """Second derivatives with the two samples at each end set to NaN: there the twice-applied difference is
    one-sided and amplifies marker noise (Nexus leaves its kinetics undefined at the ends too)."""
    x = np.array(x, dtype=float)
    x[:2] = np.nan
    x[-2:] = np.nan
    return x


def leg_inverse_dynamics(trial: Trial, result, body_mass: float, plates=None,
                         motion: SegmentMotion | None = None, bones: Mapping | None = None) -> PigKinetics:
    """Joint forces, moments and powers of both legs from a Plug-in-Gait (or MobileBody) kinematic result.

    ``motion``: the result's velocities and accelerations (:func:`mobilebody.kinematics.motion.transmit_motion`,
    from the smoother's marker derivatives, with ``LTOE``/``RTOE``); without it the joint centres and frames are
    differentiated over time by central differences (on unfiltered markers, as Nexus's stored ones).
    ``bones``: side → segment (``thigh``, ``shank``) → :class:`BoneGeometry` of a scan; those segments take their
    mass properties from the bone (:func:`bone_segment`, Dempster's row), the others Plug-in-Gait's."""
    if plates is None:
        plates = trial.force_plates_at_marker_rate()
    if plates is None:
        raise MobileBodyError(f"{trial.source}: no force plates: inverse dynamics needs ground reactions")
    ground, cops, report = assign_plates(trial, plates)
    rate = trial.rate
    forces, forces_distal, moments, moments_distal, powers = {}, {}, {}, {}, {}
    for s in "LR":
        side_bones = _side_bones(bones, s)
        hjc, kjc, ajc = (result.joint_centres[s + n] for n in ("HJC", "KJC", "AJC"))
        toe = trial.marker(s + "TOE")
        segments = (("foot", ajc, toe, f"{s} foot", "Ankle", ajc),
                    ("shank", kjc, ajc, f"{s} tibia", "Knee", kjc),
                    ("thigh", hjc, kjc, f"{s} femur", "Hip", hjc))
        F_d = ground["force"][s]
        M_d = ground["free_moment"][s]
        p_d = np.where(np.isfinite(cops[s]), cops[s], ajc)
        omega = {}
        for name, proximal, distal, frame, joint, centre in segments:
            R = result.frames[frame]
            m, com_frac, I_local = _pig_mass_properties(name, np.linalg.norm(distal - proximal, axis=1), body_mass,
                                                        side_bones.get(name))
            c = proximal + com_frac * (distal - proximal)
            if motion is None:
                a = _interior(time_derivatives(c, 1.0 / rate)[1])
                w, dw = angular_velocity(R, 1.0 / rate)
                dw = _interior(dw)
            else:
                a = _com_acceleration(motion, s, name, com_frac)
                w, dw = motion.angular_velocity[frame], motion.angular_acceleration[frame]
            omega[name] = w
            F_p, M_p = proximal_reaction(m, R @ I_local @ np.swapaxes(R, 1, 2), c, a, w, dw, centre, F_d, M_d, p_d)
            forces[s + joint] = F_p
            forces_distal[s + joint] = np.einsum("tji,tj->ti", R, F_p)
            moments[s + joint] = M_p
            moments_distal[s + joint] = np.einsum("tji,tj->ti", R, M_p)
            F_d, M_d, p_d = -F_p, -M_p, centre
        # joint power: moment · (ω_distal − ω_proximal) (the proximal segment of the hip is the pelvis)
        w_pelvis = angular_velocity(result.frames["pelvis"], 1.0 / rate)[0] if motion is None \
            else motion.angular_velocity["pelvis"]
        for joint, distal, proximal in (("Ankle", omega["foot"], omega["shank"]), ("Knee", omega["shank"], omega["thigh"]),
                                        ("Hip", omega["thigh"], w_pelvis)):
            powers[s + joint] = np.einsum("ti,ti->t", moments[s + joint], distal - proximal)
    return PigKinetics(forces, forces_distal, moments, moments_distal, powers, ground["force"], cops, report, body_mass)


def _pig_mass_properties(name: str, length: np.ndarray, body_mass: float,
                         bone: BoneGeometry | None) -> tuple[float, float, np.ndarray]:
    """Mass, CoM fraction of the reference line and inertia (T, 3, 3) about the CoM in Plug-in-Gait's segment
    axes (Z along the bone) of segment ``name`` with reference-line lengths ``length`` (T,): Dempster's fractions
    of the per-frame length, or with a ``bone`` :func:`bone_segment`'s — its CoM fraction of the bone's length
    carried to the line's mean length over the trial, so that the CoM's acceleration stays linear in the line's
    ends' (:func:`_com_acceleration`)."""
    row = SEGMENT_PARAMETERS["dempster"][name]
    if bone is None:
        frac, com_frac, radii = row
        m = frac * body_mass
        I_local = m * (np.asarray(radii)[None, :] * length[:, None]) ** 2      # PiG axes: Z along the bone
        return m, com_frac, I_local[:, :, None] * np.eye(3)
    segment = bone_segment(row, body_mass, bone, REFERENCE_WIDTH_RATIO.get(name))
    com_frac = -float(segment.com[2]) / float(np.nanmean(length))
    return segment.mass, com_frac, np.broadcast_to(np.diag(segment.inertia), (len(length), 3, 3))


#: segment → (proximal, distal) points of its reference line, whose accelerations give the CoM's
_SEGMENT_ENDS = {"foot": ("AJC", "TOE"), "shank": ("KJC", "AJC"), "thigh": ("HJC", "KJC")}


def _com_acceleration(motion: SegmentMotion, side: str, segment: str, com_frac: float) -> np.ndarray:
    """The CoM acceleration, linear in those of the segment's reference points."""
    proximal, distal = (motion.acceleration[side + n] for n in _SEGMENT_ENDS[segment])
    return proximal + com_frac * (distal - proximal)


# ------------------------------------------------------------------ the 24-DOF model on measured motion (eq. 24)
#: the Plug-in-Gait foot frame (X up, Y left, Z toe → heel) turned to the model's (X forward, Y left, Z up)
FOOT_TO_MODEL = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def _segment_frames(result, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (result.frames[f"{side} femur"], result.frames[f"{side} tibia"],
            result.frames[f"{side} foot"] @ FOOT_TO_MODEL)


def lower_body_from_kinematics(trial: Trial, result, body_mass: float, masses: str = "dempster",
                               bones: Mapping | None = None):
    """The 24-DOF model (:class:`~mobilebody.model.lowerbody.LowerBody`) with the subject's identified geometry:
    hip centres in the pelvis frame (pelvis origin at the mid hip centre), femur and tibia lengths and the foot's
    CoM averaged over the trial, mass properties from ``SEGMENT_PARAMETERS[masses]``; head-arms-trunk carried by
    the pelvis segment (CoM 0.36 leg lengths above the hip centres, an approximation that only the free-joint
    residuals see).  ``bones``: side → segment (``thigh``, ``shank``) → :class:`BoneGeometry` of a scan; those
    segments take their mass properties from the bone (:func:`bone_segment`), while the joint chain keeps the
    kinematics' lengths."""
    if masses not in SEGMENT_PARAMETERS:
        raise ValueError(f"Expected `masses` in {sorted(SEGMENT_PARAMETERS)}, got {masses!r}")
    table = SEGMENT_PARAMETERS[masses]
    R_pelvis = result.frames["pelvis"]
    origin = 0.5 * (result.joint_centres["LHJC"] + result.joint_centres["RHJC"])
    hip, femur_length, tibia_length, thighs, shanks, feet = [], [], [], [], [], []

    def segment(name, length, com_local, bone=None):
        if bone is not None:
            return bone_segment(table[name], body_mass, bone, REFERENCE_WIDTH_RATIO.get(name))
        fraction, _, radii = table[name]
        m = fraction * body_mass
        inertia = m * (np.asarray(radii) * length) ** 2
        if name == "foot":     # the foot's long axis is the model's X
            inertia = inertia[[2, 0, 1]]
        return Segment(m, com_local, inertia)

    for s in "LR":
        side_bones = _side_bones(bones, s)
        hjc, kjc, ajc = (result.joint_centres[s + n] for n in ("HJC", "KJC", "AJC"))
        R_femur, R_tibia, R_foot = _segment_frames(result, s)
        hip.append(np.nanmean(np.einsum("tji,tj->ti", R_pelvis, hjc - origin), axis=0))
        L_f = float(np.nanmean(np.linalg.norm(hjc - kjc, axis=1)))
        L_t = float(np.nanmean(np.linalg.norm(kjc - ajc, axis=1)))
        femur_length.append(L_f)
        tibia_length.append(L_t)
        thighs.append(segment("thigh", L_f, np.array([0.0, 0.0, -table["thigh"][1] * L_f]), side_bones.get("thigh")))
        shanks.append(segment("shank", L_t, np.array([0.0, 0.0, -table["shank"][1] * L_t]), side_bones.get("shank")))
        heel, toe = trial.marker(s + "HEE"), trial.marker(s + "TOE")
        start = ajc if masses == "dempster" else heel
        com = start + table["foot"][1] * (toe - start)
        feet.append(segment("foot", float(np.nanmean(np.linalg.norm(toe - start, axis=1))),
                            np.nanmean(np.einsum("tji,tj->ti", R_foot, com - ajc), axis=0)))
    hat = body_mass - sum(x.mass for x in thighs + shanks + feet)
    height = 0.36 * (np.mean(femur_length) + np.mean(tibia_length))
    pelvis = Segment(hat, np.array([0.0, 0.0, height]), hat * np.array([0.18, 0.17, 0.08]) ** 2)
    return LowerBody(pelvis, tuple(thighs), tuple(shanks), tuple(feet), np.array(hip), tuple(femur_length),
                     tuple(tibia_length))


def _zxy(R: np.ndarray) -> np.ndarray:
    """Angles (z, x, y) with ``R = R_z R_x R_y`` (the pelvis free joint's order)."""
    x = np.arcsin(np.clip(R[:, 2, 1], -1.0, 1.0))
    return np.stack([np.arctan2(-R[:, 0, 1], R[:, 1, 1]), x, np.arctan2(-R[:, 2, 0], R[:, 2, 2])], axis=-1)


def model_coordinates(result) -> np.ndarray:
    """Generalised coordinates q (T, 24) of the 24-DOF model that reproduce the measured segment orientations
    (pelvis position at the mid hip centre; Bryant angles y, x, z of hip, knee and ankle), unwrapped in time."""
    R_pelvis = result.frames["pelvis"]
    origin = 0.5 * (result.joint_centres["LHJC"] + result.joint_centres["RHJC"])
    columns = [origin, _zxy(R_pelvis)]
    for s in "LR":
        R_femur, R_tibia, R_foot = _segment_frames(result, s)
        for parent, child in ((R_pelvis, R_femur), (R_femur, R_tibia), (R_tibia, R_foot)):
            columns.append(cardan_yxz_between(parent, child))
    q = np.concatenate(columns, axis=1)
    finite = np.isfinite(q).all(axis=1)
    q[finite, 3:] = np.unwrap(q[finite, 3:], axis=0)
    return q


@dataclass(frozen=True)
class ModelDynamics:
    """Residual forces of eq. 24 on measured motion: ``Q = M q̈ + h − Q_ext`` (T, 24), named as ``COORDINATES``
    (N for the pelvis translations, N·m otherwise). The first six are the free-joint residuals — zero for a
    consistent model and measurement; the rest are the joint torques about the Bryant axes."""

    body: object
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    residuals: np.ndarray

    def __getitem__(self, name: str) -> np.ndarray:
        return self.residuals[:, COORDINATES.index(name)]


def model_inverse_dynamics(trial: Trial, result, body_mass: float, plates=None, masses: str = "dempster",
                           body=None, q: np.ndarray | None = None, bones: Mapping | None = None) -> ModelDynamics:
    """Inverse dynamics of the 24-DOF model (eq. 24) driven by the measured motion (or coordinates ``q`` (T, 24)
    in its place) and the force plates; ``bones`` as :func:`lower_body_from_kinematics`'s (unused with ``body``)."""
    if plates is None:
        plates = trial.force_plates_at_marker_rate()
    if plates is None:
        raise MobileBodyError(f"{trial.source}: no force plates: inverse dynamics needs ground reactions")
    body = body or lower_body_from_kinematics(trial, result, body_mass, masses, bones)
    ground, cops, _ = assign_plates(trial, plates)
    return coordinate_dynamics(body, model_coordinates(result) if q is None else q, trial.rate, ground, cops)


def coordinate_dynamics(body, q: np.ndarray, rate: float, ground: dict, cops: dict) -> ModelDynamics:
    """Eq. 24 for coordinates ``q`` (T, 24) sampled at ``rate`` Hz with the feet's ground reactions (``ground`` and
    ``cops`` of :func:`assign_plates`, lab frame): each foot's load moved from its centre of pressure, which stays
    where the plate measured it, to the model's ankle."""
    qd, qdd = time_derivatives(q, 1.0 / rate)
    qdd = _interior(qdd)
    return ModelDynamics(body, q, qd, qdd, _eq24(body, q, qd, qdd, ground, cops))


def free_joint_residuals(body, qs: np.ndarray, rate: float, ground: dict, cops: dict) -> np.ndarray:
    """The free joint's residuals (N, T, 6) of :func:`coordinate_dynamics` for N trajectories ``qs`` (N, T, 24)
    of one trial (the same ground reactions), all frames of all of them in one pass (a residual reduction's
    finite differences: equal to one call per trajectory)."""
    N, T = qs.shape[:2]
    qd, qdd = time_derivatives(qs.transpose(1, 0, 2), 1.0 / rate)
    qdd = _interior(qdd)

    def frames(x):
        return x.transpose(1, 0, 2).reshape(N * T, -1)

    def tiled(part: dict) -> dict:
        return {s: np.tile(part[s], (N, 1)) for s in "LR"}

    stacked_ground = {"force": tiled(ground["force"]), "free_moment": tiled(ground["free_moment"])}
    residuals = _eq24(body, qs.reshape(N * T, -1), frames(qd), frames(qdd), stacked_ground, tiled(cops))
    return residuals[:, :6].reshape(N, T, 6)


def _eq24(body, q, qd, qdd, ground: dict, cops: dict) -> np.ndarray:
    """Eq. 24's residuals (T, 24) with each foot's plate load moved from its centre of pressure to the ankle."""
    T = q.shape[0]
    pelvis = body.pelvis_chain().motion(FrameState.at_rest(T), q[:, :6], qd[:, :6], qdd[:, :6])[-1]
    loads = {}
    for i, s in enumerate("LR"):
        cols = leg_coordinates(i)
        ankle = body.leg_chain(i).motion(pelvis, q[:, cols], qd[:, cols], qdd[:, cols])[-1].r
        F = ground["force"][s]
        cop = np.where(np.isfinite(cops[s]), cops[s], ankle)
        loads[i] = Wrench(F, ground["free_moment"][s] + np.cross(cop - ankle, F))
    return kinetostatic_inverse_dynamics(body, q, qd, qdd, loads)
