"""Vicon's and Plug-in-Gait's conventions, owned once: sides and mirroring, output names, the YXZ angle
extraction with its sign tables and their inverse, the pelvis frame, bone points, the flat-foot heel.

Both kinematic models (:mod:`~mobilebody.kinematics.pig`, :mod:`~mobilebody.kinematics.footup`), the synthetic lab
and the MRI registration speak these, so that every output carries Vicon's name with Vicon's meaning.
"""

from __future__ import annotations

import numpy as np

from ..trial import Trial
from .frames import axes, cardan_yxz_between, rot_x, rot_y, rot_z, unit, unwrap_angles

__all__ = ["SIDES", "MIRROR", "ANGLE_NAMES", "SEGMENT_POINT_NAMES", "ANGLE_SIGNS", "FOOT_BONE_ORIGIN",
           "vicon_angle", "clinical_to_rotation", "pelvis_frame", "model_markers", "sacrum_marker", "flat_heel",
           "bone_points", "leg_angles", "leg_bones", "flat_foot_pitch"]

SIDES = ("L", "R")
#: +1 for the left side, −1 for the right: mirrors lateral directions and the sign tables.
MIRROR = {"L": 1.0, "R": -1.0}
ANGLE_NAMES = tuple(f"{s}{name}" for s in SIDES for name in
                    ("PelvisAngles", "HipAngles", "KneeAngles", "AnkleAngles", "FootProgressAngles"))
SEGMENT_POINT_NAMES = ("PELO", "PELA", "PELL", "PELP") + tuple(
    f"{s}{seg}{end}" for s in SIDES for seg in ("FE", "TI", "FO", "TO") for end in "OALP")
#: Foot bone origin in the anatomical foot frame, in foot lengths (Nexus' foot mesh placement); y mirrored.
FOOT_BONE_ORIGIN = np.array([-11.0, 11.0, -120.0]) / 169.0


def model_markers(trial: Trial, names) -> dict[str, np.ndarray]:
    """The named markers of a trial (T, 3 each), all checked at once (one error naming every missing one)."""
    names = list(names)
    block = trial.marker_set(names, purpose="Plug-in-Gait")      # one copy, checks every marker at once
    return {name: block[:, j] for j, name in enumerate(names)}


def sacrum_marker(trial: Trial) -> np.ndarray:
    """SACR, else the mid-PSIS (Plug-in-Gait's pelvis)."""
    if "SACR" in trial.labels and np.isfinite(trial.markers[:, trial.labels.index("SACR"), 0]).any():
        return trial.marker("SACR")
    trial.require(["LPSI", "RPSI"], purpose="the Plug-in-Gait pelvis (SACR or LPSI and RPSI)")
    return 0.5 * (trial.marker("LPSI") + trial.marker("RPSI"))


