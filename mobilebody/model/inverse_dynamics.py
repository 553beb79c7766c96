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

from ..errors import MobileBodyError
from ..kinematics.frames import angular_velocity, time_derivatives
from ..trial import Trial

__all__ = ["assign_plates", "leg_inverse_dynamics", "proximal_reaction", "PigKinetics", "DEMPSTER_PIG", "VICON_COMPONENTS"]

GRAVITY = np.array([0.0, 0.0, -9.81])
#: segment: (mass fraction, CoM fraction from the proximal end, radius of gyration fraction)
DEMPSTER_PIG = {"foot": (0.0145, 0.5, 0.475), "shank": (0.0465, 0.433, 0.302), "thigh": (0.100, 0.433, 0.323)}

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


def assign_plates(trial: Trial, plates, threshold: float = 20.0, reach: float = 0.25) -> tuple[dict, dict, list]:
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


def leg_inverse_dynamics(trial: Trial, result, body_mass: float, plates=None) -> PigKinetics:
    """Joint forces, moments and powers of both legs from a Plug-in-Gait (or MobileBody) kinematic result."""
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
        segments = (("foot", ajc, toe, result.frames[f"{s} foot"], "Ankle", ajc),
                    ("shank", kjc, ajc, result.frames[f"{s} tibia"], "Knee", kjc),
                    ("thigh", hjc, kjc, result.frames[f"{s} femur"], "Hip", hjc))
        F_d = ground["force"][s]
        M_d = ground["free_moment"][s]
        p_d = np.where(np.isfinite(cops[s]), cops[s], ajc)
        omega = {}
        for name, proximal, distal, R, joint, centre in segments:
            frac, com_frac, k = DEMPSTER_PIG[name]
            m = frac * body_mass
            length = np.linalg.norm(distal - proximal, axis=1)
            c = proximal + com_frac * (distal - proximal)
            _, a = time_derivatives(c, 1.0 / rate)
            w, dw = angular_velocity(R, 1.0 / rate)
            omega[name] = w
            I_local = np.zeros((len(length), 3, 3))
            I_local[:, 0, 0] = I_local[:, 1, 1] = m * (k * length) ** 2
            I_local[:, 2, 2] = 0.1 * m * (k * length) ** 2
            F_p, M_p = proximal_reaction(m, R @ I_local @ np.swapaxes(R, 1, 2), c, a, w, dw, centre, F_d, M_d, p_d)
            forces[s + joint] = F_p
            forces_distal[s + joint] = np.einsum("tji,tj->ti", R, F_p)
            moments[s + joint] = M_p
            moments_distal[s + joint] = np.einsum("tji,tj->ti", R, M_p)
            F_d, M_d, p_d = -F_p, -M_p, centre
        # joint power: moment · (ω_distal − ω_proximal) (the proximal segment of the hip is the pelvis)
        w_pelvis, _ = angular_velocity(result.frames["pelvis"], 1.0 / rate)
        for joint, distal, proximal in (("Ankle", omega["foot"], omega["shank"]), ("Knee", omega["shank"], omega["thigh"]),
                                        ("Hip", omega["thigh"], w_pelvis)):
            powers[s + joint] = np.einsum("ti,ti->t", moments[s + joint], distal - proximal)
    return PigKinetics(forces, forces_distal, moments, moments_distal, powers, ground["force"], cops, report, body_mass)
