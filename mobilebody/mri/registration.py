"""Rigid registration of bone surfaces, and the knee's coupled secondary motion from an extended and a flexed scan.

A hinge knee (the MobileBody model, paper §3.3) outputs no knee ab/adduction and no rotation, while a real knee
couples both to flexion (the tibia rotates internally as the knee flexes; literature.md: 11.5° IE and 3.7° AA of
range in walking).  One static MRI cannot show that coupling; two scans of the same knee, extended and flexed
(a routine flexed-knee protocol), can: each bone of the flexed scan is registered rigidly onto its extended
self (iterative closest points), and the tibia's motion relative to the femur between the scans gives the
change of ab/adduction and rotation per degree of flexion.  The extended scan's anatomical frames give the
angles at its pose: ab/adduction between the mechanical axes (head → condyle centre, condyle centre → ankle
centre), rotation between the femoral condyle axis and the tibial plateau axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..errors import MobileBodyError
from ..kinematics.conventions import ANGLE_SIGNS, vicon_angle
from ..kinematics.frames import axes, unit
from .landmarks import BoneLandmarks, femur_landmarks, orientation_matrix
from .shapes import principal_axis

__all__ = ["rigid_transform", "rotation_between", "RigidFit", "icp", "KneeCoupling", "knee_coupling", "bone_poses"]


def rigid_transform(source: np.ndarray, target: np.ndarray, *, scale: bool = False):
    """Least-squares ``target ≈ s R source + t`` (Umeyama 1991) for matched points (N, 3); ``s = 1`` unless
    ``scale``.  Returns ``(s, R, t)``."""
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    A, B = source - mu_s, target - mu_t
    U, S, Vt = np.linalg.svd(B.T @ A)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / (A ** 2).sum()) if scale else 1.0
    return s, R, mu_t - s * R @ mu_s


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking the direction ``a`` onto ``b`` (Rodrigues; not for opposite directions)."""
    a, b = unit(a), unit(b)
    v, c = np.cross(a, b), float(a @ b)
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


@dataclass(frozen=True)
class RigidFit:
    """``R``, ``t`` map the source surface onto the target; ``rms`` over the kept (closest) pairs, m."""

    R: np.ndarray
    t: np.ndarray
    rms: float
    keep: float
    iterations: int


def icp(source: np.ndarray, target: np.ndarray, R0: np.ndarray | None = None, t0: np.ndarray | None = None, *,
        iterations: int = 80, keep: float = 0.8, tolerance: float = 1e-7) -> RigidFit:
    """Trimmed iterative closest points (Besl & McKay 1992; Chetverikov 2002): each round pairs every source point
    with its nearest target point, keeps the closest ``keep`` fraction (parts one scan has and the other lacks:
    field of view, segmentation leaks) and solves the rigid fit of those pairs."""
    source, target = np.asarray(source, dtype=float), np.asarray(target, dtype=float)
    if len(source) < 20 or len(target) < 20:
        raise MobileBodyError(f"surface registration needs at least 20 points per surface "
                              f"(got {len(source)} and {len(target)})")
    R = np.eye(3) if R0 is None else np.asarray(R0, dtype=float)
    t = np.zeros(3) if t0 is None else np.asarray(t0, dtype=float)
    tree = cKDTree(target)
    previous = np.inf
    for n in range(1, iterations + 1):
        distance, index = tree.query(source @ R.T + t)
        kept = distance <= np.quantile(distance, keep)
        _, R, t = rigid_transform(source[kept], target[index[kept]])
        rms = float(np.sqrt(np.mean(distance[kept] ** 2)))
        if previous - rms < tolerance:
            break
        previous = rms
    return RigidFit(R, t, rms, float(keep), n)