def pelvis_frame(lasi: np.ndarray, rasi: np.ndarray, sacrum: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pelvis ``(R, origin)``: origin mid-ASIS, Y = LASI − RASI, X ⟂ Y pointing from SACR to mid-ASIS, Z = X × Y."""
    origin = 0.5 * (lasi + rasi)
    y = unit(lasi - rasi)
    back_to_front = origin - sacrum
    x = unit(back_to_front - np.einsum("...i,...i->...", back_to_front, y)[..., None] * y)
    return axes(x, y, np.cross(x, y)), origin


def vicon_angle(R_parent: np.ndarray, R_child: np.ndarray, signs, order=(0, 1, 2), flexion_offset: float = 0.0):
    """Vicon output angle: YXZ Cardan of ``R_parentᵀ R_child`` → (flexion, ab/adduction, rotation), signed."""
    e = cardan_yxz_between(R_parent, R_child)
    e = e[..., list(order)]
    e[..., 0] = e[..., 0] + flexion_offset
    return unwrap_angles(e * np.asarray(signs, dtype=float))


#: Sign tables (Vicon's clinical conventions), per side: hip, knee, ankle, pelvis, foot progression.
ANGLE_SIGNS = {
    "Hip": {"L": (-1, -1, -1), "R": (-1, 1, 1)},
    "Knee": {"L": (1, -1, -1), "R": (1, 1, 1)},
    "Ankle": {"L": (-1, -1, -1), "R": (-1, 1, 1)},
    "Pelvis": {"L": (1, 1, -1), "R": (1, -1, 1)},
    "FootProgress": {"L": (1, 1, -1), "R": (1, -1, 1)},
}


def clinical_to_rotation(clinical: np.ndarray, joint: str, side: str, order=(0, 1, 2),
                         flexion_offset: float = 0.0) -> np.ndarray:
    """Rotation ``R_parent_child`` whose Vicon output angles (Plug-in-Gait sign table) are ``clinical``.

    The inverse of Plug-in-Gait's angle extraction: undo the signs, the flexion offset and the output order,
    then compose ``R_y(y) R_x(x) R_z(z)``.
    """
    e = np.asarray(clinical, dtype=float) * np.asarray(ANGLE_SIGNS[joint][side], dtype=float)
    e = e.copy()
    e[..., 0] -= flexion_offset
    e = e[..., list(order)]       # the orders used ((0,1,2), (0,2,1)) are their own inverses
    return rot_y(e[..., 0]) @ rot_x(e[..., 1]) @ rot_z(e[..., 2])


def flat_heel(heel: np.ndarray, toe: np.ndarray, sole_delta: float) -> np.ndarray:
    """The heel lowered to the toe's height plus ``sole_delta`` (Plug-in-Gait's flat-foot option)."""
    flat = heel.copy()
    flat[..., 2] = toe[..., 2] + sole_delta
    return flat


def bone_points(points: dict, prefix: str, origin: np.ndarray, R: np.ndarray, length) -> None:
    """Vicon bone points: origin, and origin + length · (X, Y, Z) as the A(nterior), L(ateral), P(roximal) points."""
    length = np.asarray(length, dtype=float)
    points[prefix + "O"] = origin
    for end, k in zip("ALP", range(3)):
        points[prefix + end] = origin + R[..., k] * (length if length.ndim else float(length))


def flat_foot_pitch(heel: np.ndarray, toe: np.ndarray, sole_delta: float) -> float:
    """The flat-foot calibration of a static's heel → toe line (rad, about the foot's Y; NaN without frames): the
    sole flat on the floor puts the foot's long axis on the line from the toe to the heel lowered to the toe's
    height plus ``sole_delta``; the median angle from the marker line to it over the frames (Plug-in-Gait's
    StaticPlantFlex idea, for a foot whose long axis is the heel → toe line)."""
    def elevation(back):
        line = back - toe
        return np.arcsin(line[:, 2] / np.linalg.norm(line, axis=1))

    with np.errstate(invalid="ignore"):
        pitch = elevation(flat_heel(heel, toe, sole_delta)) - elevation(heel)
    return float(np.nanmedian(pitch)) if np.isfinite(pitch).any() else float("nan")


def leg_angles(progression: np.ndarray, pelvis: np.ndarray, femur: np.ndarray, knee_tibia: np.ndarray,
               ankle_tibia: np.ndarray, foot: np.ndarray, side: str) -> dict[str, np.ndarray]:
    """Vicon's five angle outputs of one side (rad, (T, 3) each) from the segment frames: pelvis and foot
    progression against the progression frame, hip, knee (femur to the knee-axis, untorsioned tibia), ankle (the
    torsioned tibia to the foot; 90° offset, output order flexion / inversion / rotation)."""
    return {side + "PelvisAngles": vicon_angle(progression, pelvis, ANGLE_SIGNS["Pelvis"][side]),
            side + "HipAngles": vicon_angle(pelvis, femur, ANGLE_SIGNS["Hip"][side]),
            side + "KneeAngles": vicon_angle(femur, knee_tibia, ANGLE_SIGNS["Knee"][side]),
            side + "AnkleAngles": vicon_angle(ankle_tibia, foot, ANGLE_SIGNS["Ankle"][side], order=(0, 2, 1),
                                              flexion_offset=np.pi / 2),
            side + "FootProgressAngles": vicon_angle(progression, foot, ANGLE_SIGNS["FootProgress"][side],
                                                     order=(0, 2, 1))}


def leg_bones(points: dict, side: str, hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, femur: np.ndarray,
              tibia: np.ndarray, foot: np.ndarray, heel: np.ndarray, toe: np.ndarray, knee_width: float,
              marker_diameter: float) -> None:
    """Vicon's bones of one leg with the lengths Nexus uses: FE from the knee centre to the hip centre, TI from
    the ankle centre (knee–ankle distance less a fifth of the knee width), FO from the foot mesh's origin (the mean
    heel–toe distance less a marker radius), TO a third of it ahead."""
    bone_points(points, side + "FE", knee, femur, np.linalg.norm(hip - knee, axis=1)[:, None])
    bone_points(points, side + "TI", ankle, tibia, np.linalg.norm(knee - ankle, axis=1)[:, None] - 0.2 * knee_width)
    foot_length = float(np.nanmean(np.linalg.norm(heel - toe, axis=1))) - marker_diameter / 2
    origin_local = foot_length * FOOT_BONE_ORIGIN * np.array([1.0, MIRROR[side], 1.0])
    foot_origin = ankle + np.einsum("tij,j->ti", foot, origin_local)
    bone_points(points, side + "FO", foot_origin, foot, foot_length)
    bone_points(points, side + "TO", foot_origin - foot[..., 2] * (foot_length / 3.0), foot, foot_length / 3.0)
