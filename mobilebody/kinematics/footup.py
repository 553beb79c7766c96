"""The MobileBody kinematic model (Tändl et al. 2009, §3.3): chains from the feet upward, knee and ankle axis from
the foot and tibia markers, hip centre by the centre transformation technique, closure at the hip joint centres.

Per leg and frame (vectorised over frames):

1. foot direction ``u_foot`` = heel → toe; tibia-marker direction ``u_tibma`` = ankle marker → knee marker, at
   distance ``d``;
2. the common knee/ankle axis (eqs. 26–27): ``α = arcsin((d_knee − d_ankle)/d)``,
   ``u = cos α · n + sin α · u_tibma`` with ``n`` the unit normal of (``u_tibma``, ``u_foot``) pointing laterally —
   solved exactly (eq. 27 is the special case ``u_tibma ⟂ u_foot``; see :func:`knee_ankle_axis`);
3. joint centres (eq. 28): ``r_knee = r_KNE − d_knee u``, ``r_ankle = r_ANK − d_ankle u``;
4. the paper's femur frame (eq. 29): ``e3 = u``, ``e1 = (r_THI − r_knee) × u / |…|``, ``e2 = e3 × e1``;
5. the hip centre fixed in that frame at ``(x1, x2, 0)`` (eq. 30), chosen in closed form (eqs. 32–36) so that its
   path relative to the pelvis fluctuates least — the centre transformation technique (Ehrig et al. 2006).
   Eq. 31 of the paper garbles its indices; the physically meaningful form, implemented here, is
   ``p_r_hj,i = p_r_f,i + R_12,i x`` (the femur origin in pelvis coordinates plus the first two columns of the
   pelvis→femur rotation times x).  By default the technique's evidence (all three femur coordinates) is fused
   with Harrington's regression as a Gaussian prior (:func:`centre_transformation`, :func:`_hip_centre`): gait's
   small hip range leaves the evidence weak, and then the prior rules; the centre goes out with its σ;
6. an open chain with constant segment lengths: the knee centre must lie at the femur length from the
   pelvis-identified hip centre, and the hip in the plane through the knee centre normal to ``u``.  The
   out-of-plane distance and the length error are the closure residuals; the femur length and a twist of ``u``
   about the tibia-marker line (toe-out, which the paper's heel–toe assumption does not allow for) are the
   parameters that minimise them over the trial (Gauss–Newton on the analytic twist derivative, the length
   projected out, :func:`_close_leg`).  The hip depends on ``u`` through the femur frame, so hip and twist are
   identified alternately until the twist settles;
7. separate knee and ankle axes: the common axis turned about the tibia-marker line by the median angles the
   trial shows between it and the knee axis and the ankle axis (medial markers of the walk, else of the static
   trial; Plug-in-Gait's wand axes only on request) — the subject's tibial torsion, which one common axis cannot
   hold.  Without medial markers the knee keeps the closure's twisted axis and the ankle the untwisted,
   foot-derived one.  The knee and ankle centres sit on their own axes (an MRI's tibial torsion corrects the two
   turns, :func:`mobilebody.mri.fusion.fuse`);
8. the knee centre: eq. 28's estimate fused (Gaussian error interpolation) with the closed chain's — the point in
   the leg plane at the femur length from the hip centre and the tibia length from the ankle centre — since the
   lateral knee marker slides with knee flexion while the chain's error follows the pelvis-fixed hip centre;
   likewise the ankle centre: eq. 28's fused with the one the heel and toe markers carry;
9. the femur aims at the 3-D hip centre, which measures one combination of the knee's ab/adduction and rotation;
   a coupling prior splits it (:func:`knee_coupling`), so the knee keeps three measured rotations.

Segment frames are then built in Plug-in-Gait's axis conventions (Y = the joint axis pointing left, Z proximal),
so the outputs carry Vicon's names with Vicon's meaning: the TI bone and the ankle angles' proximal frame are the
torsioned (ankle-axis) tibia, the knee-axis tibia goes out as TK; the foot is the heel → toe line with the ankle
axis as its Y.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from ..errors import MobileBodyError
from ..trial import Trial
from .conventions import (
    ANGLE_NAMES,
    ANGLE_SIGNS,
    MIRROR,
    SIDES,
    bone_points,
    clinical_to_rotation,
    flat_foot_pitch,
    leg_angles,
    leg_bones,
    model_markers,
    pelvis_frame,
    sacrum_marker,
    vicon_angle,
)
from .frames import angle_about, axes, long_axis_frame, rot_y, rot_z, to_lab, unit
from .pig import PigParameters, hip_joint_centre_local, plug_in_gait, progression_frame
from .result import KinematicResult

__all__ = ["MobileBodyModel", "LegModel", "HipCentre", "AxisTurns", "footup", "device_frame", "device_carried", "centre_transformation", "symmetric_centre",
           "knee_ankle_axis",
           "chain_knee_centre", "foot_ankle_centre", "gaussian_fusion", "femur_axis_turn", "REQUIRED"]

CLOSURE_PASSES = 4
HJC_PLAUSIBLE_M = 0.06
#: The hip-centre prior's standard deviation per axis (m): Harrington's published 3-D error, 12.3 ± 5.9 mm
#: (Mantovani et al. 2016), is the mean length of a 3-D Gaussian error of about 8 mm per axis (×1.6)
HJC_PRIOR_SD = 0.008
#: The knee coupling prior (:func:`knee_coupling`): SDs of a₀ (rad), a₁ (rad/rad), r₀ (rad), r₁ (rad/rad) about 0
KNEE_COUPLING_PRIOR_SD = (np.radians(3.0), 0.1, np.radians(5.0), 0.3)
#: ... the secondary angles' frame-by-frame departures from the coupling lines (rad): ab/adduction varies less
#: than rotation in gait; only their ratio matters (chosen on synthetic seeds 200-219)
KNEE_SECONDARY_SD = (np.radians(1.0), np.radians(2.0))
#: ... and the independent frames' worth of a walk's evidence for the coupling (chosen on seeds 200-219)
KNEE_COUPLING_EFFECTIVE_FRAMES = 20.0
#: χ² (3 degrees of freedom) beyond which the centre transformation's estimate contradicts the prior: walks run
#: heavier than χ²(3) (soft-tissue artefact is no Gaussian noise; synthetic seeds 200-219 reach 24), so only a
#: gross failure is refused (a real walk's thigh markers gave 98)
HJC_CONSISTENCY_CHI2 = 30.0
#: Independent frames' worth of evidence in a walk's centre transformation (soft-tissue artefact repeats
#: with every stride, so the frames are far from independent)
CTT_EFFECTIVE_FRAMES = 20.0
#: Standard deviations of the two knee-centre estimates (m): the lateral knee marker's soft-tissue motion near the
#: joint (literature.md: 2-5 mm per marker ×2-3 over the epicondyle, near-joint markers up to 20-30 mm), and the
#: leg chain's knee, which carries the hip centre's error (CTT ~15 mm) and the ankle marker's.
KNEE_MARKER_SD, KNEE_CHAIN_SD = 0.010, 0.020
#: The chain's segment-length uncertainty (m): femur and tibia lengths from the closure or the MRI.
CHAIN_LENGTH_SD = 0.005
#: ... and of the two ankle-centre estimates: the malleolus marker's artefact (3-5 mm, driven by knee flexion) and
#: the foot-carried centre's (heel and toe markers move 1-4 mm, the subtalar joint moves the talus in the foot)
ANKLE_MARKER_SD, ANKLE_FOOT_SD = 0.005, 0.005
#: Standard deviation of an axis turn from a lateral–medial marker line (rad): the two markers' systematic
#: soft-tissue offsets, 2–5 mm each (literature.md §1.3), over their 80–110 mm spacing give 2–4°; from Plug-in-Gait's
#: wands (aligned by eye) twice that.
AXIS_TURN_SD = {"medial markers": np.radians(3.0), "Plug-in-Gait wands": np.radians(6.0)}
#: Name prefix of the knee-axis (untorsioned) tibia's bone points (``LTKO``, ``LTKA``, …): Vicon's ``TI`` names
#: carry the torsioned, ankle-axis tibia
KNEE_AXIS_TIBIA = "TK"
REQUIRED = ("LASI", "RASI", "LTHI", "LKNE", "LANK", "LHEE", "LTOE", "RTHI", "RKNE", "RANK", "RHEE", "RTOE")


@dataclass(frozen=True)
class HipCentre:
    """One leg's hip centre in the pelvis frame (m), its σ per pelvis axis (m; None where no fit gives one) and
    where it came from; the centre transformation's own point in the paper's femur frame, the scatter of its path
    (m) and its χ² against the prior, when it ran."""

    pelvis: np.ndarray
    source: str
    sd: np.ndarray | None = None
    femur: np.ndarray | None = None
    scatter: float | None = None
    consistency_chi2: float | None = None


@dataclass(frozen=True)
class AxisTurns:
    """Turns (rad) about the tibia-marker line from the common axis to the knee and the ankle axis, with their
    sources, σ (rad) and any offsets fused in from an MRI (rad)."""

    knee: float
    ankle: float
    sources: tuple[str, ...] = ()
    sd: tuple[float, ...] = ()
    offsets: tuple[float, float] | None = None


@dataclass(frozen=True)
class LegModel:
    """What the MobileBody model identified on one leg, and its diagnostics (SI units, angles in rad)."""

    d_knee: float
    d_ankle: float
    axis_twist: float
    hip: HipCentre
    femur_length: float
    tibia_length: float
    tibia_length_rms: float
    closure_passes: int
    closure_out_of_plane_rms: float
    closure_length_rms: float
    axis_turns: AxisTurns | None
    axis_note: str
    knee_coupling: np.ndarray | None
    knee_coupling_sd: np.ndarray | None
    knee_centre_sd: tuple[float, float] | None
    knee_flexion_median: float
    foot_pitch: float
    device_carried: bool
    out_of_plane: np.ndarray
    femur_length_error: np.ndarray
    #: the lateral knee and ankle markers' positions in the tibia device frame (m), where the device carries them
    device_local: dict | None = None
    #: the ankle centre's position in the foot's heel → toe frame (m), where the foot's ankle centre is fused in
    ankle_on_foot: np.ndarray | None = None


@dataclass(frozen=True)
class MobileBodyModel:
    """The identified model of both legs; :meth:`as_json` is ``model.json`` (millimetre-free: metres, degrees
    where the key says so).  ``mri_fusion``: the MRI fusion's sources and weights, when one was fused in."""

    hjc_method: str
    legs: dict
    mri_fusion: dict | None = None

    @classmethod
    def from_record(cls, record: dict) -> MobileBodyModel:
        """From the record the fit's stages keep (the keys of ``model.json``)."""
        def deg(values):
            return None if values is None else tuple(float(np.radians(v)) for v in values)

        legs = {}
        for s in SIDES:
            def get(key, default=None, s=s):
                return record.get(s + key, default)

            hip = HipCentre(np.asarray(get("HJC_pelvis"), dtype=float), get("HJC_source", ""),
                            None if get("HJC_sd_m") is None else np.asarray(get("HJC_sd_m"), dtype=float),
                            None if get("HJC_femur") is None else np.asarray(get("HJC_femur"), dtype=float),
                            get("HJC_scatter_m"), get("HJC_consistency_chi2"))
            turns = None
            if get("axis_turns_deg") is not None:
                offsets = deg(get("axis_turn_offsets_deg"))
                turns = AxisTurns(*deg(get("axis_turns_deg")), tuple(get("axis_turn_sources", ())),
                                  deg(get("axis_turns_sd_deg", ())), offsets)
            coupling, knee_sd = get("knee_coupling"), get("knee_centre_sd_m")
            residuals = record["frame_residuals"][s]
            legs[s] = LegModel(
                record["d_knee"][s], record["d_ankle"][s], float(np.radians(get("axis_offsets")["axis_twist_deg"])),
                hip, get("femur_length_m"), get("tibia_length_m"), get("tibia_length_rms_m"), get("closure_passes"),
                get("closure_out_of_plane_rms_m"), get("closure_length_rms_m"), turns, get("axis_turns_note", ""),
                None if coupling is None else np.asarray(coupling["coefficients"]),
                None if coupling is None else np.asarray(coupling["sd"]),
                None if knee_sd is None else (knee_sd["marker"], knee_sd["chain_median"]),
                float(np.radians(get("knee_flexion_median_deg"))), record["foot_pitch_rad"][s],
                s in record["device_carried_sides"], np.asarray(residuals["out_of_plane_m"]),
                np.asarray(residuals["femur_length_error_m"]),
                None if get("device_local_m") is None else {k: np.asarray(v, dtype=float)
                                                             for k, v in get("device_local_m").items()},
                None if get("ankle_on_foot_m") is None else np.asarray(get("ankle_on_foot_m"), dtype=float))
        return cls(record["hjc_method"], legs, record.get("mri_fusion"))

    def as_json(self) -> dict:
        """``model.json``: per side ``L…``/``R…`` keys (hip centre and σ in the pelvis frame, lengths, closure
        residuals, axis turns in degrees, the knee coupling's coefficients), the frame-by-frame residuals."""
        def listed(values):
            return None if values is None else np.asarray(values, dtype=float).tolist()

        out = {"d_knee": {s: leg.d_knee for s, leg in self.legs.items()},
               "d_ankle": {s: leg.d_ankle for s, leg in self.legs.items()}, "hjc_method": self.hjc_method,
               "device_carried_sides": [s for s, leg in self.legs.items() if leg.device_carried],
               "foot_pitch_rad": {s: leg.foot_pitch for s, leg in self.legs.items()}}
        for s, leg in self.legs.items():
            entry = {"closure_passes": leg.closure_passes,
                     "axis_offsets": {"d_knee_m": leg.d_knee, "d_ankle_m": leg.d_ankle,
                                      "axis_twist_deg": float(np.degrees(leg.axis_twist))},
                     "HJC_pelvis": listed(leg.hip.pelvis), "HJC_source": leg.hip.source, "HJC_sd_m": listed(leg.hip.sd),
                     "HJC_femur": listed(leg.hip.femur), "HJC_scatter_m": leg.hip.scatter,
                     "HJC_consistency_chi2": leg.hip.consistency_chi2, "femur_length_m": leg.femur_length,
                     "tibia_length_m": leg.tibia_length, "tibia_length_rms_m": leg.tibia_length_rms,
                     "closure_out_of_plane_rms_m": leg.closure_out_of_plane_rms,
                     "closure_length_rms_m": leg.closure_length_rms,
                     "knee_flexion_median_deg": float(np.degrees(leg.knee_flexion_median))}
            if leg.axis_turns is not None:
                t = leg.axis_turns
                entry.update({"axis_turns_deg": [float(np.degrees(t.knee)), float(np.degrees(t.ankle))],
                              "axis_turn_sources": list(t.sources),
                              "axis_turns_sd_deg": [float(np.degrees(v)) for v in t.sd]})
                if t.offsets is not None:
                    entry["axis_turn_offsets_deg"] = [float(np.degrees(v)) for v in t.offsets]
            if leg.axis_note:
                entry["axis_turns_note"] = leg.axis_note
            if leg.knee_coupling is not None:
                entry["knee_coupling"] = {"coefficients": listed(leg.knee_coupling), "sd": listed(leg.knee_coupling_sd)}
            if leg.knee_centre_sd is not None:
                entry["knee_centre_sd_m"] = {"marker": leg.knee_centre_sd[0], "chain_median": leg.knee_centre_sd[1]}
            if leg.device_local is not None:
                entry["device_local_m"] = {k: listed(v) for k, v in leg.device_local.items()}
            entry["ankle_on_foot_m"] = listed(leg.ankle_on_foot)
            out.update({s + key: value for key, value in entry.items() if value is not None})
        out["frame_residuals"] = {s: {"out_of_plane_m": leg.out_of_plane.tolist(),
                                      "femur_length_error_m": leg.femur_length_error.tolist()}
                                  for s, leg in self.legs.items()}
        if self.mri_fusion is not None:
            out["mri_fusion"] = self.mri_fusion
        return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` of (…, 3) arrays: ``numpy.cross``'s arithmetic (equal to the last bit) without its axis handling,
    which costs more than the product on a walk's frames."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


#: the paper's tibia device: two markers on a rigid bow at the anterior tibial crest, a third on the skin near the
#: foot (labels without side)
TIBIA_DEVICE_MARKERS = ("TIBM1", "TIBM2", "TIBM3")


def device_frame(tibm1: np.ndarray, tibm2: np.ndarray, tibm3: np.ndarray) -> np.ndarray:
    """The paper's tibia device frame: x along TIBM1 → TIBM2, xy-plane containing TIBM3, origin TIBM1."""
    x = unit(tibm2 - tibm1)
    z = unit(_cross(x, tibm3 - tibm1))
    return axes(x, _cross(z, x), z)


def device_carried(trial: Trial, side: str, labels=("KNE", "ANK"), local: dict | None = None
                   ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]] | None:
    """The lateral knee and ankle markers carried rigidly by the paper's tibia device (``TIBM1``–``TIBM3``):
    each at its median position in the device frame over the trial, or at ``local`` (label -> position in the
    device frame, a frozen model's).  The lateral epicondyle lies on the knee's flexion axis and the malleolus on
    the tibia, so relative to the tibia both stay put while the skin over them slides with knee flexion (the
    thigh's near-joint markers move 20–30 mm, literature.md §1.3); the device's bow barely moves.  Returns the
    carried markers and their device-frame positions; ``None`` when the trial has no complete device (fewer than
    10 frames with all three)."""
    names = [side + name for name in TIBIA_DEVICE_MARKERS]
    if not all(name in trial.labels for name in names):
        return None
    t1, t2, t3 = (trial.marker(name) for name in names)
    R = device_frame(t1, t2, t3)
    ok = np.isfinite(R).all(axis=(1, 2))
    if ok.sum() < 10:
        return None
    out, positions = {}, {}
    for label in labels:
        marker = trial.marker(side + label)
        if local is not None and label in local:
            positions[label] = np.asarray(local[label], dtype=float)
        else:
            positions[label] = np.nanmedian(np.einsum("tji,tj->ti", R, marker - t1), axis=0)
        carried = t1 + np.einsum("tij,j->ti", R, positions[label])
        # frames where the device is not seen keep the marker itself
        out[label] = np.where(np.isfinite(carried).all(axis=1)[:, None], carried, marker)
    return out, positions


def _device_markers(trial: Trial, markers: dict, frozen: KinematicResult | None) -> tuple[list, dict]:
    """Each side's knee and ankle markers replaced, in ``markers``, by those the tibia device carries
    (:func:`device_carried`); returns the sides and the model record's device positions. A frozen model keeps its
    device positions: a median over the trial moves by jumps with the markers."""
    sides, record = [], {}
    for s in SIDES:
        held = None if frozen is None else frozen.model.legs[s].device_local
        if (carried := device_carried(trial, s, local=held)) is not None:
            markers.update({s + label: values for label, values in carried[0].items()})
            record[s + "device_local_m"] = {k: v.tolist() for k, v in carried[1].items()}
            sides.append(s)
    return sides, record


class _AxisGeometry(NamedTuple):
    """The twist-independent parts of eqs. 26–27 per frame: the tibia-marker direction ``u_tibma``, the foot
    direction ``u_foot``, the lateral unit normal ``n`` of the two (NaN where ``singular``), and
    ``sin α = (d_knee − d_ankle)/d`` (d the tibia markers' distance, m)."""

    u_tibma: np.ndarray
    u_foot: np.ndarray
    normal: np.ndarray
    sin_alpha: np.ndarray
    singular: np.ndarray


def _axis_geometry(knee_marker, ankle_marker, heel, toe, d_knee: float, d_ankle: float, side: str) -> _AxisGeometry:
    """The parts of :func:`knee_ankle_axis` that do not depend on the twist."""
    chord = knee_marker - ankle_marker
    d = np.linalg.norm(chord, axis=-1)
    u_tibma = chord / d[:, None]
    u_foot = unit(toe - heel)
    normal = _cross(u_tibma, u_foot)
    sine = np.linalg.norm(normal, axis=-1)
    singular = ~(sine > 0.1)
    n = MIRROR[side] * normal / np.where(singular, np.nan, sine)[:, None]
    return _AxisGeometry(u_tibma, u_foot, n, np.clip((d_knee - d_ankle) / d, -1.0, 1.0), singular)


def _twisted_axis(geometry: _AxisGeometry, twist: float) -> np.ndarray:
    """The common axis ``u`` (T, 3) of :func:`knee_ankle_axis` at ``twist`` (rad)."""
    n = geometry.normal
    if twist:
        n = np.cos(twist) * n + np.sin(twist) * _cross(geometry.u_tibma, n)
    # The paper's conditions: u ⟂ u_foot, and u·u_tibma = sin α = (d_knee − d_ankle)/d (the markers sit on the
    # axis, d_knee and d_ankle from the joint centres).  Eq. 27, u = cos α n + sin α u_tibma, satisfies them when
    # u_tibma ⟂ u_foot; in general u = cos β n + sin β e2 with e2 = u_foot × n (both ⟂ u_foot) and
    # sin β = sin α / (e2 · u_tibma), which reduces to eq. 27 in that case.
    e2 = _cross(geometry.u_foot, n)
    projection = np.einsum("ti,ti->t", e2, geometry.u_tibma)
    e2 = e2 * np.where(projection < 0, -1.0, 1.0)[:, None]
    sin_beta = np.clip(geometry.sin_alpha / np.abs(projection), -1.0, 1.0)
    return np.sqrt(1 - sin_beta ** 2)[:, None] * n + sin_beta[:, None] * e2


class _TwistBasis(NamedTuple):
    """The axis of eqs. 26–27 as a function of the twist t, component-wise ((3, T) arrays): the normal turns about
    ``u_tibma``, ``n(t) = cos t n + sin t m`` with ``m = u_tibma × n``, so ``e2(t) = u_foot × n(t) = cos t e + sin t f``
    (``e = u_foot × n``, ``f = u_foot × m``) and ``e2 · u_tibma = cos t p + sin t q``."""

    n: np.ndarray
    m: np.ndarray
    e: np.ndarray
    f: np.ndarray
    p: np.ndarray
    q: np.ndarray
    sin_alpha: np.ndarray


def _twist_basis(geometry: _AxisGeometry) -> _TwistBasis:
    """:class:`_TwistBasis` of the frames of ``geometry``."""
    m = _cross(geometry.u_tibma, geometry.normal)
    e, f = _cross(geometry.u_foot, geometry.normal), _cross(geometry.u_foot, m)
    p, q = np.einsum("ti,ti->t", e, geometry.u_tibma), np.einsum("ti,ti->t", f, geometry.u_tibma)
    return _TwistBasis(geometry.normal.T.copy(), m.T.copy(), e.T.copy(), f.T.copy(), p, q, geometry.sin_alpha)


def _axis_and_derivative(basis: _TwistBasis, twist: float) -> tuple[np.ndarray, np.ndarray]:
    """The common axis ``u`` (3, T) at ``twist`` (rad; as :func:`_twisted_axis`, to rounding) and ``∂u/∂twist``:
    ``u = cos β n(t) + sin β e2(t)`` with ``sin β = sin α / |e2 · u_tibma|`` (:class:`_TwistBasis`)."""
    c, s = np.cos(twist), np.sin(twist)
    projection = c * basis.p + s * basis.q
    d_projection = c * basis.q - s * basis.p
    sign = np.where(projection < 0, -1.0, 1.0)
    n, dn = c * basis.n + s * basis.m, c * basis.m - s * basis.n
    e2, de2 = sign * (c * basis.e + s * basis.f), sign * (c * basis.f - s * basis.e)
    ratio = basis.sin_alpha / np.abs(projection)
    sin_beta = np.clip(ratio, -1.0, 1.0)
    cos_beta = np.sqrt(1 - sin_beta ** 2)
    d_sin_beta = np.where(np.abs(ratio) < 1.0, -ratio * sign * d_projection / np.abs(projection), 0.0)
    d_cos_beta = -sin_beta * d_sin_beta / np.where(cos_beta > 0, cos_beta, 1.0)
    u = cos_beta * n + sin_beta * e2
    return u, d_cos_beta * n + cos_beta * dn + d_sin_beta * e2 + sin_beta * de2


def knee_ankle_axis(knee_marker, ankle_marker, heel, toe, d_knee: float, d_ankle: float, side: str,
                    twist: float = 0.0):
    """Common knee/ankle axis ``u`` (lateral-pointing), knee and ankle centres (eqs. 26–28), and a singularity flag.

    ``twist`` (rad) turns ``n`` about the tibia-marker line before eq. 27: the model's axis offset for feet that
    do not point along the sagittal plane (toe-out, tibial torsion), identified from the hip closure.
    Returns ``(u, knee_centre, ankle_centre, singular)``; ``singular`` marks frames where the heel→toe direction is
    (nearly) parallel to the tibia markers (|sin| < 0.1), where the axis is undefined (set to NaN).
    """
    geometry = _axis_geometry(knee_marker, ankle_marker, heel, toe, d_knee, d_ankle, side)
    u = _twisted_axis(geometry, twist)
    knee = knee_marker - d_knee * u
    ankle = ankle_marker - d_ankle * u
    return u, knee, ankle, geometry.singular


def centre_transformation(R_pelvis, pelvis_origin, R_femur_paper, femur_origin, prior=None,
                          prior_sd: float | None = None, effective_frames: float | None = None):
    """Hip centre by the centre transformation technique (eqs. 30–37), closed form, optionally fused with a prior.

    With ``R_i = p_R_f,i`` and ``p_r_f,i`` the femur frame's rotation and origin in pelvis coordinates, the point
    fixed at ``(x1, x2, 0)`` in the femur frame is at ``p_r_f,i + R_12,i x`` in the pelvis; ``x`` minimises the
    scatter of those points about their centroid ``C = a + B x``: ``B1 x = −a1`` with
    ``B1 = Σ (R_12,i − B)ᵀ(R_12,i − B)``, ``a1 = Σ (R_12,i − B)ᵀ (p_r_f,i − a)``.

    With ``prior`` (a hip centre in pelvis coordinates, a regression's) of standard deviation ``prior_sd`` per
    axis, the estimate is the Gaussian posterior: the CTT's evidence has information ``B1 / σ²`` scaled by
    ``effective_frames / m`` (σ² the per-frame scatter, m the frames) — soft-tissue artefact is systematic over a
    stride, so the m frames carry the evidence of far fewer independent ones — and the prior ``I / prior_sd²``.
    Gait's small hip range leaves ``B1`` ill-conditioned: the prior rules then, as it should.

    With a prior the centre has all three femur coordinates (the paper's eq. 30 puts it in the plane through the
    knee centre normal to the knee axis; the offset along that axis is what the hip's small ab/adduction and
    rotation in gait measure worst, so the prior mostly sets it).

    Returns ``(x, centroid_in_pelvis, rms_scatter, covariance, consistency)``: ``covariance`` (3, 3) of the
    centroid in pelvis coordinates, ``B Σ_x Bᵀ``; ``consistency`` the χ² (3 degrees of freedom) of the evidence's
    own estimate against the prior under their joint covariance (NaN without a prior) — large when the thigh's
    markers slide so much that the technique's fixed point is no hip centre, not a Gaussian error.
    """
    ok = np.isfinite(R_femur_paper).all(axis=(1, 2)) & np.isfinite(femur_origin).all(axis=1) \
        & np.isfinite(R_pelvis).all(axis=(1, 2)) & np.isfinite(pelvis_origin).all(axis=1)
    if ok.sum() < 10:
        raise MobileBodyError("centre transformation technique: fewer than 10 frames with a valid femur and pelvis")
    Rp, op = R_pelvis[ok], pelvis_origin[ok]
    R = np.swapaxes(Rp, 1, 2) @ R_femur_paper[ok]                         # p_R_f
    r = np.einsum("tji,tj->ti", Rp, femur_origin[ok] - op)                # p_r_f
    # the paper's point in the femur's z = 0 plane (eq. 30); with a prior all three coordinates, the third (along
    # the knee axis, which gait's small hip ab/adduction and rotation hardly show) then the prior's
    n = 2 if prior is None else 3
    R12 = R[:, :, :n]
    a, B = r.mean(axis=0), R12.mean(axis=0)
    D = R12 - B
    B1 = np.einsum("tki,tkj->ij", D, D)
    a1 = np.einsum("tki,tk->i", D, r - a)
    x = -np.linalg.lstsq(B1, a1, rcond=None)[0]
    m = len(r)
    scatter2 = float(np.mean(np.sum((r + R12 @ x - (a + B @ x)) ** 2, axis=1)))
    evidence = B1 / max(scatter2, 1e-12) * ((effective_frames or m) / m)
    consistency = float("nan")
    if prior is not None:
        # the prior hip centre in each frame's femur axes, averaged
        x_prior = np.einsum("tji,tj->ti", R, np.asarray(prior)[None] - r).mean(axis=0)
        information = evidence + np.eye(n) / prior_sd ** 2
        # how far the evidence's own estimate lies from the prior, in their joint σ (χ², 3 degrees of freedom)
        miss = x - x_prior
        consistency = float(miss @ np.linalg.solve(np.linalg.pinv(evidence) + np.eye(n) * prior_sd ** 2, miss))
        x = np.linalg.solve(information, -a1 / max(scatter2, 1e-12) * ((effective_frames or m) / m)
                            + x_prior / prior_sd ** 2)
    else:
        information = evidence
    points = r + R12 @ x
    centroid = points.mean(axis=0)
    scatter = float(np.sqrt(np.mean(np.sum((points - centroid) ** 2, axis=1))))
    covariance = B @ np.linalg.inv(information) @ B.T
    return x, centroid, scatter, covariance, consistency


def footup(trial: Trial, parameters: PigParameters, *, static: Trial | None = None, hjc: str = "ctt",
           refine: bool = True, planar: bool = False, hip_centres: dict | None = None,
           femur_lengths: dict | None = None, tibia_lengths: dict | None = None, separate_axes: bool = True,
           fuse_knee: bool = True, fuse_ankle: bool = True, knee_secondary: dict | None = None,
           axis_turn_offsets: dict | None = None, frozen: KinematicResult | None = None, device: bool = True,
           wand_axes: bool = False, knee_coupled: bool = True) -> KinematicResult:
    """The MobileBody model on a trial (see the module docstring).

    Parameters
    ----------
    parameters : PigParameters
        Knee/ankle widths and marker diameter give ``d_knee = (KW + MD)/2``, ``d_ankle = (AW + MD)/2``.
    static : Trial, optional
        With medial knee/ankle markers (``KNM``/``MMA``), ``d_knee``/``d_ankle`` are half the mean
        lateral–medial marker distances (marker centres), overriding the widths, and the static's medial marker
        lines give the separate axes when the walk has none.
    hjc : {"ctt", "score", "davis", "harrington"}
        Hip centre: the centre transformation technique (default), SCoRE (:func:`symmetric_centre`), or a
        regression.
    refine : bool
        Optimise the model parameters — the femur length and the axis twist (±40° about the tibia-marker line)
        — so that the leg chain closes best at the pelvis-identified hip centre: the knee centre at constant
        distance from it, and it in the leg's plane.  The centre transformation technique depends on the axis
        through its femur frame, so hip centre and twist are identified alternately until the twist settles
        (at most :data:`CLOSURE_PASSES` passes).  ``d_knee`` and ``d_ankle`` stay the anthropometric values: the
        closure cannot tell them apart from soft-tissue motion (free, they run to any bound given).
    planar : bool
        Femur long axis to the hip centre projected into the leg plane (a revolute knee exactly: knee
        ab/adduction and rotation are zero in every frame); by default (False) it aims at the 3-D hip centre, so
        that the hip's position off the knee's plane shows as the knee's secondary motion (the loop closes at the
        hip itself, §3), and the femur's proximal point written out is that hip centre.
    separate_axes : bool
        Separate knee and ankle axes, each the fitted common axis turned about the tibia-marker line by the median
        angle to the knee and the ankle axis (see :func:`_axis_turns`): the subject's tibial torsion, which the
        paper's common axis cannot hold.  The knee and ankle centres sit on their own axes; the hip centre and
        the closure are fitted with the common axis.
    fuse_knee : bool
        The knee centre as the Gaussian fusion (:func:`gaussian_fusion`) of the lateral-marker estimate (eq. 28)
        and the closed chain's (:func:`chain_knee_centre`: at the femur length from the hip centre and the tibia
        length from the ankle centre), with the standard deviations :data:`KNEE_MARKER_SD` and
        :data:`KNEE_CHAIN_SD` — the loop closure used for the joint position itself, not only for the parameters.
        The knee marker's soft-tissue motion is driven by knee flexion, the chain's error by the (pelvis-fixed)
        hip centre's, so the two are nearly independent.  The chain is trusted less on a leg that does not close
        (its σ grows by the closure's length residual) and near full extension (by its sensitivity to a length
        error of :data:`CHAIN_LENGTH_SD`).  On synthetic subjects (seeds 0–35, 72 legs) this and ``fuse_ankle``
        together take the knee flexion RMS error from 2.46° to 2.26° (Plug-in-Gait 2.41°).  The closure
        residuals in ``model`` are those of the marker estimate.
    fuse_ankle : bool
        The ankle centre as the Gaussian fusion of eq. 28's estimate and the foot's
        (:func:`foot_ankle_centre`), σ :data:`ANKLE_MARKER_SD` and :data:`ANKLE_FOOT_SD`: the malleolus marker's
        artefact follows the knee's flexion, the foot markers' is small.  On synthetic legs (seeds 0–9) the
        dynamic antero-posterior ankle-centre error (SD) drops from 2.8 to 1.5 mm.
    hip_centres, femur_lengths, tibia_lengths : dict, optional
        Side → hip centre in the pelvis frame (m) / femur length (hip to knee centre, m) / tibia length (knee to
        ankle centre, m) given from outside (the MRI fusion, :mod:`mobilebody.mri.fusion`): they replace the
        centre transformation technique, fix the femur length of the closure fit and give the chain's lengths.
        Without them the tibia length is the median knee–ankle distance of the trial.
    knee_secondary : dict, optional
        Side → a function of knee flexion (T,) giving the knee's ab/adduction and rotation (T, 2), rad: the
        subject's coupled secondary knee motion (from an extended and a flexed MRI scan,
        :func:`mobilebody.mri.registration.knee_coupling`).  The femur frame is then the tibia's turned back by
        the knee rotation with the chain's flexion and these secondary angles, instead of sharing the tibia's
        hinge axis: the femur follows the knee's coupled motion, and hip angles change with it.  The knee axis
        is the femur's at the walk's median flexion (the medial knee marker's line), so the tibia's Y is that
        axis turned back by the femur's coupled turn there (:func:`femur_axis_turn`).
    axis_turn_offsets : dict, optional
        Side → corrections (knee, ankle), rad, added to the markers' turns of ``separate_axes``: the MRI's tibial
        torsion fused with them (:func:`mobilebody.mri.fusion.fuse`).  Offsets, not turns, because the turns are
        taken from the common axis, whose twist about the same line each fit identifies anew.
    knee_coupled : bool
        The knee's ab/adduction and rotation split by the coupling prior (:func:`knee_coupling`) from the one
        combination of them the hip's position measures; False leaves the femur's spin at the knee axis made
        normal to its long axis (all of the hip's offset then shows as ab/adduction and rotation together).
    device : bool
        With the paper's tibia device on a leg, its lateral knee and ankle markers are carried by the device
        (:func:`device_carried`) instead of sliding with the skin.
    wand_axes : bool
        Without medial markers (walk or static), take the knee/ankle axis turns from Plug-in-Gait's thigh and
        tibia wands — the artefact the paper avoids, so off by default: the common axis serves both joints then.
    frozen : KinematicResult, optional
        A result of this model on the same subject and walk whose identified parameters (offsets, twist, hip
        centres, lengths, axis turns, closure residual) are kept instead of identified again: the model as a
        fixed map from markers to bones, for the motion transmission of :mod:`mobilebody.kinematics.motion`.
    """
    p = parameters
    m = model_markers(trial, REQUIRED)
    carried_by_device, device_local = _device_markers(trial, m, frozen) if device else ([], {})
    sacrum = sacrum_marker(trial)
    R_pelvis, origin = pelvis_frame(m["LASI"], m["RASI"], sacrum)
    T = trial.n_frames
    d_knee = {s: (p.knee_width[i] + p.marker_diameter) / 2 for i, s in enumerate(SIDES)}
    d_ankle = {s: (p.ankle_width[i] + p.marker_diameter) / 2 for i, s in enumerate(SIDES)}
    frozen_legs = None if frozen is None else frozen.model.legs
    if frozen_legs is not None:
        d_knee = {s: leg.d_knee for s, leg in frozen_legs.items()}
        d_ankle = {s: leg.d_ankle for s, leg in frozen_legs.items()}
        hip_centres = {s: frozen.model.legs[s].hip.pelvis for s in SIDES}
        femur_lengths = {s: frozen.model.legs[s].femur_length for s in SIDES}
        tibia_lengths = {s: frozen.model.legs[s].tibia_length for s in SIDES}
        refine, axis_turn_offsets = False, None
    elif static is not None:
        for s in SIDES:
            for lateral, medial, target in ((s + "KNE", s + "KNM", d_knee), (s + "ANK", s + "MMA", d_ankle)):
                if medial in static.labels and np.isfinite(static.marker(medial)).any():
                    target[s] = float(np.nanmean(np.linalg.norm(static.marker(lateral) - static.marker(medial),
                                                                axis=1))) / 2
    # the stages' record: model.json's keys, typed at the end (MobileBodyModel)
    model = {"d_knee": d_knee, "d_ankle": d_ankle, "hjc_method": hjc, "device_carried_sides": carried_by_device,
             **device_local}
    flags = {}
    legs = {}
    fit = _LegFit(trial, static, p, m, R_pelvis, origin, sacrum, d_knee, d_ankle, model, frozen_legs, {})
    for s in SIDES:
        axes_ = _leg_axes(fit, s, hjc, hip_centres, femur_lengths, refine, separate_axes, axis_turn_offsets,
                          wand_axes)
        legs[s] = _leg_centres(fit, s, axes_, tibia_lengths, fuse_knee, fuse_ankle)
        flags[s + "_singular_frames"] = (np.flatnonzero(axes_["singular"]) + trial.first_frame).tolist()
        flags[s + "_frames_without_output"] = (np.flatnonzero(legs[s]["bad"]) + trial.first_frame).tolist()
    if frozen is not None:
        foot_pitch = {s: leg.foot_pitch for s, leg in frozen_legs.items()}
    else:
        foot_pitch = {s: static_foot_pitch(static, s, p.sole_delta[i]) if static is not None and p.flat_foot[i]
                      else 0.0 for i, s in enumerate(SIDES)}
    model["foot_pitch_rad"] = foot_pitch
    R_prog = progression_frame(trial, R_pelvis, origin, sacrum)
    prog = np.broadcast_to(R_prog, (T, 3, 3))
    angles, frames, centres, points = {}, {"pelvis": R_pelvis}, {}, {}
    for i, s in enumerate(SIDES):
        leg = legs[s]
        femur, tibia, torsioned, foot = _segment_frames(fit, s, leg, planar, knee_coupled, knee_secondary,
                                                        foot_pitch[s])
        frames.update({f"{s} femur": femur, f"{s} tibia": torsioned, f"{s} tibia_untorsioned": tibia,
                       f"{s} foot": foot})
        centres.update({s + "HJC": leg["hip"], s + "KJC": leg["knee"], s + "AJC": leg["ankle"]})
        angles.update(leg_angles(prog, R_pelvis, femur, tibia, torsioned, foot, s))
        model[s + "knee_flexion_median_deg"] = float(np.degrees(np.nanmedian(angles[s + "KneeAngles"][:, 0])))
        leg_bones(points, s, leg["hip_plane"] if planar else leg["hip"], leg["knee"], leg["ankle"], femur, torsioned,
                  foot, m[s + "HEE"], m[s + "TOE"], p.knee_width[i], p.marker_diameter)
        # the knee-axis tibia under names of its own (Vicon's TI is the torsioned one)
        tk = {}
        bone_points(tk, s + KNEE_AXIS_TIBIA, leg["ankle"], tibia, np.linalg.norm(points[s + "TIP"] - points[s + "TIO"],
                                                                                 axis=1)[:, None])
        points.update(tk)
    hl, hr = (legs[s]["hip_plane"] if planar else legs[s]["hip"] for s in SIDES)
    bone_points(points, "PEL", 0.5 * (hl + hr), R_pelvis, np.linalg.norm(hl - hr, axis=1)[:, None])
    model["frame_residuals"] = {s: {"out_of_plane_m": legs[s]["out_of_plane"].tolist(),
                                    "femur_length_error_m": legs[s]["length_error"].tolist()}
                                for s in SIDES}
    ordered = {name: angles[name] for name in ANGLE_NAMES}
    joint_axes = {s + name: legs[s][key] for s in SIDES
                  for name, key in (("KneeAxis", "u"), ("AnkleAxis", "ankle_axis"))}
    return KinematicResult(ordered, points, centres, frames, R_prog, p, trial.source,
                           model=MobileBodyModel.from_record(model), flags=flags, joint_axes=joint_axes)


@dataclass(frozen=True)
class _LegFit:
    """What every stage of one leg's fit reads: the trial, the markers (device-carried where so), the pelvis, the
    marker offsets, and the fit's record the stages write their identified values into (typed at the end as
    :class:`MobileBodyModel`)."""

    trial: Trial
    static: Trial | None
    parameters: PigParameters
    markers: dict
    R_pelvis: np.ndarray
    pelvis_origin: np.ndarray
    sacrum: np.ndarray
    d_knee: dict
    d_ankle: dict
    record: dict                     #: the fit's record (model.json's keys), the stages write into it
    frozen: dict | None              #: a frozen model's legs (side → LegModel), or None
    cache: dict

    def valid(self, singular, knee):
        """Frames with an axis, a knee centre and a pelvis."""
        return ~singular & np.isfinite(knee).all(axis=1) & np.isfinite(self.R_pelvis).all(axis=(1, 2))


def _leg_axes(fit: _LegFit, s: str, hjc, hip_centres, femur_lengths, refine, separate_axes, axis_turn_offsets,
              wand_axes) -> dict:
    """Steps 1–7 of the module docstring for one leg: the common axis, the hip centre and the closure (twist,
    femur length) identified alternately, then the separate knee and ankle axes."""
    p, m, model, frozen, trial = fit.parameters, fit.markers, fit.record, fit.frozen, fit.trial
    d_knee, d_ankle, R_pelvis, origin = fit.d_knee, fit.d_ankle, fit.R_pelvis, fit.pelvis_origin
    leg_markers = tuple(m[s + n] for n in ("KNE", "ANK", "HEE", "TOE"))
    fixed_length = None if femur_lengths is None else femur_lengths.get(s)
    twist = 0.0 if frozen is None else frozen[s].axis_twist
    for closure_pass in range(CLOSURE_PASSES if refine else 1):
        u, knee, ankle, singular = knee_ankle_axis(*leg_markers, d_knee[s], d_ankle[s], s, twist)
        good = fit.valid(singular, knee)
        if good.sum() < 10:
            raise MobileBodyError(f"{trial.source}: {s} leg: fewer than 10 frames with foot, tibia and thigh "
                                  f"markers (singular foot/tibia geometry or missing markers)")
        hip_local = _hip_centre(p, s, hjc, hip_centres, R_pelvis, origin, fit.sacrum, m[s + "THI"], u, knee, model)
        hip = to_lab(R_pelvis, origin, hip_local)
        L_f = fixed_length if fixed_length is not None else \
            float(np.median(np.linalg.norm(hip[good] - knee[good], axis=1)))
        if not refine:
            break
        previous = twist
        L_f, twist = _close_leg(tuple(x[good] for x in leg_markers), hip[good], d_knee[s], d_ankle[s], s,
                                twist, L_f, fixed_length is not None)
        if abs(twist - previous) < np.radians(0.1):
            break
    model[s + "closure_passes"] = closure_pass + 1
    u, knee, ankle, singular = knee_ankle_axis(*leg_markers, d_knee[s], d_ankle[s], s, twist)
    good = fit.valid(singular, knee)
    model[s + "axis_offsets"] = {"d_knee_m": float(d_knee[s]), "d_ankle_m": float(d_ankle[s]),
                                 "axis_twist_deg": float(np.degrees(twist))}
    if frozen is not None:
        held = frozen[s].axis_turns
        turns = None if held is None else (held.knee, held.ankle)
    else:
        turns = _axis_turns(trial, fit.static, p, s, u, d_knee[s], d_ankle[s], twist, fit.cache, model,
                            wand_axes) if separate_axes else None
    if turns is not None and axis_turn_offsets is not None and s in axis_turn_offsets:
        turns = tuple(float(t + o) for t, o in zip(turns, axis_turn_offsets[s]))
        model[s + "axis_turn_offsets_deg"] = [float(np.degrees(o)) for o in axis_turn_offsets[s]]
    ankle_axis = u
    if turns is None and twist:
        # no medial markers: the ankle keeps the paper's foot-derived axis (eqs. 26–27, normal to the heel →
        # toe line), the knee the closure's twist of it — the two differ by the tibial torsion the foot follows
        ankle_axis = knee_ankle_axis(*leg_markers, d_knee[s], d_ankle[s], s)[0]
        ankle = m[s + "ANK"] - d_ankle[s] * ankle_axis
    if turns is not None:
        chord = unit(m[s + "KNE"] - m[s + "ANK"])
        k_axis, a_axis = _turn(u, chord, turns[0]), _turn(u, chord, turns[1])
        k_centre = m[s + "KNE"] - d_knee[s] * k_axis

        def out_of_plane_rms(axis, centre):
            return float(np.sqrt(np.nanmean(np.einsum("ti,ti->t", hip - centre, axis)[good] ** 2)))

        # a knee axis turned about the shank tilts the knee's plane away from the hip as the knee flexes: a
        # turn that puts the hip farther out of it than a hip centre can be wrong is not the knee's axis
        # (a misplaced thigh wand, e.g.), and the closure's common axis is kept
        common, turned = out_of_plane_rms(u, knee), out_of_plane_rms(k_axis, k_centre)
        if frozen is None and turned > common + HJC_PLAUSIBLE_M:
            model[s + "axis_turns_note"] = (f"knee axis turn of {np.degrees(turns[0]):.1f} deg rejected: it put "
                                            f"the hip {1000 * turned:.0f} mm RMS out of the knee's plane "
                                            f"(common axis {1000 * common:.0f} mm)")
            turns = (0.0, turns[1])
            k_axis, k_centre = u, knee
            if s + "axis_turns_sd_deg" in model:          # the common axis is no better than the wands
                model[s + "axis_turns_sd_deg"][0] = float(np.degrees(AXIS_TURN_SD["Plug-in-Gait wands"]))
        u, knee, ankle, ankle_axis = k_axis, k_centre, m[s + "ANK"] - d_ankle[s] * a_axis, a_axis
        model[s + "axis_turns_deg"] = [float(np.degrees(t)) for t in turns]
    return dict(u=u, knee=knee, ankle=ankle, ankle_axis=ankle_axis, hip=hip, hip_local=hip_local, femur_length=L_f,
                singular=singular, good=good)


def _leg_centres(fit: _LegFit, s: str, leg: dict, tibia_lengths, fuse_knee: bool, fuse_ankle: bool) -> dict:
    """Step 8: the knee centre fused with the closed chain's, the ankle centre with the foot's; the closure's
    residuals and the leg's identified lengths into the model."""
    m, model, frozen = fit.markers, fit.record, fit.frozen
    u, knee, ankle, ankle_axis, hip, L_f = (leg[k] for k in ("u", "knee", "ankle", "ankle_axis", "hip",
                                                              "femur_length"))
    if fuse_ankle:
        # a frozen model keeps the ankle's place on the foot: a median over the trial moves by jumps
        held = None if frozen is None else frozen[s].ankle_on_foot
        on_foot, local = foot_ankle_centre(m[s + "HEE"], m[s + "TOE"], ankle_axis, ankle, leg["good"], held)
        model[s + "ankle_on_foot_m"] = np.asarray(local).tolist()
        ankle = gaussian_fusion(ankle, ANKLE_MARKER_SD, on_foot, ANKLE_FOOT_SD)[0]
    off = np.einsum("ti,ti->t", hip - knee, u)
    hip_plane = hip - off[:, None] * u
    bad = leg["singular"] | ~np.isfinite(knee).all(axis=1)
    length_error = np.linalg.norm(hip - knee, axis=1) - L_f
    shank = np.linalg.norm(knee - ankle, axis=1)
    tibia_length = float(np.nanmedian(shank)) if tibia_lengths is None or s not in tibia_lengths \
        else float(tibia_lengths[s])
    model[s + "HJC_pelvis"] = np.asarray(leg["hip_local"]).tolist()
    model[s + "femur_length_m"] = float(L_f)
    model[s + "tibia_length_m"] = tibia_length
    model[s + "tibia_length_rms_m"] = float(np.sqrt(np.nanmean((shank - tibia_length)[~bad] ** 2)))
    model[s + "closure_out_of_plane_rms_m"] = float(np.sqrt(np.nanmean(off[~bad] ** 2)))
    model[s + "closure_length_rms_m"] = float(np.sqrt(np.nanmean(length_error[~bad] ** 2))) if frozen is None \
        else frozen[s].closure_length_rms
    if fuse_knee:
        # a chain that does not close (the length residual) is trusted less, and so is its knee near full
        # extension, where a length mismatch moves it far off the hip–ankle line
        chain, sensitivity = chain_knee_centre(hip_plane, knee, ankle, u, L_f, tibia_length, with_sensitivity=True)
        chain_sd = np.sqrt(KNEE_CHAIN_SD ** 2 + model[s + "closure_length_rms_m"] ** 2
                           + (CHAIN_LENGTH_SD * sensitivity) ** 2)
        knee = gaussian_fusion(knee, KNEE_MARKER_SD, chain, chain_sd[:, None])[0]
        model[s + "knee_centre_sd_m"] = {"marker": KNEE_MARKER_SD, "chain_median": float(np.nanmedian(chain_sd))}
    return dict(u=u, knee=knee, ankle=ankle, hip=hip, hip_plane=hip_plane, out_of_plane=off,
                length_error=length_error, ankle_axis=ankle_axis, bad=bad)


def _segment_frames(fit: _LegFit, s: str, leg: dict, planar: bool, knee_coupled: bool, knee_secondary,
                    foot_pitch: float):
    """The leg's segment frames in Plug-in-Gait's axes: femur, knee-axis tibia, torsioned tibia, foot."""
    mirror = MIRROR[s]
    y = unit(mirror * leg["u"])                             # Plug-in-Gait Y (left) = the knee axis
    # the knee and ankle centres sit on their own axes, so the shank line is not quite normal to the knee
    # axis (up to 0.3 deg): its projection keeps the frame a rotation and the knee revolute
    tibia_z = unit(leg["knee"] - leg["ankle"])
    tibia_z = unit(tibia_z - np.einsum("ti,ti->t", tibia_z, y)[:, None] * y)
    tibia = axes(_cross(y, tibia_z), y, tibia_z)
    if planar:
        femur_z = unit(leg["hip_plane"] - leg["knee"])
        femur = axes(_cross(y, femur_z), y, femur_z)
    else:
        # the femur's long axis to the (pelvis-fixed) hip centre in 3-D; its Y the knee axis made normal to it
        femur_z = unit(leg["hip"] - leg["knee"])
        femur_y = unit(y - np.einsum("ti,ti->t", y, femur_z)[:, None] * femur_z)
        femur = axes(_cross(femur_y, femur_z), femur_y, femur_z)
    if knee_coupled and not planar and (knee_secondary is None or s not in knee_secondary):
        flexion = vicon_angle(femur, tibia, ANGLE_SIGNS["Knee"][s])[:, 0]
        given = None if fit.frozen is None else fit.frozen[s].knee_coupling
        ab_adduction, rotation, coefficients, coefficient_sd = knee_coupling(tibia, femur_z, flexion, s, given)
        fit.record[s + "knee_coupling"] = {"coefficients": coefficients.tolist(), "sd": coefficient_sd.tolist()}
        knee = clinical_to_rotation(np.column_stack([flexion, ab_adduction, rotation]), "Knee", s)
        # the femur's long axis stays on the hip; its spin about it is the one those angles give
        femur = long_axis_frame(femur_z, np.einsum("tij,tkj->tik", tibia, knee)[..., 1])
    if knee_secondary is not None and s in knee_secondary:
        flexion = vicon_angle(femur, tibia, ANGLE_SIGNS["Knee"][s])[:, 0]
        # the knee axis is the femur's (the medial knee marker's line, a median over the walk): the tibia's
        # own Y lies turned back by the femur's coupled turn at the walk's median flexion
        back = -femur_axis_turn(knee_secondary[s], np.array([np.nanmedian(flexion)]), s)[0]
        tibia = np.einsum("tij,jk->tik", tibia, rot_z(back))
        knee = clinical_to_rotation(np.column_stack([flexion, knee_secondary[s](flexion)]), "Knee", s)
        femur = np.einsum("tij,tkj->tik", tibia, knee)           # femurᵀ tibia = knee
    # Vicon's torsioned tibia (the TI bone, the ankle angles' proximal frame): the tibia's Z, Y the ankle axis
    # made normal to it; the knee-axis tibia is the knee angles' distal frame
    torsioned = long_axis_frame(tibia[..., 2], mirror * leg["ankle_axis"])
    # the foot's long axis is the heel → toe marker line itself (its toe-out and pitch as measured; with the
    # flat-foot option turned by the static's pitch offset), its Y the ankle axis made normal to it
    m = fit.markers
    foot = long_axis_frame(m[s + "HEE"] - m[s + "TOE"], mirror * leg["ankle_axis"]) @ rot_y(foot_pitch)
    return femur, tibia, torsioned, foot


def static_foot_pitch(static: Trial, side: str, sole_delta: float) -> float:
    """The static's flat-foot pitch of the heel → toe line (rad; :func:`~.conventions.flat_foot_pitch`), which
    turns the walk's marker line into the foot's axis."""
    pitch = flat_foot_pitch(static.marker(side + "HEE"), static.marker(side + "TOE"), sole_delta)
    if not np.isfinite(pitch):
        raise MobileBodyError(f"{static.source}: no static frame with {side}HEE and {side}TOE for the flat-foot "
                              "calibration")
    return pitch


def knee_coupling(tibia: np.ndarray, hip_direction: np.ndarray, flexion: np.ndarray, side: str,
                  coefficients: np.ndarray | None = None):
    """The knee's secondary angles (ab/adduction, rotation; rad, (T,) each) from the hip's direction seen from
    the tibia, split by a coupling prior.

    The femur aims at the hip, so in the (untorsioned) tibia frame its long axis has one measured component off
    the tibia's sagittal plane, ``ε = (R_tibiaᵀ ẑ_femur)_Y``; to first order ``ε − ε₀(f) = g_a(f) a + g_r(f) r``
    (``g_a ≈ cos f``, ``g_r ≈ sin f``, computed exactly from Vicon's YXZ knee angles): the hip constrains one
    combination of ab/adduction ``a`` and rotation ``r``, the other is not observable from markers that do not
    track the femur's own rotation (the thigh's skin markers turn 5–10° on it).  The coupling prior splits it:
    both secondary angles linear in flexion (``a = a₀ + a₁ f``, ``r = r₀ + r₁ f``, the generic "coupling curves"
    knee), the four coefficients a ridge regression of ``ε`` over the trial (prior mean 0, SDs
    :data:`KNEE_COUPLING_PRIOR_SD`; the frames weighted as :data:`KNEE_COUPLING_EFFECTIVE_FRAMES` independent
    ones, soft-tissue artefact being systematic); then, per frame, the smallest change of the coupled angles
    (SDs :data:`KNEE_SECONDARY_SD`) that meets the frame's ``ε`` exactly — so the femur still aims at the hip.
    The data override the prior: a walk whose ``ε`` follows other curves moves the coefficients.

    ``coefficients`` (a₀, a₁, r₀, r₁) given (a frozen model) are used instead of fitted.  Returns
    ``(ab_adduction, rotation, coefficients, coefficient_sd)``.
    """
    flexion = np.asarray(flexion, dtype=float)
    femur_z = np.einsum("tji,tj->ti", tibia, hip_direction)            # the femur's long axis, tibia coordinates
    zero, step = np.zeros_like(flexion), 1e-4

    def lateral(ab_adduction, rotation):
        knee = clinical_to_rotation(np.column_stack([flexion, ab_adduction, rotation]), "Knee", side)
        return knee[:, 2, 1]                                           # (Kᵀ e_z)_Y, R_tibia = R_femur K

    base = lateral(zero, zero)
    g_a, g_r = (lateral(zero + step, zero) - base) / step, (lateral(zero, zero + step) - base) / step
    y = femur_z[:, 1] - base
    X = np.column_stack([g_a, g_a * flexion, g_r, g_r * flexion])
    ok = np.isfinite(X).all(axis=1) & np.isfinite(y)
    prior_sd = np.asarray(KNEE_COUPLING_PRIOR_SD)
    if coefficients is None:
        if ok.sum() < 10:
            raise MobileBodyError(f"{side} knee: fewer than 10 frames with a hip direction and a tibia to split the "
                                  "secondary angles")
        least, *_ = np.linalg.lstsq(X[ok], y[ok], rcond=None)
        noise2 = max(float(np.mean((y[ok] - X[ok] @ least) ** 2)), 1e-12)
        weight = KNEE_COUPLING_EFFECTIVE_FRAMES / ok.sum() / noise2
        information = weight * X[ok].T @ X[ok] + np.diag(1.0 / prior_sd ** 2)
        coefficients = np.linalg.solve(information, weight * X[ok].T @ y[ok])
        coefficient_sd = np.sqrt(np.diag(np.linalg.inv(information)))
    else:
        coefficients, coefficient_sd = np.asarray(coefficients, dtype=float), np.full(4, np.nan)
    a_hat = coefficients[0] + coefficients[1] * flexion
    r_hat = coefficients[2] + coefficients[3] * flexion
    miss = y - (g_a * a_hat + g_r * r_hat)
    sd_a, sd_r = KNEE_SECONDARY_SD
    share = miss / (sd_a ** 2 * g_a ** 2 + sd_r ** 2 * g_r ** 2)
    return a_hat + sd_a ** 2 * g_a * share, r_hat + sd_r ** 2 * g_r * share, coefficients, coefficient_sd


def femur_axis_turn(knee_secondary, flexion: np.ndarray, side: str) -> np.ndarray:
    """Turn (rad, (T,)) of the femur's Y (the knee axis) from the tibia's about the tibia's long axis at the
    given knee flexions, when the knee's ab/adduction and rotation follow ``knee_secondary`` (a function of
    flexion, as for :func:`footup`)."""
    flexion = np.asarray(flexion, dtype=float)
    # K with R_tibia = R_femur K
    knee = clinical_to_rotation(np.column_stack([flexion, knee_secondary(flexion)]), "Knee", side)
    femur_y = knee[:, 1, :]                                   # the femur's Y in tibia coordinates: a row of Kᵀ
    shape = femur_y.shape
    return angle_about(np.broadcast_to([0.0, 1.0, 0.0], shape), femur_y, np.broadcast_to([0.0, 0.0, 1.0], shape))


def gaussian_fusion(x_a, sd_a, x_b, sd_b):
    """Inverse-variance weighted mean of two estimates and its standard deviation (element-wise): the Gaussian
    error interpolation of the paper (§4.5)."""
    x_a, x_b = np.asarray(x_a, dtype=float), np.asarray(x_b, dtype=float)
    w_a, w_b = 1.0 / np.square(sd_a), 1.0 / np.square(sd_b)
    return (w_a * x_a + w_b * x_b) / (w_a + w_b), np.sqrt(1.0 / (w_a + w_b))


def foot_ankle_centre(heel, toe, axis, ankle, frames, local: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Ankle centre (T, 3) carried by the foot: the median position of ``ankle`` over ``frames`` (bool mask) in the
    frame of heel → toe and ``axis`` (the ankle axis, made normal to it), or ``local`` there (a frozen model's),
    put back on every frame.  Returns the centre and that position."""
    x = unit(toe - heel)
    y = unit(axis - np.einsum("ti,ti->t", axis, x)[:, None] * x)
    R = axes(x, y, _cross(x, y))
    if local is None:
        local = np.nanmedian(np.einsum("tji,tj->ti", R, ankle - heel)[frames], axis=0)
    return heel + np.einsum("tij,j->ti", R, local), local


def chain_knee_centre(hip, knee, ankle, axis, femur_length: float, tibia_length: float,
                      with_sensitivity: bool = False):
    """Knee centre (T, 3) of the closed chain hip–knee–ankle: in the plane through ``knee`` normal to ``axis`` (the
    revolute knee's plane), at ``femur_length`` from the hip centre and ``tibia_length`` from the ankle centre
    (both projected into the plane); of the two intersections the one nearer ``knee``.  Where the leg is
    straighter than the lengths allow, the point on the hip–ankle line.  Near full extension the intersection is
    ill-conditioned along the line's normal (its height grows like the square root of the length mismatch);
    ``with_sensitivity`` also returns, per frame, how far it moves per metre of length mismatch."""
    def in_plane(x):
        return x - np.einsum("ti,ti->t", x - knee, axis)[:, None] * axis

    h, a = in_plane(hip), in_plane(ankle)
    base = h - a
    d = np.linalg.norm(base, axis=1)
    e = base / d[:, None]
    along = np.clip((tibia_length ** 2 - femur_length ** 2 + d ** 2) / (2 * d), -tibia_length, tibia_length)
    height = np.sqrt(np.maximum(tibia_length ** 2 - along ** 2, 0.0))
    normal = _cross(axis, e)
    foot = a + along[:, None] * e
    side = np.sign(np.einsum("ti,ti->t", knee - foot, normal))
    centre = foot + (np.where(side == 0, 1.0, side) * height)[:, None] * normal
    if not with_sensitivity:
        return centre
    # |∂height/∂d| = |along (1 − along/d)| / height: the knee's move off the hip–ankle line per metre of length
    # mismatch, unbounded at full extension
    sensitivity = np.abs(along * (1.0 - along / d)) / np.maximum(height, 1e-4)
    return centre, sensitivity


def _turn(u: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """``u`` (T, 3) turned by ``angle`` about the unit vectors ``axis`` (T, 3) (Rodrigues)."""
    c, s = np.cos(angle), np.sin(angle)
    along = np.einsum("ti,ti->t", u, axis)[:, None] * axis
    return c * u + s * _cross(axis, u) + (1 - c) * along


def _axis_turns(trial: Trial, static: Trial | None, p: PigParameters, side: str, u: np.ndarray, d_knee: float,
                d_ankle: float, twist: float, cache: dict, model: dict,
                wand_axes: bool = False) -> tuple[float, float] | None:
    """Turns about the tibia-marker line from the foot-derived axis ``u`` to the knee axis and to the ankle axis —
    the subject's tibial torsion, which the paper's one common axis cannot hold.

    Each axis is taken, in this order, from the lateral–medial marker line (KNE–KNM, ANK–MMA) of the trial
    itself, else of the static trial (``u`` rebuilt there with the same offsets and twist), else — only with
    ``wand_axes`` — from Plug-in-Gait's wand-based knee (femur Y) and ankle (tibia Y) axes on the trial (computed
    once for both legs, ``cache``).  The median over the frames keeps the systematic angle and drops the markers'
    soft-tissue swing.
    On synthetic subjects (10 seeds × 2 legs) the tibia-orientation error is 3.0° with the walk's medial markers,
    3.5° with the static's and 5.6° with the wands' (Plug-in-Gait 7.5°, one common axis 3.7°); the wands bring
    knee flexion closest to Plug-in-Gait's, whose axes they are.  Each turn's σ (:data:`AXIS_TURN_SD`) goes to
    ``model``.  ``None``, with a note in ``model``, when no source is available.
    """

    def medial_line(source, lateral, medial):
        if source is None or side + medial not in source.labels:
            return None
        line = unit(source.marker(side + lateral) - source.marker(side + medial))
        return line if np.isfinite(line).all(axis=1).sum() >= 3 else None

    out, sources = [], []
    for lateral, medial, segment in (("KNE", "KNM", "femur"), ("ANK", "MMA", "tibia")):
        here, target, where = u, medial_line(trial, lateral, medial), trial
        source = "walk medial markers"
        if target is None and (target := medial_line(static, lateral, medial)) is not None:
            here = knee_ankle_axis(*(static.marker(side + n) for n in ("KNE", "ANK", "HEE", "TOE")), d_knee,
                                   d_ankle, side, twist)[0]
            source, where = "static medial markers", static
        if target is None and not wand_axes:
            model[side + "axis_turns_note"] = "no medial markers in the walk or the static: the knee on the hip " \
                                              "closure's axis, the ankle on the foot's (Plug-in-Gait's wand axes " \
                                              "only with --wand-axes)"
            return None
        if target is None:
            if "pig" not in cache:
                try:
                    cache["pig"] = plug_in_gait(trial, p)
                except MobileBodyError as error:
                    cache["pig"] = error
            if isinstance(cache["pig"], MobileBodyError):
                model[side + "axis_turns_note"] = f"common knee/ankle axis: no medial markers, no Plug-in-Gait " \
                                                  f"wand axes ({cache['pig']})"
                return None
            target, source = MIRROR[side] * cache["pig"].frames[f"{side} {segment}"][..., 1], "Plug-in-Gait wands"
        angle = angle_about(here, target, unit(where.marker(side + "KNE") - where.marker(side + "ANK")))
        out.append(float(np.nanmedian(angle)))
        sources.append(source)
    model[side + "axis_turn_sources"] = sources
    model[side + "axis_turns_sd_deg"] = [float(np.degrees(AXIS_TURN_SD["Plug-in-Gait wands" if "wands" in source
                                                                       else "medial markers"])) for source in sources]
    return out[0], out[1]


def symmetric_centre(R_pelvis, pelvis_origin, R_femur, femur_origin):
    """Hip centre by SCoRE, the symmetrical centre of rotation estimation (Ehrig et al. 2006), closed form.

    The joint centre is a point ``c_p`` fixed in the pelvis and a point ``c_f`` fixed in the femur that coincide:
    ``R_p,i c_p + o_p,i = R_f,i c_f + o_f,i`` at every frame, solved in least squares for both (6 unknowns).
    Unlike the centre transformation technique (eq. 30) it does not put the centre in the femur frame's
    ``z = 0`` plane, so it does not lean on the knee axis.  Returns ``(c_pelvis, c_femur, rms)``: the two
    estimates' mismatch RMS is the fit's quality.
    """
    ok = np.isfinite(R_femur).all(axis=(1, 2)) & np.isfinite(femur_origin).all(axis=1) \
        & np.isfinite(R_pelvis).all(axis=(1, 2)) & np.isfinite(pelvis_origin).all(axis=1)
    if ok.sum() < 10:
        raise MobileBodyError("SCoRE: fewer than 10 frames with a valid femur and pelvis")
    A = np.concatenate([R_pelvis[ok], -R_femur[ok]], axis=2).reshape(-1, 6)
    b = (femur_origin[ok] - pelvis_origin[ok]).reshape(-1)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    mismatch = (A @ x - b).reshape(-1, 3)
    return x[:3], x[3:], float(np.sqrt(np.mean(np.sum(mismatch ** 2, axis=1))))


def _hip_centre(p, side, method, given, R_pelvis, origin, sacrum, thigh, u, knee, model):
    """Hip centre in the pelvis frame: given (MRI fusion); by the centre transformation technique (eqs. 30–37) in
    the paper's femur frame (eq. 29) fused with Harrington's regression as the prior (:data:`HJC_PRIOR_SD`, its
    published spread; Davis's where the pelvic depth is unknown); by SCoRE; or by a regression alone.  An
    estimate farther than :data:`HJC_PLAUSIBLE_M` from the prior is no hip centre (thigh markers that slide
    more than the femur moves): the prior is used then, and ``model`` says so.  ``model`` gets the centre's σ
    per pelvis axis."""
    if given is not None and side in given:
        model[side + "HJC_source"] = "given (MRI fusion)"
        return np.asarray(given[side], dtype=float)
    depth = float(np.nanmean(np.linalg.norm(origin - sacrum, axis=1)))
    if method in ("ctt", "score"):
        prior_name = "harrington" if np.isfinite(depth) else "davis"
        prior = hip_joint_centre_local(replace(p, hjc=prior_name), side, depth)
        e1 = unit(_cross(thigh - knee, u))
        femur_paper = axes(e1, _cross(u, e1), u)
        if method == "ctt":
            x, centre, scatter, covariance, consistency = centre_transformation(
                R_pelvis, origin, femur_paper, knee, prior, HJC_PRIOR_SD, CTT_EFFECTIVE_FRAMES)
            sd = np.sqrt(np.diag(covariance))
            name = f"centre transformation technique fused with the {prior_name.capitalize()} prior"
            model[side + "HJC_consistency_chi2"] = consistency
            if consistency > HJC_CONSISTENCY_CHI2:
                model[side + "HJC_source"] = (f"{prior_name.capitalize()} regression: the centre transformation "
                                              f"technique disagreed with it (χ² {consistency:.0f} > "
                                              f"{HJC_CONSISTENCY_CHI2:.1f}: thigh markers sliding on the femur)")
                model[side + "HJC_sd_m"] = [HJC_PRIOR_SD] * 3
                model[side + "HJC_scatter_m"] = scatter
                return prior
        else:
            centre, x, scatter = symmetric_centre(R_pelvis, origin, femur_paper, knee)
            sd = np.full(3, np.nan)
            name = "SCoRE"
        model[side + "HJC_femur"] = x.tolist()
        model[side + "HJC_scatter_m"] = scatter
        distance = float(np.linalg.norm(centre - prior))
        if distance <= HJC_PLAUSIBLE_M:
            model[side + "HJC_source"] = name
            model[side + "HJC_sd_m"] = sd.tolist()
            return centre
        model[side + "HJC_source"] = (f"{prior_name.capitalize()} regression: the {name}'s estimate was "
                                      f"{1000 * distance:.0f} mm from it, not plausible")
        model[side + "HJC_sd_m"] = [HJC_PRIOR_SD] * 3
        return prior
    model[side + "HJC_source"] = method
    return hip_joint_centre_local(replace(p, hjc=method), side, depth)


#: the closure's bounds: femur length (m) and axis twist (rad)
CLOSURE_LENGTH_BOUNDS = (0.2, 0.7)
CLOSURE_TWIST_BOUND = np.radians(40.0)
#: the closure fit stops when a Gauss–Newton step turns the twist by less than this (rad; 6e-8 deg)
CLOSURE_TWIST_TOLERANCE = 1e-9


def _closure_residuals(basis: _TwistBasis, hip_from_knee_marker, d_knee: float, twist: float,
                       length: float | None):
    """The closure's residuals ``(|r| − L, r · u)`` (2N,) at ``twist`` and their derivative in it, with
    ``r = hip − knee centre = (hip − r_KNE) + d_knee u`` (eq. 28, (3, N)); and the femur length ``L``: ``length``
    when given, else the mean ``|r|`` (the length's least-squares value at this twist, in its bounds) — the twist's
    residuals with the length projected out, whose derivative includes the length's."""
    u, du = _axis_and_derivative(basis, twist)
    r = hip_from_knee_marker + d_knee * u
    dr = d_knee * du
    distance = np.sqrt(np.sum(r * r, axis=0))
    d_distance = np.sum(r * dr, axis=0) / distance
    d_length = 0.0
    if length is None:
        low, high = CLOSURE_LENGTH_BOUNDS
        length = float(np.mean(distance))
        if low < length < high:
            d_length = float(np.mean(d_distance))
        length = min(max(length, low), high)
    residuals = np.concatenate([distance - length, np.sum(r * u, axis=0)])
    derivative = np.concatenate([d_distance - d_length, np.sum(dr * u + r * du, axis=0)])
    return residuals, derivative, length


def _close_leg(markers, hip, d_knee, d_ankle, side, twist, length, fixed_length: bool):
    """Femur length and axis twist that close the leg chain at the hip centre (per frame ``hip``, lab): the knee
    centre at the femur length from it, and it in the leg plane (normal ``u`` through the knee centre).

    Least squares of the residuals ``|r| − L`` and ``r · u`` over the frames (``r`` = hip − knee centre; twist
    within ±40°, L within :data:`CLOSURE_LENGTH_BOUNDS`).  L enters linearly, so it is projected out (the mean
    ``|r|``, :func:`_closure_residuals`) and the twist found by Gauss–Newton on the analytic derivative of
    eqs. 26–28, all frames at once, each step halved until the sum of squares falls."""
    basis = _twist_basis(_axis_geometry(*markers, d_knee, d_ankle, side))
    offset = (hip - markers[0]).T                                # hip − r_KNE, (3, N)
    given = length if fixed_length else None
    bound = CLOSURE_TWIST_BOUND - 1e-12
    twist = min(max(float(twist), -bound), bound)
    residuals, derivative, length = _closure_residuals(basis, offset, d_knee, twist, given)
    cost = float(residuals @ residuals)
    for _ in range(100):
        step = -float(derivative @ residuals) / max(float(derivative @ derivative), 1e-300)
        for _ in range(30):                                     # backtracking: the step halved until it helps
            trial = min(max(twist + step, -bound), bound)
            trial_residuals, trial_derivative, trial_length = _closure_residuals(basis, offset, d_knee, trial,
                                                                                 given)
            trial_cost = float(trial_residuals @ trial_residuals)
            if trial_cost <= cost or abs(trial - twist) < CLOSURE_TWIST_TOLERANCE:
                break
            step /= 2
        moved = abs(trial - twist)
        if trial_cost > cost:
            break
        twist, residuals, derivative, length, cost = trial, trial_residuals, trial_derivative, trial_length, trial_cost
        if moved < CLOSURE_TWIST_TOLERANCE:
            break
    return float(length), float(twist)
