"""Synthetic subjects: a lower-body skeleton with true joint geometry, anthropometrics and Vicon measurements.

Segment frames follow Plug-in-Gait's axis conventions (X anterior, Y left, Z proximal; the foot's Z from the toe
towards the heel), so that joint angles composed here in Vicon's YXZ convention are directly the truth that
Plug-in-Gait's outputs are scored against.  Lengths in metres.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..constants import DEMPSTER
from ..kinematics.pig import asis_trochanter_distance, harrington_hip_centre
from ..kinematics.pig import davis_hip_centre as pig_davis_hip_centre

__all__ = ["SyntheticSubject", "make_subject", "DEMPSTER"]

#: Femoral anteversion (adults 5–25°, mean 15°) shifts gait's mean hip rotation internally by about half of its
#: excess over the mean (Kozic et al.: in-toeing with increased anteversion).
ANTEVERSION_MEAN, ANTEVERSION_ROTATION = np.radians(15.0), 0.5


@dataclass(frozen=True)
class SyntheticSubject:
    """True skeleton of one synthetic subject (SI units; per-side tuples are (left, right)).

    Attributes
    ----------
    hip_centre : ndarray, shape (2, 3)
        True hip joint centres in the pelvis frame (origin mid-ASIS).
    asis_half_width, psis_half_width, pelvis_depth : float
        Half the inter-ASIS distance, half the inter-PSIS distance, mid-ASIS to mid-PSIS distance.
    femur_length, tibia_length : tuple of float
        Hip centre to knee centre, knee centre to ankle centre.
    knee_width, ankle_width : tuple of float
        Epicondyle and malleolus widths (bone + skin), as a clinician measures them.
    ankle_axis_tilt : tuple of (float, float)
        Obliquity of the talocrural axis relative to the tibia Y axis: (rotation about tibia X = frontal tilt,
        rotation about tibia Z = transverse tilt), rad.
    heel, toe : ndarray, shape (2, 3)
        Heel (posterior calcaneus) and toe (2nd metatarsal head) skin points in the foot frame (origin AJC).
    thigh_foot_angle : tuple of float
        External rotation of the foot's long axis (heel → toe) from the knee axis's normal, about the foot's
        vertical, rad (the clinical thigh–foot angle; toe-out positive).
    anteversion : tuple of float
        Femoral anteversion, rad: gait's hip rotation is shifted internally by part of it
        (:data:`ANTEVERSION_ROTATION`), so subjects walk from in-toeing to marked toe-out.
    """

    seed: int
    body_mass: float
    height: float
    leg_length: tuple[float, float]
    hip_centre: np.ndarray
    asis_half_width: float
    psis_half_width: float
    pelvis_depth: float
    femur_length: tuple[float, float]
    tibia_length: tuple[float, float]
    knee_width: tuple[float, float]
    ankle_width: tuple[float, float]
    ankle_axis_tilt: tuple[tuple[float, float], tuple[float, float]]
    heel: np.ndarray
    toe: np.ndarray
    thigh_foot_angle: tuple[float, float] = (0.0, 0.0)
    anteversion: tuple[float, float] = (0.0, 0.0)
    marker_radius: float = 0.007
    extras: dict = field(default_factory=dict)

    def segment_mass(self, segment: str) -> float:
        return DEMPSTER[segment][0] * self.body_mass

    def as_dict(self) -> dict:
        out = asdict(self)
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in out.items()}

    def vicon_measurements(self) -> dict[str, float]:
        """Measurements a clinician would enter in Nexus (Vicon long names, mm and kg)."""
        mm = 1000.0
        out = {"Bodymass": self.body_mass, "Height": self.height * mm,
               "InterAsisDistance": 2 * self.asis_half_width * mm, "MarkerDiameter": 2 * self.marker_radius * mm}
        for i, side in enumerate(("Left", "Right")):
            out[side + "LegLength"] = self.leg_length[i] * mm
            out[side + "KneeWidth"] = self.knee_width[i] * mm
            out[side + "AnkleWidth"] = self.ankle_width[i] * mm
        return out


def davis_hip_centre(leg_length: tuple[float, float], asis_half_width: float, side: int,
                     marker_radius: float = 0.007) -> np.ndarray:
    """Davis/PiG regression of the hip centre in the pelvis frame (side 0 left, 1 right), m."""
    return pig_davis_hip_centre(0.5 * (leg_length[0] + leg_length[1]), 2 * asis_half_width,
                                asis_trochanter_distance(leg_length[side]), marker_radius, "LR"[side])


def make_subject(seed: int, *, hip_error: bool = True, oblique_ankle: bool = True) -> SyntheticSubject:
    """A seeded subject with realistic between-subject variation.

    ``hip_error``: the true hip centre differs from the Harrington regression by 5–20 mm (its published error);
    with False it is exactly Davis's (Plug-in-Gait's).  ``oblique_ankle``: the talocrural axis is tilted (5–10°
    frontal, and transverse: the tibial torsion, within 5° of the thigh–foot angle) from the tibia's Y axis, and
    the foot's long axis turned out by a thigh–foot angle of 0–25° from the knee axis's normal; with False the
    axis is Plug-in-Gait's perpendicular one and the foot points along the knee's plane.  Femoral anteversion
    (5–25°) is drawn either way.
    """
    rng = np.random.default_rng(seed)
    height = rng.uniform(1.55, 1.90)
    body_mass = float(np.clip(22.0 * height ** 2 * rng.uniform(0.85, 1.2), 45, 110))
    leg = 0.53 * height * rng.uniform(0.97, 1.03)
    leg_length = (leg * rng.uniform(0.99, 1.01), leg * rng.uniform(0.99, 1.01))
    asis_half = rng.uniform(0.115, 0.135) * height / 1.75
    offsets = []
    for side in (0, 1):
        direction = rng.normal(size=3) if hip_error else np.zeros(3)
        offsets.append(direction / max(np.linalg.norm(direction), 1e-12) * (rng.uniform(0.005, 0.020) if hip_error
                                                                            else 0.0))
    femur = tuple(0.245 * height * rng.uniform(0.97, 1.03) for _ in range(2))
    tibia = tuple(0.246 * height * rng.uniform(0.97, 1.03) for _ in range(2))
    knee_w = tuple(0.058 * height * rng.uniform(0.92, 1.08) for _ in range(2))
    ankle_w = tuple(0.040 * height * rng.uniform(0.92, 1.08) for _ in range(2))
    # the torsional geometry from a stream of its own, so that the other draws of a seed stay what they were
    torsional = np.random.default_rng([seed, 21])
    if oblique_ankle:
        frontal = []
        for _ in range(2):
            frontal.append(np.radians(rng.uniform(5, 10)))
            rng.uniform()        # one draw of the main stream, so that the later ones do not depend on the torsion's
        # the foot follows the malleolar axis within ±5° (why the thigh–foot angle is the clinical proxy for
        # tibial torsion): the angle 0–25°, the torsion it within 5°
        thigh_foot = tuple(np.radians(torsional.uniform(0, 25, size=2)))
        torsion = tuple(max(t + np.radians(torsional.uniform(-5, 5)), 0.0) for t in thigh_foot)
        tilt = tuple(zip(frontal, torsion))
    else:
        tilt = ((0.0, 0.0), (0.0, 0.0))
        thigh_foot = (0.0, 0.0)
    anteversion = tuple(np.radians(torsional.uniform(5, 25, size=2)))
    foot = 0.152 * height * rng.uniform(0.97, 1.03)
    # heel and toe skin points in the foot frame (origin AJC; X up, Y left, Z from the toe towards the heel).
    # The toe marker sits on top of the toe (one marker radius up), the heel marker behind the heel (one radius
    # back): the heel point is one radius higher, so that the two markers are level and the heel–toe marker line
    # is the foot's Z axis, as Plug-in-Gait's anatomical foot assumes.
    sole = rng.uniform(0.035, 0.050)
    radius = 0.007
    heel = np.array([[-sole + radius, 0.0, 0.25 * foot]] * 2)
    toe = np.array([[-sole, 0.0, -0.72 * foot]] * 2)
    psis_half, depth = rng.uniform(0.040, 0.055), rng.uniform(0.14, 0.17)
    # the true hip centre: Harrington's regression (the better one, literature.md) off by its published error,
    # 5–20 mm in a random direction (12.3 ± 5.9 mm); without hip_error, Davis's (Plug-in-Gait's) exactly
    hips = [harrington_hip_centre(2 * asis_half, depth - 2 * radius, leg_length[i], "LR"[i]) + offsets[i]
            if hip_error else davis_hip_centre(leg_length, asis_half, i) for i in (0, 1)]
    return SyntheticSubject(seed=seed, body_mass=body_mass, height=height, leg_length=leg_length,
                            hip_centre=np.array(hips), asis_half_width=asis_half,
                            psis_half_width=psis_half, pelvis_depth=depth,
                            femur_length=femur, tibia_length=tibia, knee_width=knee_w, ankle_width=ankle_w,
                            ankle_axis_tilt=tilt, heel=heel, toe=toe, thigh_foot_angle=thigh_foot,
                            anteversion=anteversion)
