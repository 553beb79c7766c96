"""Plug-in-Gait lower body (CGM 1.0) as Vicon Nexus computes it, vectorised over frames.

The baseline every MobileBody improvement is measured against.  Algorithms and constants follow Vicon's
Plug-in-Gait (see ``shared/reference/plug-in-gait.md``):

* pelvis: origin mid-ASIS, Y = LASI − RASI, X ⟂ Y towards mid-ASIS from SACR (or mid-PSIS), Z = X × Y;
* hip joint centre by the Davis/Newington regression with PiG's constants (``C = 0.115·LL − 15.3`` mm,
  θ = 0.5 rad, β = 0.314 rad, mean leg length for both sides), or Harrington et al. (2007);
* knee and ankle joint centres by the chord function with (width + marker diameter)/2 and the ThighRotation /
  ShankRotation offsets; torsioned tibia (ankle) and untorsioned tibia (knee, rotated by the tibial torsion);
* uncorrected foot (Z from toe to ankle centre) and the anatomical foot (Z from toe to heel, flat-foot option)
  related by the static offsets StaticPlantFlex / StaticRotOff (the third rotation discarded, as in PiG);
* YXZ Cardan angles with Vicon's sign conventions, ankle with the 90° offset and its output order, pelvis and
  foot progression relative to the progression frame; angles unwrapped over time;
* Vicon's segment points (bones) PEL*, L/R FE*, TI*, FO*, TO*, with the bone lengths Nexus uses.

All lengths are metres and angles radians; Vicon's millimetres and degrees appear only in ``io``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from ..constants import DEFAULT_MARKER_DIAMETER
from ..errors import MobileBodyError, SubjectParameterError
from ..subject import PLAUSIBLE_RANGES, Subject
from ..trial import Trial
from .conventions import (
    ANGLE_NAMES,
    MIRROR,
    SEGMENT_POINT_NAMES,
    SIDES,
    bone_points,
    clinical_to_rotation,
    flat_heel,
    leg_angles,
    leg_bones,
    model_markers,
    pelvis_frame,
    sacrum_marker,
)
from .frames import (
    axes,
    cardan_yxz,
    chord,
    long_axis_frame,
    relative,
    rot_x,
    rot_y,
    rot_z,
    to_lab,
    unit,
)
from .result import KinematicResult

__all__ = ["PigParameters", "calibrate", "harrington_hip_centre", "davis_hip_centre",
           "asis_trochanter_distance", "plug_in_gait",
           "crosstalk_thigh_rotation", "progression_frame",
           "clinical_to_rotation",
           "REQUIRED_MARKERS",
           "REQUIRED_SUBJECT", "ANGLE_NAMES", "SEGMENT_POINT_NAMES", "STATIC_MARKERS"]

_SIDE_NAME = {"L": "Left", "R": "Right"}

REQUIRED_MARKERS = ("LASI", "RASI", "LTHI", "LKNE", "LTIB", "LANK", "LTOE", "RTHI", "RKNE", "RTIB", "RANK", "RTOE")
STATIC_MARKERS = REQUIRED_MARKERS + ("LHEE", "RHEE")
#: the measurements the kinematics cannot do without (Bodymass is the kinetics': checked where they start)
REQUIRED_SUBJECT = ("LeftLegLength", "RightLegLength", "LeftKneeWidth", "RightKneeWidth", "LeftAnkleWidth",
                    "RightAnkleWidth")


_DAVIS_THETA = 0.5        # rad
_DAVIS_BETA = 0.314       # rad


@dataclass(frozen=True)
class PigParameters:
    """Subject measurements and calibrated offsets used by the model (SI: m, rad, kg); per side ``(L, R)``."""

    body_mass: float
    leg_length: tuple[float, float]
    knee_width: tuple[float, float]
    ankle_width: tuple[float, float]
    asis_trochanter: tuple[float, float] = (0.0, 0.0)
    inter_asis: float = 0.0
    marker_diameter: float = DEFAULT_MARKER_DIAMETER
    thigh_rotation: tuple[float, float] = (0.0, 0.0)
    shank_rotation: tuple[float, float] = (0.0, 0.0)
    tibial_torsion: tuple[float, float] = (0.0, 0.0)
    static_plantar_flexion: tuple[float, float] = (0.0, 0.0)
    static_rotation_offset: tuple[float, float] = (0.0, 0.0)
    sole_delta: tuple[float, float] = (0.0, 0.0)
    flat_foot: tuple[bool, bool] = (False, False)
    hjc: str = "davis"
    source: str = ""

    def side(self, name: str, side: str):
        return getattr(self, name)[SIDES.index(side)]

    @classmethod
    def from_subject(cls, subject: Subject, *, marker_diameter: float | None = None, flat_foot=None,
                     hjc: str = "davis") -> PigParameters:
        """Parameters from Vicon-named subject measurements; every missing required one is listed at once.

        ``marker_diameter`` overrides the subject's ``MarkerDiameter`` (default 14 mm); ``flat_foot`` is a bool or
        a (left, right) pair (default: the subject's LeftFootFlat/RightFootFlat, else False).
        """
        subject.check_plausible(REQUIRED_SUBJECT, "Plug-in-Gait")
        low, high = PLAUSIBLE_RANGES["MarkerDiameter"]
        if marker_diameter is not None and not low <= marker_diameter <= high:
            raise SubjectParameterError(f"marker diameter {marker_diameter * 1000:g} mm: expected {low * 1000:g} to "
                                        f"{high * 1000:g} mm")
        if hjc not in ("davis", "harrington"):
            raise ValueError(f"Expected `hjc` 'davis' or 'harrington', got {hjc!r}")

        def pair(name: str, default: float = 0.0) -> tuple[float, float]:
            return tuple(float(subject.side(s, name, default) or default) for s in ("Left", "Right"))

        if flat_foot is None:
            flat_foot = tuple(bool(subject.side(s, "FootFlat", 0.0)) for s in ("Left", "Right"))
        elif isinstance(flat_foot, bool):
            flat_foot = (flat_foot, flat_foot)
        diameter = marker_diameter if marker_diameter is not None else (subject.get("MarkerDiameter") or DEFAULT_MARKER_DIAMETER)
        return cls(body_mass=float(subject.get("Bodymass") or 0.0), leg_length=pair("LegLength"), knee_width=pair("KneeWidth"),
                   ankle_width=pair("AnkleWidth"), asis_trochanter=pair("AsisTrocanterDistance"),
                   inter_asis=float(subject.get("InterAsisDistance") or 0.0), marker_diameter=float(diameter),
                   thigh_rotation=pair("ThighRotation"), shank_rotation=pair("ShankRotation"),
                   tibial_torsion=pair("TibialTorsion"), static_plantar_flexion=pair("StaticPlantFlex"),
                   static_rotation_offset=pair("StaticRotOff"), sole_delta=pair("SoleDelta"),
                   flat_foot=tuple(flat_foot), hjc=hjc, source=subject.source)

    def as_subject_values(self) -> dict[str, float]:
        """The parameters under Vicon's names (SI), e.g. to write back as a subject file."""
        out = {"Bodymass": self.body_mass, "InterAsisDistance": self.inter_asis,
               "MarkerDiameter": self.marker_diameter}
        for i, s in enumerate(("Left", "Right")):
            for attr, name in (("leg_length", "LegLength"), ("knee_width", "KneeWidth"),
                               ("ankle_width", "AnkleWidth"), ("asis_trochanter", "AsisTrocanterDistance"),
                               ("thigh_rotation", "ThighRotation"), ("shank_rotation", "ShankRotation"),
                               ("tibial_torsion", "TibialTorsion"), ("static_plantar_flexion", "StaticPlantFlex"),
                               ("static_rotation_offset", "StaticRotOff"), ("sole_delta", "SoleDelta")):
                out[s + name] = getattr(self, attr)[i]
        return out


# ------------------------------------------------------------------------------------------------- segments
def hip_joint_centre_local(p: PigParameters, side: str, depth: float | None = None) -> np.ndarray:
    """Hip joint centre in the pelvis frame (m).

    Davis et al. (1991) with PiG's constants::

        C = 0.115 · mean leg length − 15.3 mm,   θ = 0.5 rad,   β = 0.314 rad,   r = marker diameter / 2
        x = C cosθ sinβ − (ATD + r) cosβ,   y = ±(IAD/2 − C sinθ),   z = −C cosθ cosβ − (ATD + r) sinβ

    (ATD = AsisTrocanterDistance or 0.1288 · LL − 48.56 mm when zero).  Harrington et al. (2007), full form, with
    pelvic width PW = IAD, pelvic depth PD (mid-ASIS to sacrum minus the marker diameter) and leg length LL, mm:
    AP ``−0.24 PD − 9.9``, SI ``−0.16 PW − 0.04 LL − 7.1``, ML ``±(0.28 PD + 0.16 PW + 7.9)``.
    """
    i = SIDES.index(side)
    if p.hjc == "harrington":
        if depth is None:
            raise MobileBodyError("the Harrington hip centre needs the pelvic depth (SACR or PSIS markers)")
        return harrington_hip_centre(p.inter_asis, depth - p.marker_diameter, p.leg_length[i], side)
    atd = p.asis_trochanter[i] or asis_trochanter_distance(p.leg_length[i])
    return davis_hip_centre(0.5 * (p.leg_length[0] + p.leg_length[1]), p.inter_asis, atd, p.marker_diameter / 2.0,
                            side)


def asis_trochanter_distance(leg_length: float) -> float:
    """Plug-in-Gait's AsisTrocanterDistance regression when the subject's is zero: ``0.1288 LL − 48.56`` mm (m)."""
    return (0.1288 * leg_length * 1000.0 - 48.56) / 1000.0


def davis_hip_centre(mean_leg_length: float, inter_asis: float, asis_trochanter: float, marker_radius: float,
                     side: str) -> np.ndarray:
    """Davis et al. (1991) hip centre in the pelvis frame with Plug-in-Gait's constants (all lengths m): ``C =
    0.115 LL − 15.3`` mm, ``x = C cosθ sinβ − (ATD + r) cosβ``, ``y = ±(IAD/2 − C sinθ)``, ``z = −C cosθ cosβ −
    (ATD + r) sinβ``."""
    mm = 1000.0
    C = 0.115 * mean_leg_length * mm - 15.3
    atd, r = asis_trochanter * mm, marker_radius * mm
    x = C * np.cos(_DAVIS_THETA) * np.sin(_DAVIS_BETA) - (atd + r) * np.cos(_DAVIS_BETA)
    y = MIRROR[side] * (inter_asis * mm / 2.0 - C * np.sin(_DAVIS_THETA))
    z = -C * np.cos(_DAVIS_THETA) * np.cos(_DAVIS_BETA) - (atd + r) * np.sin(_DAVIS_BETA)
    return np.array([x, y, z]) / mm


def harrington_hip_centre(pelvic_width: float, pelvic_depth: float, leg_length: float, side: str) -> np.ndarray:
    """Harrington et al. (2007) hip centre in the pelvis frame (m) from the pelvic width (inter-ASIS), the pelvic
    depth (mid-ASIS to mid-PSIS, bone) and the leg length, m: AP ``−0.24 PD − 9.9``, SI ``−0.16 PW − 0.04 LL −
    7.1``, ML ``±(0.28 PD + 0.16 PW + 7.9)`` mm.  Its published error: 12.3 ± 5.9 mm (Mantovani et al. 2016)."""
    pw, pd, ll = pelvic_width * 1000.0, pelvic_depth * 1000.0, leg_length * 1000.0
    return np.array([-0.24 * pd - 9.9, MIRROR[side] * (0.28 * pd + 0.16 * pw + 7.9),
                     -0.16 * pw - 0.04 * ll - 7.1]) / 1000.0


def _segment_frame(top: np.ndarray, bottom: np.ndarray, lateral_marker: np.ndarray, side: str) -> np.ndarray:
    """Frame with Z = top − bottom (proximal), X ⟂ plane(top, bottom, marker) anterior, Y = Z × X (left)."""
    z = unit(top - bottom)
    normal = np.cross(lateral_marker - top, z)
    x = unit(normal if side == "L" else -normal)
    return axes(x, np.cross(z, x), z)


def _foot_frame(toe: np.ndarray, back: np.ndarray, tibia_y: np.ndarray) -> np.ndarray:
    """Foot frame: Z from the toe to ``back`` (ankle centre or heel), X = Y_tibia × Z, Y = Z × X."""
    return long_axis_frame(back - toe, tibia_y)


def _legs(markers: Mapping[str, np.ndarray], R_pelvis: np.ndarray, pelvis_origin: np.ndarray, p: PigParameters,
          depth: float | None) -> dict:
    out = {}
    for side in SIDES:
        i = SIDES.index(side)
        hjc = to_lab(R_pelvis, pelvis_origin, hip_joint_centre_local(p, side, depth))
        mirror = MIRROR[side]
        # The signs of the ThighRotation / ShankRotation / TibialTorsion offsets follow the best agreement with
        # Vicon Workstation outputs of c3d.org sample 09 (the only bundled trial where they are non-zero); they
        # are not verified to Plug-in-Gait's precision (see tests/test_pig.py).
        kjc = chord(markers[side + "KNE"], hjc, markers[side + "THI"], (p.knee_width[i] + p.marker_diameter) / 2,
                    -mirror * p.thigh_rotation[i])
        ajc = chord(markers[side + "ANK"], kjc, markers[side + "TIB"], (p.ankle_width[i] + p.marker_diameter) / 2,
                    -mirror * p.shank_rotation[i])
        femur = _segment_frame(hjc, kjc, markers[side + "KNE"], side)
        tibia = _segment_frame(kjc, ajc, markers[side + "ANK"], side)
        # untorsioned (proximal) tibia: the ankle-axis tibia turned back by the tibial torsion about its Z
        untorsioned = tibia @ rot_z(mirror * p.tibial_torsion[i])
        out[side] = dict(hjc=hjc, kjc=kjc, ajc=ajc, femur=femur, tibia=tibia, untorsioned=untorsioned)
    return out


# --------------------------------------------------------------------------------------------- progression
def progression_frame(trial: Trial, R_pelvis: np.ndarray, pelvis_origin: np.ndarray, sacrum: np.ndarray) -> np.ndarray:
    """Vicon's progression frame ``R_lab_progression`` (X along progression, Z up).

    If LASI moves more than 800 mm between its first and last valid samples, the progression axis is the lab
    axis (±X or ±Y) of the larger displacement; otherwise the pelvis facing direction (SACR → mid-ASIS)
    averaged over 10 % of the frames at the middle of the trial, snapped to ±X or ±Y.
    """
    lasi = trial.marker("LASI")
    ok = np.flatnonzero(np.isfinite(lasi).all(axis=1))
    direction = None
    if ok.size >= 2:
        travel = lasi[ok[-1]] - lasi[ok[0]]
        if np.linalg.norm(travel) > 0.8:
            direction = travel
    if direction is None:
        T = trial.n_frames
        half = max(int(round(0.05 * T)), 1)
        middle = slice(max(T // 2 - half, 0), min(T // 2 + half, T))
        facing = pelvis_origin[middle] - sacrum[middle]
        direction = np.nanmean(facing, axis=0)
    k = int(np.argmax(np.abs(direction[:2])))
    x = np.zeros(3)
    x[k] = np.sign(direction[k]) or 1.0
    z = np.array([0.0, 0.0, 1.0])
    return axes(x, np.cross(z, x), z)


# -------------------------------------------------------------------------------------------- calibration
def calibrate(static: Trial, subject: Subject | PigParameters, *, marker_diameter: float | None = None,
              flat_foot=None, hjc: str = "davis") -> PigParameters:
    """Static calibration: InterAsisDistance and AsisTrocanterDistance when zero, StaticPlantFlex and StaticRotOff.

    The static offsets relate the uncorrected foot (toe → ankle centre) to the anatomical foot (toe → heel; with
    the flat-foot option the heel is lowered to the toe's height plus SoleDelta): the YXZ Cardan angles of
    ``R_uncorrectedᵀ R_anatomical`` averaged over the static frames give −StaticPlantFlex (about Y) and
    −StaticRotOff (about X; +StaticRotOff on the right), Vicon's stored signs; the rotation about Z is
    discarded, as in Plug-in-Gait.
    """
    p = subject if isinstance(subject, PigParameters) else PigParameters.from_subject(
        subject, marker_diameter=marker_diameter, flat_foot=flat_foot, hjc=hjc)
    m = model_markers(static, STATIC_MARKERS)
    sacrum = sacrum_marker(static)
    if p.inter_asis == 0.0:
        p = replace(p, inter_asis=float(np.nanmean(np.linalg.norm(m["LASI"] - m["RASI"], axis=1))))
    atd = tuple(p.asis_trochanter[i] or asis_trochanter_distance(p.leg_length[i]) for i in range(2))
    p = replace(p, asis_trochanter=atd)
    R_pelvis, origin = pelvis_frame(m["LASI"], m["RASI"], sacrum)
    depth = float(np.nanmean(np.linalg.norm(origin - sacrum, axis=1)))
    legs = _legs(m, R_pelvis, origin, p, depth)
    plantar, rotation = [], []
    for i, side in enumerate(SIDES):
        leg = legs[side]
        y = leg["untorsioned"][..., 1]
        uncorrected = _foot_frame(m[side + "TOE"], leg["ajc"], y)
        heel = flat_heel(m[side + "HEE"], m[side + "TOE"], p.sole_delta[i]) if p.flat_foot[i] else m[side + "HEE"]
        anatomical = _foot_frame(m[side + "TOE"], heel, y)
        e = np.nanmean(cardan_yxz(relative(uncorrected, anatomical)), axis=0)
        plantar.append(float(-e[0]))
        rotation.append(float(-MIRROR[side] * e[1]))
    return replace(p, static_plantar_flexion=tuple(plantar), static_rotation_offset=tuple(rotation))


# ---------------------------------------------------------------------------------------------------- model
def plug_in_gait(trial: Trial, parameters: PigParameters, *, static: bool = False) -> KinematicResult:
    """Plug-in-Gait lower-body kinematics of a trial (see the module docstring), vectorised over frames.

    With ``static=True`` the trial is treated as Nexus treats the static calibration trial: the foot is the
    anatomical foot built directly from the heel in every frame (toe → heel, flat-foot option applied) instead of
    the uncorrected foot turned by the averaged static offsets.

    Raises
    ------
    MissingMarkersError
        Listing every missing Plug-in-Gait marker.
    """
    p = parameters
    if p.inter_asis == 0.0:
        raise SubjectParameterError(f"{p.source or 'subject'}: InterAsisDistance is 0; calibrate with a static "
                                    "trial first (or give the measured distance)")
    p = replace(p, asis_trochanter=tuple(
        p.asis_trochanter[i] or asis_trochanter_distance(p.leg_length[i]) for i in range(2)))
    needed = REQUIRED_MARKERS + ("LHEE", "RHEE")
    m = model_markers(trial, needed)
    sacrum = sacrum_marker(trial)
    R_pelvis, origin = pelvis_frame(m["LASI"], m["RASI"], sacrum)
    depth = float(np.nanmean(np.linalg.norm(origin - sacrum, axis=1))) if p.hjc == "harrington" else None
    legs = _legs(m, R_pelvis, origin, p, depth)
    R_prog = progression_frame(trial, R_pelvis, origin, sacrum)
    T = trial.n_frames
    prog = np.broadcast_to(R_prog, (T, 3, 3))

    angles, frames, centres, points = {}, {"pelvis": R_pelvis}, {}, {}
    hjc_l, hjc_r = legs["L"]["hjc"], legs["R"]["hjc"]
    pelvis_length = np.linalg.norm(hjc_l - hjc_r, axis=1)[:, None]
    pelvis_origin = 0.5 * (hjc_l + hjc_r)
    bone_points(points, "PEL", pelvis_origin, R_pelvis, pelvis_length)
    for i, side in enumerate(SIDES):
        leg = legs[side]
        mirror = MIRROR[side]
        uncorrected = _foot_frame(m[side + "TOE"], leg["ajc"], leg["untorsioned"][..., 1])
        if static:
            heel = flat_heel(m[side + "HEE"], m[side + "TOE"], p.sole_delta[i]) if p.flat_foot[i] \
                else m[side + "HEE"]
            foot = _foot_frame(m[side + "TOE"], heel, leg["untorsioned"][..., 1])
        else:
            # Vicon stores the offsets with plantar flexion positive and the rotation mirrored on the right
            foot = uncorrected @ rot_y(-p.static_plantar_flexion[i]) @ rot_x(-mirror * p.static_rotation_offset[i])
        frames.update({f"{side} femur": leg["femur"], f"{side} tibia": leg["tibia"],
                       f"{side} tibia_untorsioned": leg["untorsioned"], f"{side} foot": foot,
                       f"{side} foot_uncorrected": uncorrected})
        centres.update({side + "HJC": leg["hjc"], side + "KJC": leg["kjc"], side + "AJC": leg["ajc"]})
        angles.update(leg_angles(prog, R_pelvis, leg["femur"], leg["untorsioned"], leg["tibia"], foot, side))
        leg_bones(points, side, leg["hjc"], leg["kjc"], leg["ajc"], leg["femur"], leg["tibia"], foot, m[side + "HEE"],
                  m[side + "TOE"], p.knee_width[i], p.marker_diameter)
    ordered = {name: angles[name] for name in ANGLE_NAMES}
    return KinematicResult(ordered, points, centres, frames, R_prog, p, trial.source)


def crosstalk_thigh_rotation(trial: Trial, parameters: PigParameters,
                             bound: float = np.radians(80.0)) -> tuple[float, float]:
    """ThighRotation offsets (rad; left, right) that minimise the variance of Plug-in-Gait's knee ab/adduction over
    ``trial``: the correction of a misaligned knee flexion axis by cross-talk minimisation (Rivest 2005, J Biomech
    38:1604).  A thigh wand turned about the femur by φ shows as ab/adduction that follows flexion (about
    sin φ × flexion), and the chord function also moves the knee centre off the epicondylar line.  The knee of
    each side depends on its own offset only, so each is a bounded one-dimensional search."""
    from scipy.optimize import minimize_scalar

    best = list(parameters.thigh_rotation)
    for i, side in enumerate(SIDES):
        def variance(phi, i=i, side=side):
            offsets = list(parameters.thigh_rotation)
            offsets[i] = phi
            knee = plug_in_gait(trial, replace(parameters, thigh_rotation=tuple(offsets))).angles[side + "KneeAngles"]
            return float(np.nanvar(knee[:, 1]))

        best[i] = float(minimize_scalar(variance, bounds=(-bound, bound), method="bounded",
                                        options={"xatol": 1e-3}).x)
    return best[0], best[1]
