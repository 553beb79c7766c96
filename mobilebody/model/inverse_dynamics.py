"""Inverse dynamics of the legs from segment kinematics and force plates, in Plug-in-Gait's output form.

Newton–Euler from the feet up (the kinetostatic force pass of :mod:`mobilebody.model.kinetostatics` applied to
measured segment motion): for each segment the proximal joint supplies ``F_p = m (a_c − g) − F_d`` and
``M_p = I ω̇ + ω × I ω − M_d − (p_p − c) × F_p − (p_d − c) × F_d`` (lab, about the joint centre), where the distal
load is the ground reaction at the COP for the foot and the reaction of the joint below otherwise.

Segments and mass properties follow Plug-in-Gait (Dempster): foot 1.45 % of body mass, CoM half way from the ankle
centre to the toe marker; shank 4.65 %, 43.3 % from the knee centre; thigh 10 %, 43.3 % from the hip centre; radii
of gyration 0.475, 0.302, 0.323 of the segment length about the transverse axes.
"""

from __future__ import annotations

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
           "model_coordinates", "model_inverse_dynamics", "coordinate_dynamics", "ModelDynamics", "SEGMENT_PARAMETERS",
           "PigKinetics", "VICON_COMPONENTS"]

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
                         motion: SegmentMotion | None = None) -> PigKinetics:
    """Joint forces, moments and powers of both legs from a Plug-in-Gait (or MobileBody) kinematic result.

    ``motion``: the result's velocities and accelerations (:func:`mobilebody.kinematics.motion.transmit_motion`,
    from the smoother's marker derivatives, with ``LTOE``/``RTOE``); without it the joint centres and frames are
    differentiated over time by central differences (on unfiltered markers, as Nexus's stored ones)."""
    if plates is None:
        plates = trial.force_plates_at_marker_rate()
    if plates is None:
        raise MobileBodyError(f"{trial.source}: no force plates: inverse dynamics needs ground reactions")
    ground, cops, report = assign_plates(trial, plates)
    rate = trial.rate
    forces, forces_distal, moments, moments_distal, powers = {}, {}, {}, {}, {}
    for s in "LR":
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
            frac, com_frac, radii = SEGMENT_PARAMETERS["dempster"][name]
            m = frac * body_mass
            length = np.linalg.norm(distal - proximal, axis=1)
            c = proximal + com_frac * (distal - proximal)
            if motion is None:
                a = _interior(time_derivatives(c, 1.0 / rate)[1])
                w, dw = angular_velocity(R, 1.0 / rate)
                dw = _interior(dw)
            else:
                a = _com_acceleration(motion, s, name, com_frac)
                w, dw = motion.angular_velocity[frame], motion.angular_acceleration[frame]
            omega[name] = w
            I_local = m * (np.asarray(radii)[None, :] * length[:, None]) ** 2      # PiG axes: Z along the bone
            I_local = I_local[:, :, None] * np.eye(3)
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


def lower_body_from_kinematics(trial: Trial, result, body_mass: float, masses: str = "dempster"):
    """The 24-DOF model (:class:`~mobilebody.model.lowerbody.LowerBody`) with the subject's identified geometry:
    hip centres in the pelvis frame (pelvis origin at the mid hip centre), femur and tibia lengths and the foot's
    CoM averaged over the trial, mass properties from ``SEGMENT_PARAMETERS[masses]``; head-arms-trunk carried by
    the pelvis segment (CoM 0.36 leg lengths above the hip centres, an approximation that only the free-joint
    residuals see)."""
    if masses not in SEGMENT_PARAMETERS:
        raise ValueError(f"Expected `masses` in {sorted(SEGMENT_PARAMETERS)}, got {masses!r}")
    table = SEGMENT_PARAMETERS[masses]
    R_pelvis = result.frames["pelvis"]
    origin = 0.5 * (result.joint_centres["LHJC"] + result.joint_centres["RHJC"])
    hip, femur_length, tibia_length, thighs, shanks, feet = [], [], [], [], [], []

    def segment(name, length, com_local):
        fraction, _, radii = table[name]
        m = fraction * body_mass
        inertia = m * (np.asarray(radii) * length) ** 2
        if name == "foot":     # the foot's long axis is the model's X
            inertia = inertia[[2, 0, 1]]
        return Segment(m, com_local, inertia)

    for s in "LR":
        hjc, kjc, ajc = (result.joint_centres[s + n] for n in ("HJC", "KJC", "AJC"))
        R_femur, R_tibia, R_foot = _segment_frames(result, s)
        hip.append(np.nanmean(np.einsum("tji,tj->ti", R_pelvis, hjc - origin), axis=0))
        L_f = float(np.nanmean(np.linalg.norm(hjc - kjc, axis=1)))
        L_t = float(np.nanmean(np.linalg.norm(kjc - ajc, axis=1)))
        femur_length.append(L_f)
        tibia_length.append(L_t)
        thighs.append(segment("thigh", L_f, np.array([0.0, 0.0, -table["thigh"][1] * L_f])))
        shanks.append(segment("shank", L_t, np.array([0.0, 0.0, -table["shank"][1] * L_t])))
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
                           body=None, q: np.ndarray | None = None) -> ModelDynamics:
    """Inverse dynamics of the 24-DOF model (eq. 24) driven by the measured motion (or coordinates ``q`` (T, 24)
    in its place) and the force plates."""
    if plates is None:
        plates = trial.force_plates_at_marker_rate()
    if plates is None:
        raise MobileBodyError(f"{trial.source}: no force plates: inverse dynamics needs ground reactions")
    body = body or lower_body_from_kinematics(trial, result, body_mass, masses)
    ground, cops, _ = assign_plates(trial, plates)
    return coordinate_dynamics(body, model_coordinates(result) if q is None else q, trial.rate, ground, cops)


def coordinate_dynamics(body, q: np.ndarray, rate: float, ground: dict, cops: dict) -> ModelDynamics:
    """Eq. 24 for coordinates ``q`` (T, 24) sampled at ``rate`` Hz with the feet's ground reactions (``ground`` and
    ``cops`` of :func:`assign_plates`, lab frame): each foot's load moved from its centre of pressure, which stays
    where the plate measured it, to the model's ankle."""
    qd, qdd = time_derivatives(q, 1.0 / rate)
    qdd = _interior(qdd)
    T = q.shape[0]
    pelvis = body.pelvis_chain().motion(FrameState.at_rest(T), q[:, :6], qd[:, :6], qdd[:, :6])[-1]
    loads = {}
    for i, s in enumerate("LR"):
        cols = leg_coordinates(i)
        ankle = body.leg_chain(i).motion(pelvis, q[:, cols], qd[:, cols], qdd[:, cols])[-1].r
        F = ground["force"][s]
        cop = np.where(np.isfinite(cops[s]), cops[s], ankle)
        loads[i] = Wrench(F, ground["free_moment"][s] + np.cross(cop - ankle, F))
    return ModelDynamics(body, q, qd, qdd, kinetostatic_inverse_dynamics(body, q, qd, qdd, loads))