@dataclass
class KneeCoupling:
    """The knee's angles at the two scans (Plug-in-Gait's flexion, ab/adduction, rotation, rad) and the secondary
    angles' change per unit flexion between them."""

    side: str
    extended: np.ndarray                       # (3,) angles at the extended scan
    flexed: np.ndarray                         # (3,) angles at the flexed scan
    slope: np.ndarray                          # (2,) d(ab/adduction)/d(flexion), d(rotation)/d(flexion)
    registration_rms_m: dict = field(default_factory=dict)

    def __call__(self, flexion: np.ndarray) -> np.ndarray:
        """Ab/adduction and rotation (T, 2) at the given knee flexion (T,), rad: the line through the scans
        (``footup(..., knee_secondary={side: coupling})``)."""
        return self.extended[1:] + (np.asarray(flexion)[..., None] - self.extended[0]) * self.slope

    def as_dict(self) -> dict:
        return {"side": self.side, "extended_deg": np.degrees(self.extended).tolist(),
                "flexed_deg": np.degrees(self.flexed).tolist(), "slope_deg_per_deg": self.slope.tolist(),
                "registration_rms_m": self.registration_rms_m}


def _knee_frames(femur: BoneLandmarks, tibia: BoneLandmarks, ankle_centre: np.ndarray, side: str, M: np.ndarray):
    """Plug-in-Gait-like femur and tibia frames (patient axes) from extended-scan landmarks: femur Z head ←
    condyle centre, Y the condyle axis; tibia Z condyle centre ← ankle centre, Y the plateau axis (left)."""
    left = 1.0 if side == "L" else -1.0                              # lateral-pointing axes → Plug-in-Gait Y
    head = M @ femur.landmarks["femoral_head_centre"].value
    knee = M @ femur.landmarks["condyle_centre"].value
    frames = []
    for z_from, z_to, lateral in ((knee, head, femur.landmarks["knee_axis"].value),
                                  (M @ ankle_centre, knee, tibia.landmarks["knee_axis"].value)):
        z = unit(z_to - z_from)
        y = left * (M @ lateral)
        y = unit(y - (y @ z) * z)
        frames.append(axes(np.cross(y, z)[None], y[None], z[None])[0])
    return frames[0], frames[1], knee


def _scan_frames(landmarks: dict[str, BoneLandmarks], side: str, M: np.ndarray, what: str):
    """A scan's femur and tibia frames (:func:`_knee_frames`), condyle and ankle centres (patient axes) and the
    knee's angles (flexion, ab/adduction, rotation, rad) between the frames; ``what`` names the caller in the
    errors for missing landmarks."""
    if "femur" not in landmarks or "tibia" not in landmarks:
        raise MobileBodyError(f"{what} needs the scan's femur and tibia landmarks")
    shank = landmarks["tibia"] if "ankle_centre" in landmarks["tibia"].landmarks else landmarks.get("foot")
    if shank is None or "ankle_centre" not in shank.landmarks:
        raise MobileBodyError(f"{what} needs the scan's ankle centre (tibia or talus)")
    ankle = shank.landmarks["ankle_centre"].value
    F, T, knee = _knee_frames(landmarks["femur"], landmarks["tibia"], ankle, side, M)
    return F, T, knee, M @ ankle, vicon_angle(F[None], T[None], ANGLE_SIGNS["Knee"][side])[0]


