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

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from functools import lru_cache
from operator import itemgetter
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
    component_cross,
    component_norm,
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
        diameter = marker_diameter if marker_diameter is not None else (subject.get("MarkerDiameter")
                                                                        or DEFAULT_MARKER_DIAMETER)
        return cls(body_mass=float(subject.get("Bodymass") or 0.0), leg_length=pair("LegLength"),
                   knee_width=pair("KneeWidth"), ankle_width=pair("AnkleWidth"),
                   asis_trochanter=pair("AsisTrocanterDistance"),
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
# ``(3, side, T)`` with the side axis (L, R), frames ``(3 axes, 3 components, side, T)``, so that one operation serves
# both sides (often both segments) at once.  The markers are gathered and checked once; the quantities of the whole
# trial come first; then the model runs on windows of a few thousand frames whose arrays stay in the cache
# (_ModelArrays, reused) and are copied into the output arrays at the end of each window (_Outputs: three blocks
# allocated at once, handed out as views).  On a few frames a call costs what its numpy operations cost to set up,
# several times more for an operation on strided or broadcast arrays than on contiguous ones, and twice as much for
# an ``einsum`` as for a ``vecdot``: the arrays are then laid out with contiguous component rows (_FEW), the sums
# of products are ``vecdot`` (_dot), the cross products take rotated views of a component-extended copy (four
# operations instead of nine, _cross) and the angles of all joints come from one set of Cardan extractions.  The
# results equal those of the time-first formulation with ``conventions`` (tests/test_pig_speed_equivalence.py).

#: the leg markers, gathered for both sides in this order (then SACR, LPSI, RPSI where the trial has them); KNE and
#: ANK side by side: the lateral markers of the femur and the tibia, whose frames are made together
_LEG_MARKERS = ("ASI", "THI", "TIB", "KNE", "ANK", "TOE", "HEE")
_PELVIS_MARKERS = ("SACR", "LPSI", "RPSI")
#: +1 left, −1 right, broadcasting against one component ``(side, T)``
_MIRROR = np.array([[MIRROR["L"]], [MIRROR["R"]]])
#: frames per transposing copy of the marker columns (keeps each copy in the cache)
_GATHER_CHUNK = 1024
#: up to this many frames the arrays are laid out for operations that are cheap to set up (contiguous rows)
_FEW = 64
#: the frames of both sides (L, R) as Plug-in-Gait lists them after the pelvis
_LEG_FRAMES = ("femur", "tibia", "tibia_untorsioned", "foot", "foot_uncorrected")
#: the first row of each frame (of both sides) in the arrays of frames, in an order that puts the pairs of the angles
#: side by side: femur, tibia | untorsioned tibia, foot (knee, ankle) and foot, pelvis (against the progression)
_FRAME_ROW = {"femur": 0, "tibia": 2, "tibia_untorsioned": 4, "foot": 6, "pelvis": 8, "foot_uncorrected": 9}
_N_FRAMES = 1 + 2 * len(_LEG_FRAMES)
#: the (parent, child) pairs of the angles, side by side: knee L, R and ankle L, R (femur, tibia → untorsioned
#: tibia, foot), foot progression L, R and pelvis (progression → foot, pelvis), hip L, R (pelvis → femur)
_PAIR = {"Knee": (0, 1), "Ankle": (2, 3), "FootProgress": (4, 5), "Pelvis": (6, 6), "Hip": (7, 8)}
_N_PAIRS = 9
#: Vicon's bone points of both sides in the output, after the joint centres and the pelvis (FE/TI O: knee, ankle)
_LEG_POINTS = ("FEA", "FEL", "FEP", "TIA", "TIL", "TIP", "FOO", "FOA", "FOL", "FOP", "TOO", "TOA", "TOL", "TOP")
_JOINTS = ("HJC", "KJC", "AJC")
_ANGLE_JOINTS = ("Pelvis", "Hip", "Knee", "Ankle", "FootProgress")


def _per_side(values) -> np.ndarray:
    """A (left, right) pair as a column ``(2, 1)`` that broadcasts against one component ``(side, T)``."""
    return np.asarray(values, dtype=float).reshape(2, 1)


def _component_block(markers: np.ndarray, columns: tuple[int, ...]) -> np.ndarray:
    """Columns of a marker array ``(T, N, 3)`` as one component-first block ``(len(columns), 3, T)``: runs of
    adjacent columns copied as slices, a chunk of frames at a time (a take of the scattered columns costs several
    times more on a long trial)."""
    T = markers.shape[0]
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
def _columns(labels: tuple[str, ...]) -> tuple[tuple[int, ...], tuple[str, ...], np.ndarray] | None:
    """The columns of the leg markers (_LEG_NAMES) then of the pelvis markers present, those pelvis markers and the
    columns as an index array; None when a leg marker is absent.  The first of a repeated label counts (as
    ``labels.index``); kept for the next trial with the same labels (a stream of one-frame trials)."""
    column = {}
    for k, name in enumerate(labels):
        column.setdefault(name, k)
    if not all(name in column for name in _LEG_NAMES):
        return None
    pelvis_names = tuple(name for name in _PELVIS_MARKERS if name in column)
    columns = tuple(column[name] for name in _LEG_NAMES + pelvis_names)
    index = np.array(columns)
    index.flags.writeable = False
    return columns, pelvis_names, index


def _model_markers(trial: Trial) -> dict[str, np.ndarray]:
    """The Plug-in-Gait markers of both sides, component first: ``{"ASI": (3, 2, T), …, "HEE": …}`` (L, R), and
    ``"sacrum"`` ``(3, T)``: SACR, else the mid-PSIS (as ``conventions.sacrum_marker``).  On a few frames each
    marker is one contiguous array (one take, one transposing copy).

    One copy of the needed columns, checked once: a missing marker or one without a valid sample raises, through
    ``Trial.require``, the :class:`MissingMarkersError` naming every one, as ``conventions.model_markers`` does.
    """
    needed = REQUIRED_MARKERS + ("LHEE", "RHEE")
    columns = _columns(trial.labels)
    if columns is None:
        trial.require(needed, purpose="Plug-in-Gait")               # raises, naming every missing marker
    columns, pelvis_names, index = columns
    T, n_legs = trial.n_frames, len(_LEG_NAMES)
    if T <= _FEW:
        taken = trial.markers[:, index]                             # (T, marker, 3)
        valid = np.isfinite(taken[..., 0]).any(axis=0).tolist()     # Trial.require's test, on the copy
        legs = taken[:, :n_legs].reshape(T, len(SIDES), len(_LEG_MARKERS), 3).transpose(2, 3, 1, 0).copy()
        markers = dict(zip(_LEG_MARKERS, legs))                     # (marker, component, side, T)
        knee = _LEG_MARKERS.index("KNE")
        markers["KNE ANK"] = legs[knee:knee + 2].transpose(1, 0, 2, 3)          # (component, KNE/ANK, side, T)
        pelvis_rows = taken[:, n_legs:].transpose(1, 2, 0)
    else:
        block = _component_block(trial.markers, columns)
        valid = np.isfinite(block[:, 0]).any(axis=-1).tolist()
        legs = block[:n_legs].reshape(len(SIDES), len(_LEG_MARKERS), 3, T)
        markers = {name: legs[:, k].swapaxes(0, 1) for k, name in enumerate(_LEG_MARKERS)}
        knee = _LEG_MARKERS.index("KNE")
        markers["KNE ANK"] = legs[:, knee:knee + 2].transpose(2, 1, 0, 3)
        pelvis_rows = block[n_legs:]
    if not all(valid[:n_legs]):
        trial.require(needed, purpose="Plug-in-Gait")               # raises, naming every empty marker
    pelvis = {name: (row, ok) for name, row, ok in zip(pelvis_names, pelvis_rows, valid[n_legs:])}
    if "SACR" in pelvis and pelvis["SACR"][1]:
        markers["sacrum"] = pelvis["SACR"][0]
    else:
        if not (pelvis.get("LPSI", (None, False))[1] and pelvis.get("RPSI", (None, False))[1]):
            trial.require(["LPSI", "RPSI"], purpose="the Plug-in-Gait pelvis (SACR or LPSI and RPSI)")  # raises
        markers["sacrum"] = 0.5 * (pelvis["LPSI"][0] + pelvis["RPSI"][0])
    return markers


class _LegConstants(NamedTuple):
    """The model's per-side constants, from the parameters once per call: ``(2, 1)`` columns (left, right) that
    broadcast against one component ``(side, T)``, or vectors and rotations laid out for _dot."""

    hip_local: np.ndarray            # (axis, 1, side, 1): the hip centre in the pelvis frame, laid out for _dot
    knee_offset: np.ndarray          # the chord's (width + marker diameter) / 2
    knee_offset_squared: np.ndarray
    ankle_offset: np.ndarray
    ankle_offset_squared: np.ndarray
    thigh_rotation: np.ndarray | None  # the chord's turn β (None: none)
    shank_rotation: np.ndarray | None
    untorsion: np.ndarray | None     # the ankle-axis tibia to the untorsioned tibia (None: same), and
    foot_turn: np.ndarray            # the uncorrected foot to the foot (static offsets): _turned_into's layout
    tibia_shortening: np.ndarray     # the TI bone is the knee-ankle distance less a fifth of the knee width


def _turn_layout(turn: np.ndarray) -> np.ndarray:
    """Rotations per side ``(side, k, j)`` laid out ``(k, j, 1, side, 1)`` for _turned_into."""
    return np.ascontiguousarray(turn.transpose(1, 2, 0)[:, :, None, :, None])


@lru_cache(maxsize=16)
def _leg_constants(p: PigParameters, depth: float | None) -> _LegConstants:
    """The constants of ``p`` (read-only arrays, kept for the next call with the same parameters)."""
    # The signs of the ThighRotation / ShankRotation / TibialTorsion offsets follow the best agreement with
    # Vicon Workstation outputs of c3d.org sample 09 (the only bundled trial where they are non-zero); they
    # are not verified to Plug-in-Gait's precision (see tests/test_pig.py).  Vicon stores the static offsets
    # with plantar flexion positive and the rotation mirrored on the right.
    mirror = _MIRROR[:, 0]
    knee_offset = (_per_side(p.knee_width) + p.marker_diameter) / 2
    ankle_offset = (_per_side(p.ankle_width) + p.marker_diameter) / 2
    constants = _LegConstants(
        hip_local=np.array([hip_joint_centre_local(p, side, depth) for side in SIDES]).T[:, None, :, None],
        knee_offset=knee_offset, knee_offset_squared=knee_offset * knee_offset,
        ankle_offset=ankle_offset, ankle_offset_squared=ankle_offset * ankle_offset,
        thigh_rotation=-_MIRROR * _per_side(p.thigh_rotation) if any(p.thigh_rotation) else None,
        shank_rotation=-_MIRROR * _per_side(p.shank_rotation) if any(p.shank_rotation) else None,
        untorsion=_turn_layout(rot_z(mirror * np.asarray(p.tibial_torsion))) if any(p.tibial_torsion) else None,
        foot_turn=_turn_layout(rot_y(-np.asarray(p.static_plantar_flexion))
                               @ rot_x(-mirror * np.asarray(p.static_rotation_offset))),
        tibia_shortening=0.2 * _per_side(p.knee_width))
    for value in constants:
        if value is not None:
            value.flags.writeable = False
    return constants


class _ModelArrays(NamedTuple):
    """The frames and joint centres of a window of frames in contiguous arrays, component first: the model reads
    them many times (reading the interleaved output arrays costs several times more), then copies them out.

    The frames are ``(row, component, axis, T)`` (rows as _FRAME_ROW), whose copy into the ``(row, T, 3, 3)``
    output is a plain transposition of two axes.  On a few frames (``few``) they are ``(axis, component, row, T)``
    instead, so that each component row of a frame, or of frames side by side, is contiguous, with the progression
    frame as a last row (see _angles_into), and the bone points have arrays of their own (one transposing copy each
    instead of a strided write per operation)."""

    frames: np.ndarray
    centres: np.ndarray                   # (component, joint, side, T): HJC, KJC, AJC
    leg_points: np.ndarray | None         # (point, component, side, T), as _LEG_POINTS (few only)
    pelvis_points: np.ndarray | None      # (point, component, T): PELO, PELA, PELL, PELP (few only)
    few: bool
    pelvis: np.ndarray                    # view (axis, component, T)
    leg_frames: dict[str, np.ndarray]     # views (axis, component, side, T)

    @classmethod
    def of(cls, arrays: tuple[np.ndarray | None, ...], few: bool) -> _ModelArrays:
        """The model's arrays from ``arrays`` (frames … pelvis points, in the order of the fields)."""
        rows = _frame_rows(arrays[0], few)
        legs = {name: rows[:, :, row:row + 2] for name, row in _FRAME_ROW.items() if name != "pelvis"}
        return cls(*arrays, few, rows[:, :, _FRAME_ROW["pelvis"]], legs)

    @classmethod
    def empty(cls, n_frames: int) -> _ModelArrays:
        n, few = n_frames, n_frames <= _FEW
        frames = np.empty((3, 3, _N_FRAMES + 1, n) if few else (_N_FRAMES, 3, 3, n))
        points = (np.empty((len(_LEG_POINTS), 3, 2, n)), np.empty((4, 3, n))) if few else (None, None)
        return cls.of((frames, np.empty((3, len(_JOINTS), 2, n))) + points, few)

    def rows(self, start: int, stop: int) -> np.ndarray:
        """Frames ``start:stop`` (rows as _FRAME_ROW) as one component-first array ``(axis, component, row, T)``."""
        return _frame_rows(self.frames, self.few)[:, :, start:stop]

    def first(self, n: int) -> _ModelArrays:
        """The arrays of the first ``n`` frames (a shorter last window)."""
        if n == self.frames.shape[-1]:
            return self
        return _ModelArrays.of(tuple(None if a is None else a[..., :n] for a in self[:4]), self.few)

    def point_targets(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where the bones go, ``(pelvis points, leg points)`` (see _bones_into): on a few frames the model's arrays,
        otherwise straight into (a window of) the output points ``points``, as they are not read again."""
        if self.few:
            return self.pelvis_points, self.leg_points
        n = points.shape[1]
        return points[6:10].transpose(0, 2, 1), points[10:].reshape(len(_LEG_POINTS), 2, n, 3).transpose(0, 3, 1, 2)

    def copy_into(self, frames: np.ndarray, points: np.ndarray) -> None:
        """The frames, centres (and bone points) into (a window of) the interleaved output arrays.  On a few frames
        one transposing copy each; otherwise the centres one component at a time, whose copies loop over the frames
        (a transposing copy into ``(…, T, 3)`` loops over the three components innermost)."""
        n = self.frames.shape[-1]
        if self.few:
            np.copyto(frames, self.frames[:, :, :_N_FRAMES].transpose(2, 3, 1, 0))
            np.copyto(points[:2 * len(_JOINTS)], self.centres.reshape(3, -1, n).transpose(1, 2, 0))
            np.copyto(points[6:10], self.pelvis_points.transpose(0, 2, 1))
            np.copyto(points[10:].reshape(len(_LEG_POINTS), 2, n, 3), self.leg_points.transpose(0, 2, 3, 1))
            return
        np.copyto(frames.reshape(-1, n, 9), self.frames.reshape(-1, 9, n).transpose(0, 2, 1))
        for k in range(3):
            np.copyto(points[:2 * len(_JOINTS), :, k], self.centres[k].reshape(-1, n))


def _frame_rows(frames: np.ndarray, few: bool) -> np.ndarray:
    """The model's frames as ``(axis, component, row, T)`` (a view)."""
    return frames if few else frames.transpose(2, 1, 0, 3)


class _Outputs:
    """The model's output arrays, allocated at once as three blocks (frames, points, angles; one allocation each
    instead of sixty).  Every output handed out is a C-contiguous ``(T, 3)`` or ``(T, 3, 3)`` view of a block."""

    def __init__(self, n_frames: int):
        T = n_frames
        self.frames = np.empty((_N_FRAMES, T, 3, 3))                                 # rows as _FRAME_ROW
        self.points = np.empty((2 * len(_JOINTS) + 4 + 2 * len(_LEG_POINTS), T, 3))  # centres, PEL*, _LEG_POINTS
        self.angles = np.empty((2 * len(_ANGLE_JOINTS), T, 3))                       # side, _ANGLE_JOINTS

    def window(self, frames: slice) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The frames, points and angles of the frames ``frames`` (views; ``slice(None)``: the arrays)."""
        if frames == slice(None):
            return self.frames, self.points, self.angles
        return self.frames[:, frames], self.points[:, frames], self.angles[:, frames]

    def result(self, R_prog: np.ndarray, p: PigParameters, source: str) -> KinematicResult:
        """The outputs by Vicon's names, in Plug-in-Gait's order (FEO and TIO are the knee and ankle centres)."""
        points = _POINT_VIEWS(list(self.points))                     # FEO and KJC, TIO and AJC: the same view
        return KinematicResult(dict(zip(ANGLE_NAMES, self.angles)), dict(zip(_POINT_NAMES, points)),
                               dict(zip(_CENTRE_NAMES, points[len(_POINT_NAMES):])),
                               dict(zip(_FRAME_NAMES, _FRAME_VIEWS(self.frames))), R_prog, p, source)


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
_FRAME_NAMES, _CENTRE_NAMES, _POINT_NAMES = (tuple(name for name, _ in rows)
                                             for rows in (_FRAME_ROWS, _CENTRE_ROWS, _POINT_ROWS))
#: the output views of a block in one call: the frames; the segment points, then the joint centres
_FRAME_VIEWS = itemgetter(*(row for _, row in _FRAME_ROWS))
_POINT_VIEWS = itemgetter(*(row for _, row in _POINT_ROWS + _CENTRE_ROWS))


def _dot(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``Σ_k a[k] b[k]`` over the first axis of both, the other axes broadcast (``component_dot``), optionally into
    ``out``: on a few frames a ``vecdot`` (half the setup of an ``einsum``), otherwise one ``einsum`` contraction (a
    single pass without temporaries; ``vecdot``'s inner loop would run over the three components instead of the
    frames)."""
    if max(a.shape[-1], b.shape[-1]) <= _FEW:
        return np.vecdot(a, b, axis=0, out=out)
    return np.einsum("k...,k...->...", a, b, out=out)


def _norm(v: np.ndarray) -> np.ndarray:
    """``|v|`` of component-first vectors."""
    return np.sqrt(_dot(v, v))


def _unit(v: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``v / |v|`` of component-first vectors (NaN where ``v`` is NaN or zero), optionally into ``out``."""
    return np.divide(v, _norm(v), out=out)


def _cross(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``a × b`` of component-first vectors of one shape (as ``component_cross``), optionally into ``out``.  On a few
    frames from rotated views of one copy of both extended to the components (0, 1, 2, 0, 1): ``a[1:4] b[2:5] −
    a[2:5] b[1:4]``, the same products and differences in four operations instead of nine."""
    if a.shape[-1] > _FEW:
        return component_cross(a, b, out=out)
    ab = np.concatenate((a, a[:2], b, b[:2]))                     # a: rows 0-4, b: rows 5-9
    product = np.multiply(ab[1:4], ab[7:10], out=out)
    product -= ab[2:5] * ab[6:9]
    return product


def _pelvis_into(markers: Mapping[str, np.ndarray], origin: np.ndarray, out: np.ndarray) -> None:
    """``conventions.pelvis_frame`` component first (origin mid-ASIS, Y = LASI − RASI, X ⟂ Y from the sacrum
    towards the origin, Z = X × Y), written into ``out`` ``(3, 3, T)``."""
    y = _unit(markers["ASI"][:, 0] - markers["ASI"][:, 1], out=out[1])
    back_to_front = origin - markers["sacrum"]
    back_to_front -= _dot(back_to_front, y) * y
    x = _unit(back_to_front, out=out[0])
    _cross(x, y, out=out[2])


def _chord_into(joint_marker: np.ndarray, top_joint: np.ndarray, stick: np.ndarray, offset: np.ndarray,
                offset_squared: np.ndarray, beta: np.ndarray | None, out: np.ndarray) -> np.ndarray:
    """``frames.component_chord`` into ``out``: the joint centre at ``offset`` from ``joint_marker``, at right
    angles to the chord from ``top_joint``, in the plane of ``stick`` (turned by ``beta`` about the chord).  Without
    a turn the direction across is scaled by ``across / |E|`` at once: one operation on the three components."""
    X = top_joint - joint_marker
    T = stick - joint_marker
    length2 = _dot(X, X)
    E = X * _dot(X, T)                 # X × (X × T) = X (X · T) − T |X|²
    E -= T * length2
    along = offset_squared / length2
    across = np.maximum(1.0 - along, 0.0)
    np.sqrt(across, out=across)
    across *= offset
    if beta is None:
        across /= _norm(E)
    else:
        E = _unit(E)
        E = np.cos(beta) * E + np.sin(beta) * _cross(_unit(X), E)
    E *= across
    X *= along
    X += joint_marker
    return np.add(X, E, out=out)


def _segment_frames_into(top: np.ndarray, bottom: np.ndarray, lateral_marker: np.ndarray, out: np.ndarray) -> None:
    """Frames of both sides with Z = top − bottom (proximal), X ⟂ plane(top, bottom, marker) anterior, Y = Z × X
    (left), written into ``out`` ``(3, 3, …, 2, T)`` (sides last but one)."""
    z = _unit(top - bottom, out=out[2])
    normal = _cross(lateral_marker - top, z)
    x = np.divide(normal, _norm(normal) * _MIRROR, out=out[0])      # the unit normal, anterior (−n on R)
    _cross(z, x, out=out[1])


def _long_axis_frame_into(z: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
    """``frames.component_long_axis_frame`` into ``out``: Z along ``z``, X = unit(y × Z), Y = Z × X."""
    z = _unit(z, out=out[2])
    x = _unit(_cross(y, z), out=out[0])
    _cross(z, x, out=out[1])


def _turned_into(R: np.ndarray, turn: np.ndarray, out: np.ndarray) -> None:
    """``R_lab_segment @ turn`` of component-first frames of both sides with a constant rotation per side, ``turn``
    laid out ``(k, j, 1, side, 1)`` (_contracted): axis j of the result is ``Σ_k turn[k, j] · axis k``."""
    _dot(R[:, None], turn, out=out)


def _legs_into(markers: Mapping[str, np.ndarray], pelvis_origin: np.ndarray, c: _LegConstants,
               model: _ModelArrays) -> None:
    """Hip, knee and ankle centres of both sides (HJC, KJC, AJC) and the femur, tibia and untorsioned tibia into
    the model's arrays."""
    centres, frames = model.centres, model.leg_frames
    hjc = _dot(model.pelvis[:, :, None], c.hip_local, out=centres[:, 0])                  # to the lab
    hjc += pelvis_origin[:, None]
    kjc = _chord_into(markers["KNE"], hjc, markers["THI"], c.knee_offset, c.knee_offset_squared, c.thigh_rotation,
                      centres[:, 1])
    _chord_into(markers["ANK"], kjc, markers["TIB"], c.ankle_offset, c.ankle_offset_squared, c.shank_rotation,
                centres[:, 2])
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
    _long_axis_frame_into(ankle - toe, untorsioned[1], uncorrected)
    if static_heel is not None:
        _long_axis_frame_into(static_heel - toe, untorsioned[1], foot)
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


def _angle_table() -> tuple[np.ndarray, np.ndarray]:
    """``conventions.vicon_angle`` as a table over the output rows ``(side · joint, component)``: the index of its
    Cardan angle among the (y, x, z) × pair angles, in Vicon's output order (flexion, inversion, rotation at the
    ankle and the foot progression), and Vicon's sign."""
    index, sign = [], []
    for s, side in enumerate(SIDES):
        for joint in _ANGLE_JOINTS:
            order = (0, 2, 1) if joint in ("Ankle", "FootProgress") else (0, 1, 2)
            index.append([axis * _N_PAIRS + _PAIR[joint][s] for axis in order])
            sign.append(ANGLE_SIGNS[joint][side])
    return np.array(index), np.array(sign, dtype=float)[:, :, None]


_ANGLE_INDEX, _ANGLE_SIGN = _angle_table()
#: the pairs as three groups of parent and child frames side by side in the model's frames (_FRAME_ROW): femur, tibia
#: → untorsioned tibia, foot; progression → foot, pelvis; pelvis → femur
_PAIR_GROUPS = (slice(0, 4), slice(4, 7), slice(7, 9))
#: the output angles of each group one (row, component) at a time: (row, component, Cardan axis, pair, sign)
_ANGLE_COPIES = tuple(tuple((row, k, *divmod(int(_ANGLE_INDEX[row, k]), _N_PAIRS), float(_ANGLE_SIGN[row, k, 0]))
                            for row in range(_ANGLE_INDEX.shape[0]) for k in range(3)
                            if _ANGLE_INDEX[row, k] % _N_PAIRS in range(pairs.start, pairs.stop))
                      for pairs in _PAIR_GROUPS)
#: the parent and the child frame of each pair (_PAIR) as rows of the model's frames (_FRAME_ROW), the progression
#: frame after the others
_PAIR_PARENTS = np.array([0, 1, 2, 3, _N_FRAMES, _N_FRAMES, _N_FRAMES, 8, 8])
_PAIR_CHILDREN = np.array([4, 5, 6, 7, 6, 7, 8, 0, 1])


def _cardan_terms_into(out: np.ndarray, R_lab_parent: np.ndarray, R_lab_child: np.ndarray) -> None:
    """The five entries of ``R_parentᵀ R_child`` that the YXZ Cardan angles need
    (``component_cardan_yxz_between``) into ``out`` ``(5, pair, T)``: (0, 2), (1, 2), (2, 2), then (1, 0), (1, 1);
    the frames ``(axis, component, pair, T)``, the parent's pair and time axes possibly of length 1."""
    _dot(R_lab_parent.swapaxes(0, 1), R_lab_child[2][:, None], out=out[0:3])
    _dot(R_lab_parent[1][:, None], R_lab_child[:2].swapaxes(0, 1), out=out[3:5])


def _cardan_into(out: np.ndarray, terms: np.ndarray) -> None:
    """The YXZ Cardan angles ``(y, x, z)`` from the entries ``terms`` of _cardan_terms_into, into ``out``
    (``component_cardan_yxz_between``)."""
    y, x, z = out
    np.arctan2(terms[0], terms[2], out=y)
    np.negative(terms[1], out=x)
    np.maximum(x, -1.0, out=x)                  # clipped (as np.clip, NaN kept)
    np.minimum(x, 1.0, out=x)
    np.arcsin(x, out=x)
    np.arctan2(terms[3], terms[4], out=z)


def _angles_into(out: np.ndarray, model: _ModelArrays, R_prog: np.ndarray, check: bool,
                 before: np.ndarray | None) -> bool:
    """``conventions.leg_angles`` of both sides into ``out`` (a window of the output angles, not yet unwrapped:
    that is done over the whole trial): pelvis and foot progression against the progression frame, hip, knee
    (femur to the untorsioned tibia), ankle (torsioned tibia to the foot; output order flexion / inversion /
    rotation).  With ``check``, returns whether they hold no NaN and no half-turn step from ``before`` on (the
    Cardan angles of the last frame of the window before, _cardan_of, or None), else False.

    The YXZ Cardan angles of the nine rotations between frames (pairs as _PAIR) go side by side as ``(y, x, z,
    pair, T)``, the ankle's 90° offset added, and _ANGLE_INDEX and _ANGLE_SIGN order and sign them as Vicon's.  On
    a few frames the parent and child frames of all pairs are gathered, so that two contractions, one extraction of
    the Cardan angles and one signed take serve every joint of both sides.  Otherwise the pairs go by group
    (_PAIR_GROUPS), each group's entries and angles used (and checked) while they are in the cache.
    """
    n, ankle = model.centres.shape[-1], slice(_PAIR["Ankle"][0], _PAIR["Ankle"][1] + 1)
    if model.few:
        frames, terms, cardan = model.frames, np.empty((5, _N_PAIRS, n)), np.empty((3, _N_PAIRS, n))
        np.copyto(frames[:, :, _N_FRAMES], R_prog.T[:, :, None])
        _cardan_terms_into(terms, frames[:, :, _PAIR_PARENTS], frames[:, :, _PAIR_CHILDREN])
        _cardan_into(cardan, terms)
        cardan[0, ankle] += np.pi / 2                               # the ankle's flexion offset
        np.multiply(cardan.reshape(3 * _N_PAIRS, -1)[_ANGLE_INDEX], _ANGLE_SIGN, out=out.transpose(0, 2, 1))
        return check and _without_turns(cardan, before)
    row = _FRAME_ROW
    groups = ((model.rows(row["femur"], row["tibia"] + 2), model.rows(row["tibia_untorsioned"], row["foot"] + 2)),
              (R_prog.T[:, :, None, None], model.rows(row["foot"], row["pelvis"] + 1)),
              (model.pelvis[:, :, None], model.leg_frames["femur"]))
    for pairs, (parent, child), copies in zip(_PAIR_GROUPS, groups, _ANGLE_COPIES):
        terms, cardan = np.empty((5, pairs.stop - pairs.start, n)), np.empty((3, pairs.stop - pairs.start, n))
        _cardan_terms_into(terms, parent, child)
        _cardan_into(cardan, terms)
        if pairs.start <= ankle.start < pairs.stop:
            cardan[0, ankle.start - pairs.start:ankle.stop - pairs.start] += np.pi / 2
        for row_out, k, axis, pair, sign in copies:
            np.multiply(cardan[axis, pair - pairs.start], sign, out=out[row_out, :, k])
        check = check and _without_turns(cardan, None if before is None else before[:, pairs])
    return check


def _without_turns(angles: np.ndarray, before: np.ndarray | None) -> bool:
    """``finite_without_turns`` of output angles, on their Cardan angles ``angles`` ``(…, T)`` (_angles_into)
    preceded by ``before`` ``(…)`` (those of the frame before, or None): no NaN and every step below 3 rad.  Every
    Cardan angle is an output angle and the signs change no step's size."""
    if before is not None:
        step = angles[..., 0] - before
        if not (step.max() < 3.0 and step.min() > -3.0):
            return False
    if angles.shape[-1] < 2:
        return True
    step = np.diff(angles, axis=-1)
    return bool(step.max() < 3.0 and step.min() > -3.0)


def _cardan_of(angles: np.ndarray) -> np.ndarray:
    """The Cardan angles ``(3, pair)`` (as _angles_into) of output angles ``(row, component)`` of one frame."""
    cardan = np.empty(3 * _N_PAIRS)
    cardan[_ANGLE_INDEX] = angles * _ANGLE_SIGN[..., 0]
    return cardan.reshape(3, _N_PAIRS)


def _nanmean(values: np.ndarray) -> np.ndarray:
    """``np.nanmean`` over the last axis, the same sums and counts without its overhead (NaN, silently, where no
    value is valid): one value is its own mean, and a finite sum has no NaN to leave out."""
    if values.shape[-1] == 1:
        return values[..., 0]
    total = values.sum(axis=-1)
    if np.isfinite(total).all():
        return total / values.shape[-1]
    missing = np.isnan(values)
    return np.where(missing, 0.0, values).sum(axis=-1) / (~missing).sum(axis=-1)


#: the foot bone's origin in the foot frame, in foot lengths, of both sides (lateral coordinate mirrored on the right)
_FOOT_BONE_ORIGIN = FOOT_BONE_ORIGIN * np.array([[1.0, MIRROR[side], 1.0] for side in SIDES])


class _FootBone(NamedTuple):
    """Nexus' foot bone of both sides: its length (the mean heel–toe distance less a marker radius), its origin
    in the foot frame (the foot mesh's origin, laid out ``(axis, 1, side, 1)`` for _dot) and the length of the toe
    bone (a third), ``(2, 1)``; ``lengths`` holds both lengths (foot, toe) to broadcast against the ends of both
    bones."""

    length: np.ndarray
    origin: np.ndarray
    toe_length: np.ndarray
    lengths: np.ndarray                   # (bone, 1, 1, side, 1)

    @classmethod
    def of(cls, markers: Mapping[str, np.ndarray], p: PigParameters) -> _FootBone:
        length = _nanmean(_norm(markers["HEE"] - markers["TOE"]))[:, None] - p.marker_diameter / 2
        toe_length = length / 3.0
        return cls(length, (length * _FOOT_BONE_ORIGIN).T[:, None, :, None], toe_length,
                   np.concatenate((length, toe_length)).reshape(2, 1, 1, 2, 1))


def _bones_into(model: _ModelArrays, c: _LegConstants, foot_bone: _FootBone, pelvis_points: np.ndarray,
                leg_points: np.ndarray) -> None:
    """Vicon's bones (``conventions.bone_points`` / ``leg_bones``) with the lengths Nexus uses into ``pelvis_points``
    ``(point O A L P, component, T)`` and ``leg_points`` ``(point, component, side, T)`` (_LEG_POINTS): the origin
    and ``origin + length · (X, Y, Z)`` (A, L, P), each point written once.  PEL between the hip centres; FE from
    the knee centre to the hip centre, TI from the ankle centre (knee–ankle distance less a fifth of the knee
    width), FO from the foot mesh's origin (``foot_bone``), TO a third of it ahead; the bones of a kind of both
    sides, and FE with TI, FO with TO, in one operation each."""
    centres, n = model.centres, model.centres.shape[-1]
    hip = centres[:, 0]
    pelvis_origin = np.add(hip[:, 0], hip[:, 1])
    pelvis_origin *= 0.5
    np.copyto(pelvis_points[0], pelvis_origin)
    np.add(model.pelvis * _norm(hip[:, 0] - hip[:, 1]), pelvis_origin, out=pelvis_points[1:])
    # FE and TI: (bone, end, component, side, T) from the knee and the ankle centres
    lengths = _norm(centres[:, 0:2] - centres[:, 1:3])
    lengths[1] -= c.tibia_shortening
    femur_tibia = model.rows(_FRAME_ROW["femur"], _FRAME_ROW["tibia"] + 2).reshape(3, 3, 2, 2, n)
    _bone_ends_into(leg_points[0:6].reshape(2, 3, 3, 2, n), femur_tibia.transpose(2, 0, 1, 3, 4),
                    lengths[:, None, None], centres[:, 1:3].transpose(1, 0, 2, 3)[:, None], model.few)
    # FO and TO: (bone, point O A L P, component, side, T)
    foot = model.leg_frames["foot"]
    origins = np.empty((2, 3, 2, n))
    foot_origin = _dot(foot, foot_bone.origin, out=origins[0])
    foot_origin += centres[:, 2]
    np.multiply(foot[2], foot_bone.toe_length, out=origins[1])
    np.subtract(foot_origin, origins[1], out=origins[1])
    feet = leg_points[6:14].reshape(2, 4, 3, 2, n)
    np.copyto(feet[:, 0], origins)
    _bone_ends_into(feet[:, 1:], foot[None], foot_bone.lengths, origins[:, None], model.few)


def _bone_ends_into(ends: np.ndarray, R: np.ndarray, length: np.ndarray, origin: np.ndarray, few: bool) -> None:
    """The A(nterior), L(ateral), P(roximal) points ``origin + length · (X, Y, Z)`` of bones into ``ends`` ``(bone,
    end, component, …)``, the frames ``R`` ``(bone or 1, axis, component, …)``: all bones at once on a few frames,
    otherwise bone by bone (each bone's products are added while they are in the cache)."""
    if few:
        np.add(R * length, origin, out=ends)
        return
    for bone in range(len(ends)):
        np.add(R[bone % len(R)] * length[bone], origin[bone], out=ends[bone])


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
    T = lasi.shape[-1]
    direction = None
    if T >= 2:                                                      # else LASI has no two valid samples
        ok = np.flatnonzero(np.isfinite(lasi).all(axis=0))
        if ok.size >= 2:
            travel = lasi[:, ok[-1]] - lasi[:, ok[0]]
            if math.sqrt(travel @ travel) > 0.8:                   # np.linalg.norm's sum, without its overhead
                direction = travel
    if direction is None:
        half = max(int(round(0.05 * T)), 1)
        middle = slice(max(T // 2 - half, 0), min(T // 2 + half, T))
        direction = _nanmean(pelvis_origin[:, middle] - sacrum[:, middle])
    k, sign = _dominant_axis(float(direction[0]), float(direction[1]))
    frame = _PROGRESSION_FRAMES.get((k, sign))
    return frame.copy() if frame is not None else _frame_along(k, sign)


def _dominant_axis(dx: float, dy: float) -> tuple[int, float]:
    """``k = argmax(|d[:2]|)`` and ``sign(d[k])`` or 1 where it is 0, as numpy gives them (a NaN counts as the
    maximum and is its own sign), on two floats."""
    ax, ay = abs(dx), abs(dy)
    k = 1 if ay > ax or (ay != ay and ax == ax) else 0
    value = (dx, dy)[k]
    return k, 1.0 if value > 0 else -1.0 if value < 0 else value if value != value else 1.0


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
                  foot_bone: _FootBone, model: _ModelArrays, out: tuple[np.ndarray, np.ndarray, np.ndarray],
                  check: bool, before: np.ndarray | None) -> bool:
    """The model on one window of frames: the frames, joint centres and bones into ``model`` (or the bones straight
    into the output), then copied with the angles (not yet unwrapped) into the output views ``out`` (frames,
    points, angles); with ``check``, whether the angles need no unwrapping (see _angles_into), else False."""
    _pelvis_into(markers, origin, model.pelvis)
    _legs_into(markers, origin, c, model)
    legs = model.leg_frames
    _feet_into(markers, model.centres[:, 2], legs["tibia_untorsioned"], c, markers.get("static heel"),
               legs["foot_uncorrected"], legs["foot"])
    frames, points, angles = out
    plain = _angles_into(angles, model, R_prog, check, before)
    _bones_into(model, c, foot_bone, *model.point_targets(points))
    model.copy_into(frames, points)
    return plain


def _windows(n_frames: int):
    """The windows of frames the model runs on: ``(frames, model arrays)``; one set of model arrays serves every
    window."""
    model = _ModelArrays.empty(min(n_frames, _WINDOW))
    if n_frames <= _WINDOW:
        yield slice(None), model
        return
    for start in range(0, n_frames, _WINDOW):
        frames = slice(start, min(start + _WINDOW, n_frames))
        yield frames, model.first(frames.stop - start)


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
        for frames, model in _windows(trial.n_frames):
            if frames == slice(None):
                plain = _model_window(markers, origin, c, R_prog, foot_bone, model, out.window(frames), True, None)
                continue
            m = {name: v[..., frames] for name, v in markers.items()}
            # checked while the window's angles are in the cache, from the last angles of the window before
            before = _cardan_of(out.angles[:, frames.start - 1]) if plain and frames.start else None
            plain = _model_window(m, origin[..., frames], c, R_prog, foot_bone, model, out.window(frames), plain,
                                  before)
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
