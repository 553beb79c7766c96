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
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from ..constants import DEFAULT_MARKER_DIAMETER
from ..errors import MobileBodyError, SubjectParameterError
from ..subject import PLAUSIBLE_RANGES, Subject
from ..trial import Trial
from .conventions import (
    ANGLE_NAMES,
    ANGLE_SIGNS,
    FOOT_BONE_ORIGIN,
    MIRROR,
    SEGMENT_POINT_NAMES,
    SIDES,
    clinical_to_rotation,
)
from .frames import (
    axes,
    component_cardan_yxz_between,
    component_chord,
    component_cross,
    component_dot,
    component_long_axis_frame,
    component_norm,
    component_unit,
    finite_without_turns,
    rot_x,
    rot_y,
    rot_z,
    unwrap_angles_in_place,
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


# How the model runs (issue 30).  Arrays are component first (see ``frames``): markers and joint centres
# ``(3, side, T)`` with the side axis (L, R), frames ``(3 axes, 3 components, side, T)``, so that every operation is
# a whole-array operation without axis handling that serves both sides (often both segments) at once.  The markers
# are gathered and checked once; the quantities of the whole trial come first; then the model runs on windows of
# a few thousand frames whose arrays stay in the cache (_ModelArrays, reused), writing into the output arrays
# (_Outputs: three blocks allocated at once, handed out as views).  The results equal those of the time-first
# formulation with ``conventions`` (tests/test_pig_speed_equivalence.py).

#: the leg markers, gathered for both sides in this order (then SACR, LPSI, RPSI where the trial has them); KNE and
#: ANK side by side: the lateral markers of the femur and the tibia, whose frames are made together
_LEG_MARKERS = ("ASI", "THI", "TIB", "KNE", "ANK", "TOE", "HEE")
_PELVIS_MARKERS = ("SACR", "LPSI", "RPSI")
#: +1 left, −1 right, broadcasting against one component ``(side, T)``
_MIRROR = np.array([[MIRROR["L"]], [MIRROR["R"]]])
#: frames per transposing copy of the marker columns (keeps each copy in the cache)
_GATHER_CHUNK = 1024
#: the frames of both sides (L, R) as Plug-in-Gait lists them after the pelvis
_LEG_FRAMES = ("femur", "tibia", "tibia_untorsioned", "foot", "foot_uncorrected")
#: the first row of each frame (of both sides) in the arrays of frames, in an order that puts the pairs of the angles
#: side by side: femur, tibia | untorsioned tibia, foot (knee, ankle) and foot, pelvis (against the progression)
_FRAME_ROW = {"femur": 0, "tibia": 2, "tibia_untorsioned": 4, "foot": 6, "pelvis": 8, "foot_uncorrected": 9}
#: Vicon's bone points of both sides in the output, after the joint centres and the pelvis (FE/TI O: knee, ankle)
_LEG_POINTS = ("FEA", "FEL", "FEP", "TIA", "TIL", "TIP", "FOO", "FOA", "FOL", "FOP", "TOO", "TOA", "TOL", "TOP")
_JOINTS = ("HJC", "KJC", "AJC")
_ANGLE_JOINTS = ("Pelvis", "Hip", "Knee", "Ankle", "FootProgress")


def _per_side(values) -> np.ndarray:
    """A (left, right) pair as a column ``(2, 1)`` that broadcasts against one component ``(side, T)``."""
    return np.asarray(values, dtype=float).reshape(2, 1)


def _component_block(markers: np.ndarray, columns: tuple[int, ...]) -> np.ndarray:
    """Columns of a marker array ``(T, N, 3)`` as one component-first block ``(len(columns), 3, T)``.

    Beyond a few frames, runs of adjacent columns are copied as slices, a chunk of frames at a time (a take of
    the scattered columns costs several times more on a long trial, fewer calls on a short one).
    """
    T = markers.shape[0]
    if T <= 64:
        return markers[:, list(columns)].transpose(1, 2, 0).copy()
    out = np.empty((len(columns), 3, T))
    runs = _runs(columns)
    for start in range(0, T, _GATHER_CHUNK):
        chunk = markers[start:start + _GATHER_CHUNK]
        for row, n, column in runs:
            out[row:row + n, :, start:start + _GATHER_CHUNK] = chunk[:, column:column + n].transpose(1, 2, 0)
    return out


@lru_cache(maxsize=16)
def _runs(columns: tuple[int, ...]) -> tuple[tuple[int, int, int], ...]:
    """The runs ``(first row, rows, first column)`` of ``columns`` that are adjacent in the marker array."""
    runs = []
    for row, column in enumerate(columns):
        if runs and runs[-1][0] + runs[-1][1] == row and runs[-1][2] + runs[-1][1] == column:
            runs[-1][1] += 1
        else:
            runs.append([row, 1, column])
    return tuple(tuple(run) for run in runs)


_LEG_NAMES = tuple(side + name for side in SIDES for name in _LEG_MARKERS)


@lru_cache(maxsize=16)
def _columns(labels: tuple[str, ...]) -> tuple[tuple[int, ...], tuple[str, ...]] | None:
    """The columns of the leg markers (_LEG_NAMES) then of the pelvis markers present, and those pelvis markers;
    None when a leg marker is absent.  The first of a repeated label counts (as ``labels.index``); kept for the
    next trial with the same labels (a stream of one-frame trials)."""
    column = {}
    for k, name in enumerate(labels):
        column.setdefault(name, k)
    if not all(name in column for name in _LEG_NAMES):
        return None
    pelvis_names = tuple(name for name in _PELVIS_MARKERS if name in column)
    return tuple(column[name] for name in _LEG_NAMES + pelvis_names), pelvis_names


def _model_markers(trial: Trial) -> dict[str, np.ndarray]:
    """The Plug-in-Gait markers of both sides, component first: ``{"ASI": (3, 2, T), …, "HEE": …}`` (L, R), and
    ``"sacrum"`` ``(3, T)``: SACR, else the mid-PSIS (as ``conventions.sacrum_marker``).

    One copy of the needed columns, checked once: a missing marker or one without a valid sample raises, through
    ``Trial.require``, the :class:`MissingMarkersError` naming every one, as ``conventions.model_markers`` does.
    """
    needed = REQUIRED_MARKERS + ("LHEE", "RHEE")
    columns = _columns(trial.labels)
    if columns is None:
        trial.require(needed, purpose="Plug-in-Gait")               # raises, naming every missing marker
    block = _component_block(trial.markers, columns[0])
    valid = np.isfinite(block[:, 0]).any(axis=-1)                   # Trial.require's test, on the copy
    n_legs = len(_LEG_NAMES)
    if not valid[:n_legs].all():
        trial.require(needed, purpose="Plug-in-Gait")               # raises, naming every empty marker
    legs = block[:n_legs].reshape(len(SIDES), len(_LEG_MARKERS), 3, trial.n_frames)
    markers = {name: legs[:, k].swapaxes(0, 1) for k, name in enumerate(_LEG_MARKERS)}
    knee = _LEG_MARKERS.index("KNE")
    markers["KNE ANK"] = legs[:, knee:knee + 2].transpose(2, 1, 0, 3)         # (component, KNE/ANK, side, T)
    pelvis = {name: (row, ok) for name, row, ok in zip(columns[1], block[n_legs:], valid[n_legs:])}
    if "SACR" in pelvis and pelvis["SACR"][1]:
        markers["sacrum"] = pelvis["SACR"][0]
    else:
        if not (pelvis.get("LPSI", (None, False))[1] and pelvis.get("RPSI", (None, False))[1]):
            trial.require(["LPSI", "RPSI"], purpose="the Plug-in-Gait pelvis (SACR or LPSI and RPSI)")  # raises
        markers["sacrum"] = 0.5 * (pelvis["LPSI"][0] + pelvis["RPSI"][0])
    return markers


class _LegConstants(NamedTuple):
    """The model's per-side constants, from the parameters once per call: ``(2, 1)`` columns (left, right) that
    broadcast against one component ``(side, T)``, or ``(2, 3)`` / ``(2, 3, 3)``."""

    hip_local: np.ndarray            # (side, axis): the hip centre in the pelvis frame
    knee_offset: np.ndarray          # the chord's (width + marker diameter) / 2
    ankle_offset: np.ndarray
    thigh_rotation: np.ndarray | None  # the chord's turn β (None: none)
    shank_rotation: np.ndarray | None
    untorsion: np.ndarray | None     # (side, 3, 3): the ankle-axis tibia to the untorsioned tibia (None: same)
    foot_turn: np.ndarray            # (side, 3, 3): the uncorrected foot to the foot (static offsets)
    tibia_shortening: np.ndarray     # the TI bone is the knee-ankle distance less a fifth of the knee width


@lru_cache(maxsize=16)
def _leg_constants(p: PigParameters, depth: float | None) -> _LegConstants:
    """The constants of ``p`` (read-only arrays, kept for the next call with the same parameters)."""
    # The signs of the ThighRotation / ShankRotation / TibialTorsion offsets follow the best agreement with
    # Vicon Workstation outputs of c3d.org sample 09 (the only bundled trial where they are non-zero); they
    # are not verified to Plug-in-Gait's precision (see tests/test_pig.py).  Vicon stores the static offsets
    # with plantar flexion positive and the rotation mirrored on the right.
    mirror = _MIRROR[:, 0]
    constants = _LegConstants(
        hip_local=np.array([hip_joint_centre_local(p, side, depth) for side in SIDES]),
        knee_offset=(_per_side(p.knee_width) + p.marker_diameter) / 2,
        ankle_offset=(_per_side(p.ankle_width) + p.marker_diameter) / 2,
        thigh_rotation=-_MIRROR * _per_side(p.thigh_rotation) if any(p.thigh_rotation) else None,
        shank_rotation=-_MIRROR * _per_side(p.shank_rotation) if any(p.shank_rotation) else None,
        untorsion=rot_z(mirror * np.asarray(p.tibial_torsion)) if any(p.tibial_torsion) else None,
        foot_turn=rot_y(-np.asarray(p.static_plantar_flexion)) @ rot_x(-mirror * np.asarray(p.static_rotation_offset)),
        tibia_shortening=0.2 * _per_side(p.knee_width))
    for value in constants:
        if value is not None:
            value.flags.writeable = False
    return constants


class _OutputViews(NamedTuple):
    """The output arrays (or a window of their frames) and the component-first views the model writes into."""

    frames: np.ndarray                    # (frame, T, 3, 3), rows as _FRAME_ROW
    points: np.ndarray                    # (point, T, 3): HJC L, HJC R, KJC …, PELO … PELP, then _LEG_POINTS L, R
    pelvis_ends: np.ndarray               # (end, component, T): PELA, PELL, PELP
    bone_ends: dict[str, np.ndarray]      # (end, component, side, T): FE, TI, FO, TO A/L/P
    bone_origins: dict[str, np.ndarray]   # (component, side, T): PELO, FOO, TOO
    joint_angles: dict[str, np.ndarray]   # (component, side, T), by joint (_ANGLE_JOINTS)

    def window(self, frames: slice) -> _OutputViews:
        """The views of the frames ``frames`` (``slice(None)``: all)."""
        if frames == slice(None):
            return self
        return _OutputViews(self.frames[:, frames], self.points[:, frames], self.pelvis_ends[..., frames],
                            {k: v[..., frames] for k, v in self.bone_ends.items()},
                            {k: v[..., frames] for k, v in self.bone_origins.items()},
                            {k: v[..., frames] for k, v in self.joint_angles.items()})


class _ModelArrays(NamedTuple):
    """The frames and joint centres of a window of frames in contiguous arrays, component first: the model reads
    them many times (reading the interleaved output arrays costs several times more), then copies them out in
    two transposing copies."""

    frames: np.ndarray                    # (frame, component, axis, T), rows as _FRAME_ROW
    centre_rows: np.ndarray               # (joint, side, component, T)
    pelvis: np.ndarray                    # view (axis, component, T)
    leg_frames: dict[str, np.ndarray]     # views (axis, component, side, T)
    centres: np.ndarray                   # view (component, joint, side, T): HJC, KJC, AJC

    @classmethod
    def of(cls, frames: np.ndarray, centre_rows: np.ndarray) -> _ModelArrays:
        legs = {name: _frames_view(frames, row, row + 2) for name, row in _FRAME_ROW.items() if name != "pelvis"}
        return cls(frames, centre_rows, frames[_FRAME_ROW["pelvis"]].transpose(1, 0, 2), legs,
                   centre_rows.transpose(2, 0, 1, 3))

    @classmethod
    def empty(cls, n_frames: int) -> _ModelArrays:
        return cls.of(np.empty((1 + 2 * len(_LEG_FRAMES), 3, 3, n_frames)), np.empty((len(_JOINTS), 2, 3, n_frames)))

    def rows(self, start: int, stop: int) -> np.ndarray:
        """Frames ``start:stop`` (rows as _FRAME_ROW) as one component-first array ``(axis, component, row, T)``."""
        return _frames_view(self.frames, start, stop)

    def first(self, n: int) -> _ModelArrays:
        """The arrays of the first ``n`` frames (a shorter last window)."""
        return self if n == self.frames.shape[-1] else _ModelArrays.of(self.frames[..., :n], self.centre_rows[..., :n])

    def copy_into(self, out: _OutputViews) -> None:
        """The frames and centres into the (interleaved) output arrays."""
        n = self.frames.shape[-1]
        np.copyto(out.frames.reshape(-1, n, 9), self.frames.reshape(-1, 9, n).transpose(0, 2, 1))
        np.copyto(out.points[:2 * len(_JOINTS)], self.centre_rows.reshape(-1, 3, n).transpose(0, 2, 1))


def _frames_view(frames: np.ndarray, start: int, stop: int) -> np.ndarray:
    """Rows ``start:stop`` of ``(frame, component, axis, T)`` frames as ``(axis, component, row, T)``."""
    return frames[start:stop].transpose(2, 1, 0, 3)


class _Outputs:
    """The model's output arrays, allocated at once as three blocks (frames, points, angles; one allocation each
    instead of sixty), with the component-first views the model writes into.  Every output handed out is a
    C-contiguous ``(T, 3)`` or ``(T, 3, 3)`` view of a block."""

    def __init__(self, n_frames: int):
        T = n_frames
        self.frames = np.empty((1 + 2 * len(_LEG_FRAMES), T, 3, 3))
        self.points = np.empty((2 * len(_JOINTS) + 4 + 2 * len(_LEG_POINTS), T, 3))
        self.angles = np.empty((2 * len(_ANGLE_JOINTS), T, 3))
        pelvis = self.points[6:10].transpose(0, 2, 1)                                     # (point, component, T)
        legs = self.points[10:].reshape(len(_LEG_POINTS), 2, T, 3).transpose(0, 3, 1, 2)  # (point, component, side, T)
        by_joint = self.angles.reshape(2, len(_ANGLE_JOINTS), T, 3)
        self.views = _OutputViews(
            self.frames, self.points, pelvis[1:],
            bone_ends={bone: legs[ends] for bone, ends in _BONE_ENDS.items()},
            bone_origins={"PEL": pelvis[0], "FO": legs[_LEG_POINTS.index("FOO")], "TO": legs[_LEG_POINTS.index("TOO")]},
            joint_angles={name: by_joint[:, k].transpose(2, 0, 1) for k, name in enumerate(_ANGLE_JOINTS)})

    def result(self, R_prog: np.ndarray, p: PigParameters, source: str) -> KinematicResult:
        """The outputs by Vicon's names, in Plug-in-Gait's order (FEO and TIO are the knee and ankle centres)."""
        frames, points, angles = list(self.frames), list(self.points), list(self.angles)
        return KinematicResult({name: angles[k] for k, name in enumerate(ANGLE_NAMES)},
                               {name: points[row] for name, row in _POINT_ROWS},
                               {name: points[row] for name, row in _CENTRE_ROWS},
                               {name: frames[row] for name, row in _FRAME_ROWS}, R_prog, p, source)


def _output_rows():
    """(name, row) of the output frames, joint centres and segment points in Plug-in-Gait's order."""
    frames = [("pelvis", _FRAME_ROW["pelvis"])] + [(f"{side} {name}", _FRAME_ROW[name] + i)
                                                   for i, side in enumerate(SIDES) for name in _LEG_FRAMES]
    centres = [(side + name, 2 * j + i) for i, side in enumerate(SIDES) for j, name in enumerate(_JOINTS)]
    points = [("PEL" + end, 6 + k) for k, end in enumerate("OALP")]
    for i, side in enumerate(SIDES):
        rows = {"FEO": 2 + i, "TIO": 4 + i} | {name: 10 + 2 * k + i for k, name in enumerate(_LEG_POINTS)}
        points += [(side + bone + end, rows[bone + end]) for bone in ("FE", "TI", "FO", "TO") for end in "OALP"]
    assert [name for name, _ in points] == list(SEGMENT_POINT_NAMES)
    return tuple(frames), tuple(centres), tuple(points)


_FRAME_ROWS, _CENTRE_ROWS, _POINT_ROWS = _output_rows()
#: the A, L, P points of each leg bone as a slice of _LEG_POINTS
_BONE_ENDS = {bone: slice(_LEG_POINTS.index(bone + "A"), _LEG_POINTS.index(bone + "P") + 1)
              for bone in ("FE", "TI", "FO", "TO")}


def _pelvis_into(markers: Mapping[str, np.ndarray], origin: np.ndarray, out: np.ndarray) -> None:
    """``conventions.pelvis_frame`` component first (origin mid-ASIS, Y = LASI − RASI, X ⟂ Y from the sacrum
    towards the origin, Z = X × Y), written into ``out`` ``(3, 3, T)``."""
    y = component_unit(markers["ASI"][:, 0] - markers["ASI"][:, 1], out=out[1])
    back_to_front = origin - markers["sacrum"]
    x = component_unit(back_to_front - component_dot(back_to_front, y) * y, out=out[0])
    component_cross(x, y, out=out[2])


def _segment_frames_into(top: np.ndarray, bottom: np.ndarray, lateral_marker: np.ndarray, out: np.ndarray) -> None:
    """Frames of both sides with Z = top − bottom (proximal), X ⟂ plane(top, bottom, marker) anterior, Y = Z × X
    (left), written into ``out`` ``(3, 3, …, 2, T)`` (sides last but one)."""
    z = component_unit(top - bottom, out=out[2])
    normal = component_cross(lateral_marker - top, z)
    x = np.divide(normal, component_norm(normal) * _MIRROR, out=out[0])      # the unit normal, anterior (−n on R)
    component_cross(z, x, out=out[1])


def _turned_into(R: np.ndarray, turn: np.ndarray, out: np.ndarray) -> None:
    """``R_lab_segment @ turn`` of component-first frames of both sides with a constant rotation per side
    ``turn`` ``(2, 3, 3)``: axis j of the result is ``Σ_k turn[k, j] · axis k``."""
    np.einsum("kis...,skj->jis...", R, turn, out=out)


def _legs_into(markers: Mapping[str, np.ndarray], pelvis_origin: np.ndarray, c: _LegConstants,
               model: _ModelArrays) -> None:
    """Hip, knee and ankle centres of both sides (HJC, KJC, AJC) and the femur, tibia and untorsioned tibia into
    the model's arrays."""
    R_pelvis, centres, frames = model.pelvis, model.centres, model.leg_frames
    hjc, kjc, ajc = centres[:, 0], centres[:, 1], centres[:, 2]
    np.add(pelvis_origin[:, None], np.einsum("ji...,sj->is...", R_pelvis, c.hip_local), out=hjc)   # to the lab
    component_chord(markers["KNE"], hjc, markers["THI"], c.knee_offset, c.thigh_rotation, out=kjc)
    component_chord(markers["ANK"], kjc, markers["TIB"], c.ankle_offset, c.shank_rotation, out=ajc)
    # femur (hip to knee centre, KNE) and tibia (knee to ankle centre, ANK) together: (component, segment, side, T)
    _segment_frames_into(centres[:, 0:2], centres[:, 1:3], markers["KNE ANK"],
                         model.rows(_FRAME_ROW["femur"], _FRAME_ROW["tibia"] + 2).reshape(3, 3, 2, 2, -1))
    # untorsioned (proximal) tibia: the ankle-axis tibia turned back by the tibial torsion about its Z
    if c.untorsion is None:
        np.copyto(frames["tibia_untorsioned"], frames["tibia"])
    else:
        _turned_into(frames["tibia"], c.untorsion, frames["tibia_untorsioned"])


def _feet_into(markers: Mapping[str, np.ndarray], ankle: np.ndarray, untorsioned: np.ndarray, c: _LegConstants,
               static_heel: np.ndarray | None, uncorrected: np.ndarray, foot: np.ndarray) -> None:
    """The uncorrected foot (Z from the toe to the ankle centre) and the foot: turned by the static offsets, or,
    given ``static_heel``, the anatomical foot from it (toe → heel), both sides, into the frames."""
    toe = markers["TOE"]
    component_long_axis_frame(ankle - toe, untorsioned[1], out=uncorrected)
    if static_heel is not None:
        component_long_axis_frame(static_heel - toe, untorsioned[1], out=foot)
    else:
        _turned_into(uncorrected, c.foot_turn, foot)


def _heel(markers: Mapping[str, np.ndarray], p: PigParameters) -> np.ndarray:
    """The heel marker of both sides, lowered to the toe's height plus SoleDelta on a flat-foot side
    (``conventions.flat_heel``)."""
    heel = markers["HEE"]
    if any(p.flat_foot):
        heel = heel.copy()
        for i in np.flatnonzero(p.flat_foot):
            heel[2, i] = markers["TOE"][2, i] + p.sole_delta[i]
    return heel


#: Vicon's sign tables per joint: per component a ``(side, 1)`` column
_ANGLE_SIGNS = {joint: tuple(np.array([ANGLE_SIGNS[joint][side] for side in SIDES], dtype=float).T[:, :, None])
                for joint in _ANGLE_JOINTS}


def _vicon_angles_into(out: np.ndarray, cardan, joint: str, order=(0, 1, 2), flexion_offset: float = 0.0) -> None:
    """``conventions.vicon_angle`` of both sides into ``out`` ``(3, 2, T)``, not yet unwrapped: the YXZ Cardan
    angles ``cardan`` (y, x, z) of ``R_parentᵀ R_child`` in the output order, the flexion offset added, Vicon's
    signs applied."""
    for k, axis in enumerate(order):
        angle = cardan[axis] + flexion_offset if k == 0 and flexion_offset else cardan[axis]
        np.multiply(angle, _ANGLE_SIGNS[joint][k], out=out[k])


def _angles_into(out: Mapping[str, np.ndarray], model: _ModelArrays, R_prog: np.ndarray) -> None:
    """``conventions.leg_angles`` of both sides into ``out`` (by joint): pelvis and foot progression against the
    progression frame, hip, knee (femur to the untorsioned tibia), ankle (torsioned tibia to the foot; 90° offset,
    output order flexion / inversion / rotation).  Not unwrapped: that is done over the whole trial.

    Three Cardan extractions serve the five joints, on rows of the model's frames side by side (_FRAME_ROW):
    femur, tibia → untorsioned tibia, foot (knee, ankle); progression → foot, pelvis; pelvis → femur (hip).
    """
    row = _FRAME_ROW
    knee_ankle = component_cardan_yxz_between(model.rows(row["femur"], row["tibia"] + 2),
                                              model.rows(row["tibia_untorsioned"], row["foot"] + 2))
    _vicon_angles_into(out["Knee"], [e[0:2] for e in knee_ankle], "Knee")
    _vicon_angles_into(out["Ankle"], [e[2:4] for e in knee_ankle], "Ankle", order=(0, 2, 1), flexion_offset=np.pi / 2)
    progression = component_cardan_yxz_between(R_prog.T, model.rows(row["foot"], row["pelvis"] + 1))
    _vicon_angles_into(out["FootProgress"], [e[0:2] for e in progression], "FootProgress", order=(0, 2, 1))
    _vicon_angles_into(out["Pelvis"], [e[2] for e in progression], "Pelvis")
    hip = component_cardan_yxz_between(model.pelvis[:, :, None], model.leg_frames["femur"])
    _vicon_angles_into(out["Hip"], hip, "Hip")


def _nanmean(values: np.ndarray) -> np.ndarray:
    """``np.nanmean`` over the last axis, the same sums and counts without its overhead (NaN, silently, where no
    value is valid)."""
    missing = np.isnan(values)
    return np.where(missing, 0.0, values).sum(axis=-1) / (~missing).sum(axis=-1)


class _FootBone(NamedTuple):
    """Nexus' foot bone of both sides: its length (the mean heel–toe distance less a marker radius), its origin
    in the foot frame (the foot mesh's origin) and the length of the toe bone (a third), ``(2, 1)`` / ``(2, 3)``."""

    length: np.ndarray
    origin: np.ndarray
    toe_length: np.ndarray

    @classmethod
    def of(cls, markers: Mapping[str, np.ndarray], p: PigParameters) -> _FootBone:
        length = _nanmean(component_norm(markers["HEE"] - markers["TOE"]))[:, None] - p.marker_diameter / 2
        return cls(length, length * FOOT_BONE_ORIGIN * _MIRROR_Y, length / 3.0)


#: mirrors the lateral (Y) coordinate on the right: (side, axis)
_MIRROR_Y = np.array([[1.0, MIRROR[side], 1.0] for side in SIDES])


def _bones_into(out: _OutputViews, model: _ModelArrays, c: _LegConstants, foot_bone: _FootBone) -> None:
    """Vicon's bones (``conventions.bone_points`` / ``leg_bones``) with the lengths Nexus uses into ``out``: PEL
    between the hip centres; FE from the knee centre to the hip centre, TI from the ankle centre (knee–ankle
    distance less a fifth of the knee width), FO from the foot mesh's origin (``foot_bone``), TO a third of it
    ahead."""
    hip, knee, ankle = model.centres[:, 0], model.centres[:, 1], model.centres[:, 2]
    pelvis_origin = np.add(hip[:, 0], hip[:, 1])
    pelvis_origin *= 0.5
    np.copyto(out.bone_origins["PEL"], pelvis_origin)
    _bone_ends_into(out.pelvis_ends, pelvis_origin, model.pelvis, component_norm(hip[:, 0] - hip[:, 1]))
    ends, legs = out.bone_ends, model.leg_frames
    _bone_ends_into(ends["FE"], knee, legs["femur"], component_norm(hip - knee))
    _bone_ends_into(ends["TI"], ankle, legs["tibia"], component_norm(knee - ankle) - c.tibia_shortening)
    foot = legs["foot"]
    foot_origin = np.einsum("jis...,sj->is...", foot, foot_bone.origin)
    foot_origin += ankle
    np.copyto(out.bone_origins["FO"], foot_origin)
    _bone_ends_into(ends["FO"], foot_origin, foot, foot_bone.length)
    toe_origin = np.subtract(foot_origin, foot[2] * foot_bone.toe_length)
    np.copyto(out.bone_origins["TO"], toe_origin)
    _bone_ends_into(ends["TO"], toe_origin, foot, foot_bone.toe_length)


def _bone_ends_into(ends: np.ndarray, origin: np.ndarray, R: np.ndarray, length) -> None:
    """The A(nterior), L(ateral), P(roximal) points ``origin + length · (X, Y, Z)`` of a component-first frame,
    into ``ends`` ``(end, component, …)``."""
    np.add(origin, R * length, out=ends)


# --------------------------------------------------------------------------------------------- progression
def progression_frame(trial: Trial, R_pelvis: np.ndarray, pelvis_origin: np.ndarray, sacrum: np.ndarray) -> np.ndarray:
    """Vicon's progression frame ``R_lab_progression`` (X along progression, Z up).

    If LASI moves more than 800 mm between its first and last valid samples, the progression axis is the lab
    axis (±X or ±Y) of the larger displacement; otherwise the pelvis facing direction (SACR → mid-ASIS)
    averaged over 10 % of the frames at the middle of the trial, snapped to ±X or ±Y.
    """
    return _progression_frame(trial.marker("LASI").T, pelvis_origin.T, sacrum.T)


def _frame_along(k: int, sign: float) -> np.ndarray:
    """The progression frame with X along ``sign`` times lab axis ``k``, Z up."""
    x = np.zeros(3)
    x[k] = sign
    z = np.array([0.0, 0.0, 1.0])
    return axes(x, np.cross(z, x), z)


#: the four progression frames (±X, ±Y), made once
_PROGRESSION_FRAMES = {(k, sign): _frame_along(k, sign) for k in (0, 1) for sign in (1.0, -1.0)}


def _progression_frame(lasi: np.ndarray, pelvis_origin: np.ndarray, sacrum: np.ndarray) -> np.ndarray:
    """:func:`progression_frame` from component-first ``(3, T)`` LASI, pelvis origin and sacrum."""
    ok = np.flatnonzero(np.isfinite(lasi).all(axis=0))
    direction = None
    if ok.size >= 2:
        travel = lasi[:, ok[-1]] - lasi[:, ok[0]]
        if np.linalg.norm(travel) > 0.8:
            direction = travel
    if direction is None:
        T = lasi.shape[-1]
        half = max(int(round(0.05 * T)), 1)
        middle = slice(max(T // 2 - half, 0), min(T // 2 + half, T))
        direction = _nanmean(pelvis_origin[:, middle] - sacrum[:, middle])
    k = int(np.argmax(np.abs(direction[:2])))
    sign = float(np.sign(direction[k]) or 1.0)
    frame = _PROGRESSION_FRAMES.get((k, sign))
    return frame.copy() if frame is not None else _frame_along(k, sign)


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
    with np.errstate(invalid="ignore", divide="ignore"):
        m = _model_markers(static)
        lasi, rasi = m["ASI"][:, 0], m["ASI"][:, 1]
        if p.inter_asis == 0.0:
            p = replace(p, inter_asis=float(np.nanmean(component_norm(lasi - rasi))))
        atd = tuple(p.asis_trochanter[i] or asis_trochanter_distance(p.leg_length[i]) for i in range(2))
        p = replace(p, asis_trochanter=atd)
        origin = 0.5 * (lasi + rasi)
        depth = float(np.nanmean(component_norm(origin - m["sacrum"])))
        c = _leg_constants(p, depth)
        model = _ModelArrays.empty(static.n_frames)
        _pelvis_into(m, origin, model.pelvis)
        _legs_into(m, origin, c, model)
        uncorrected, anatomical = model.leg_frames["foot_uncorrected"], model.leg_frames["foot"]
        _feet_into(m, model.centres[:, 2], model.leg_frames["tibia_untorsioned"], c, _heel(m, p), uncorrected,
                   anatomical)
        y, x, _ = component_cardan_yxz_between(uncorrected, anatomical)
        plantar = -np.nanmean(y, axis=-1)
        rotation = -_MIRROR[:, 0] * np.nanmean(x, axis=-1)
    return replace(p, static_plantar_flexion=tuple(float(v) for v in plantar),
                   static_rotation_offset=tuple(float(v) for v in rotation))


# ---------------------------------------------------------------------------------------------------- model
#: frames per window of the model: a window's arrays stay in the cache while they are worked on
_WINDOW = 6144


def _model_window(markers: Mapping[str, np.ndarray], origin: np.ndarray, c: _LegConstants, R_prog: np.ndarray,
                  foot_bone: _FootBone, model: _ModelArrays, out: _OutputViews) -> None:
    """The model on one window of frames: the frames and joint centres into ``model``, the angles (not yet
    unwrapped) and the bones into ``out``, then the frames and centres copied into ``out``."""
    _pelvis_into(markers, origin, model.pelvis)
    _legs_into(markers, origin, c, model)
    legs = model.leg_frames
    _feet_into(markers, model.centres[:, 2], legs["tibia_untorsioned"], c, markers.get("static heel"),
               legs["foot_uncorrected"], legs["foot"])
    _angles_into(out.joint_angles, model, R_prog)
    _bones_into(out, model, c, foot_bone)
    model.copy_into(out)


def _windows(out: _Outputs):
    """The windows of frames the model runs on: ``(frames, model arrays, output views to write into)``; one set
    of model arrays serves every window."""
    T = out.frames.shape[1]
    model = _ModelArrays.empty(min(T, _WINDOW))
    if T <= _WINDOW:
        yield slice(None), model, out.views
        return
    for start in range(0, T, _WINDOW):
        frames = slice(start, min(start + _WINDOW, T))
        yield frames, model.first(frames.stop - start), out.views.window(frames)


def plug_in_gait(trial: Trial, parameters: PigParameters, *, static: bool = False) -> KinematicResult:
    """Plug-in-Gait lower-body kinematics of a trial (see the module docstring), vectorised over frames.

    With ``static=True`` the trial is treated as Nexus treats the static calibration trial: the foot is the
    anatomical foot built directly from the heel in every frame (toe → heel, flat-foot option applied) instead of
    the uncorrected foot turned by the averaged static offsets.

    The quantities of the whole trial (progression frame, Harrington pelvic depth, foot length) come first, then
    the model runs on windows of frames, writing into the outputs; the angles are unwrapped over the whole trial
    at the end.  The outputs are views of three arrays allocated at once (frames, points, angles): keeping one
    output keeps its whole array.

    Raises
    ------
    MissingMarkersError
        Listing every missing Plug-in-Gait marker.
    """
    p = parameters
    if p.inter_asis == 0.0:
        raise SubjectParameterError(f"{p.source or 'subject'}: InterAsisDistance is 0; calibrate with a static "
                                    "trial first (or give the measured distance)")
    if not all(p.asis_trochanter):
        p = replace(p, asis_trochanter=tuple(
            p.asis_trochanter[i] or asis_trochanter_distance(p.leg_length[i]) for i in range(2)))
    with np.errstate(invalid="ignore", divide="ignore"):
        markers = _model_markers(trial)
        lasi, rasi, sacrum = markers["ASI"][:, 0], markers["ASI"][:, 1], markers["sacrum"]
        origin = 0.5 * (lasi + rasi)
        depth = float(_nanmean(component_norm(origin - sacrum))) if p.hjc == "harrington" else None
        c = _leg_constants(p, depth)
        R_prog = _progression_frame(lasi, origin, sacrum)
        foot_bone = _FootBone.of(markers, p)
        if static:
            markers["static heel"] = _heel(markers, p)
        out = _Outputs(trial.n_frames)
        plain = True                           # no NaN and no half-turn step so far: nothing to unwrap
        for frames, model, window in _windows(out):
            m = markers if frames == slice(None) else {name: v[..., frames] for name, v in markers.items()}
            _model_window(m, origin[..., frames], c, R_prog, foot_bone, model, window)
            # checked while the window's angles are in the cache, with the last angles of the window before
            plain = plain and finite_without_turns(out.angles[:, max((frames.start or 0) - 1, 0):frames.stop]
                                                   .transpose(1, 0, 2))
        if not plain:
            unwrap_angles_in_place(out.angles.transpose(1, 0, 2))
    return out.result(R_prog, p, trial.source)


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