def knee_coupling(extended: dict, flexed: dict, landmarks: dict[str, BoneLandmarks], side: str = "R",
                  orientation: str = "RAS") -> KneeCoupling:
    """The knee's coupled secondary motion from two scans of one leg.

    ``extended``, ``flexed``: name → surface points (N, 3), m, source frame (as
    :func:`~mobilebody.mri.segmentation.segment_bones` gives them); both need the femur and the tibia.
    ``landmarks``: :func:`~mobilebody.mri.landmarks.extract_landmarks` of the extended scan (femur, tibia, and
    the ankle centre from the tibia or the foot).  The flexed scan's femur is registered onto the extended one
    (started from the two scans' femur landmarks), then its tibia in that femur's frame (started from the turn
    between the two tibia shafts about the condyle centre).
    """
    M = orientation_matrix(orientation)

    def bone(surfaces, name, scan):
        keys = [k for k in surfaces if k.lower().startswith(name)]
        if len(keys) > 1:                                           # both legs: the scanned side's
            keys = [k for k in keys if k.lower().endswith("_" + side.lower())]
        if len(keys) != 1:
            raise MobileBodyError(f"knee coupling: no single {name} surface of side {side} in the {scan} scan "
                                  f"(have {sorted(surfaces)})")
        return np.asarray(surfaces[keys[0]], dtype=float) @ M.T

    F1, T1, knee, _, a1 = _scan_frames(landmarks, side, M, "knee coupling (extended scan)")
    femur_1, femur_2 = bone(extended, "femur", "extended"), bone(flexed, "femur", "flexed")
    tibia_1, tibia_2 = bone(extended, "tibia", "extended"), bone(flexed, "tibia", "flexed")
    # femur: start from the two scans' femur frames (patient axes), refine on the surfaces
    f1 = landmarks["femur"]
    f2 = femur_landmarks(femur_2 @ M, side, orientation)
    A1, A2 = M @ f1.frame, M @ f2.frame
    R0 = A1 @ A2.T
    femur_fit = icp(femur_2, femur_1, R0, M @ f1.origin - R0 @ (M @ f2.origin))
    tibia_2 = tibia_2 @ femur_fit.R.T + femur_fit.t                 # flexed tibia in the extended femur's place
    # tibia: the turn between the shafts about the condyle centre, then the surfaces
    axis_1, axis_2 = (principal_axis(p).direction for p in (tibia_1, tibia_2))
    axis_1 = axis_1 * np.sign(axis_1 @ (knee - tibia_1.mean(axis=0)))
    axis_2 = axis_2 * np.sign(axis_2 @ (knee - tibia_2.mean(axis=0)))
    R0 = rotation_between(axis_2, axis_1)
    tibia_fit = icp(tibia_2, tibia_1, R0, knee - R0 @ knee)
    T2 = tibia_fit.R.T @ T1                                          # the flexed tibia's frame
    a2 = vicon_angle(F1[None], T2[None], ANGLE_SIGNS["Knee"][side])[0]
    if abs(a2[0] - a1[0]) < np.radians(15):
        raise MobileBodyError(f"knee coupling: the scans differ by {np.degrees(a2[0] - a1[0]):.1f} deg of knee "
                              f"flexion; at least 15 deg are needed")
    return KneeCoupling(side, a1, a2, (a2[1:] - a1[1:]) / (a2[0] - a1[0]),
                        {"femur": femur_fit.rms, "tibia": tibia_fit.rms})


def bone_poses(landmarks: dict[str, BoneLandmarks], result, side: str = "R",
               orientation: str = "RAS") -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The MRI femur and tibia carried into the lab by a fitted model (paper §4.5: femur and tibia registered
    through their joint centres and axes): per bone, ``(R (T, 3, 3), t (T, 3))`` with ``p_lab = R p + t`` for a
    point ``p`` of the source frame (m).

    Each bone's anatomical frame from its landmarks (:func:`_knee_frames`: femur Z from the condyle centre to the
    head centre, Y the condyle axis; tibia Z from the ankle centre to the condyle centre, Y the plateau axis) is
    laid onto the model's frame of that segment (``result.frames``, Plug-in-Gait axes) at its distal joint centre
    (``KJC``, ``AJC``), where the model's segment frames are anchored.  ``result``: a Plug-in-Gait or MobileBody
    fit of the walk.  Needs the femur, the tibia and an ankle centre (tibia or foot)."""
    M = orientation_matrix(orientation)
    F, T_, knee, ankle, _ = _scan_frames(landmarks, side, M, "bone poses")
    out = {}
    for bone, frame, origin, centre in (("femur", F, knee, side + "KJC"), ("tibia", T_, ankle, side + "AJC")):
        R_model = result.frames[f"{side} {bone}"]
        R = R_model @ (frame.T @ M)                                   # source → patient → bone → lab
        out[bone] = (R, result.joint_centres[centre] - np.einsum("tij,j->ti", R, M.T @ origin))
    return out
