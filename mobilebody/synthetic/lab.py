"""The synthetic gait lab: true motion, markers with soft-tissue artefact, force plates and the truth.

Pipeline for one subject (all vectorised over time):

1. joint angles of normal gait (periodic splines of typical curves, varied per subject) in Vicon's conventions,
   with true secondary knee motion coupled to flexion and ankle rotation about an oblique axis;
2. forward kinematics from the pelvis (prescribed translation and rotation) to the feet, at 1 kHz;
3. markers on the bones (Plug-in-Gait set + medial markers in the static + the paper's tibia device), with
   landmark misplacement, soft-tissue artefact (rigid cluster motion driven by joint angles, per-marker terms,
   a wobbling transient after heel strike) scaled by ``sta_scale``, and white noise;
4. ground reaction forces from whole-body linear momentum (Dempster segment masses; head-arms-trunk carried by
   the pelvis), shared between the feet in double support, with the COP rolling from heel to toe;
   two force plates under one right and the following left footfall;
5. the true joint forces and moments by Newton–Euler from the feet up, with those ground reactions.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import CubicSpline

from ..constants import GRAVITY
from ..errors import MobileBodyError
from ..io import write_trial
from ..io._atomic import atomic_output
from ..io.forceplates import decode_force_plates
from ..kinematics.conventions import (
    ANGLE_SIGNS,
    MIRROR,
    SIDES,
    clinical_to_rotation,
    vicon_angle,
)
from ..kinematics.frames import (
    angular_velocity,
    rot_x,
    rot_y,
    rot_z,
    time_derivatives,
    to_lab,
)
from ..model.inverse_dynamics import proximal_reaction
from ..subject import Subject
from ..trial import Event, ForcePlates, Trial
from .subject import (
    ANTEVERSION_MEAN,
    ANTEVERSION_ROTATION,
    DEMPSTER,
    SyntheticSubject,
    make_subject,
)

__all__ = ["SyntheticSession", "generate", "GAIT_CURVES", "clinical_to_rotation"]

_PHASE = np.linspace(0.0, 1.0, 11)

#: Typical normal-gait curves (degrees) at 0, 10, …, 100 % of the gait cycle (right side; the left is half a
#: cycle later).  Hip/knee/ankle sagittal after Winter/Perry normative data, rounded.
GAIT_CURVES = {
    "hip_flexion": [30, 25, 15, 5, -3, -10, -5, 10, 25, 32, 30],
    "hip_adduction": [2, 6, 7, 5, 3, -2, -6, -5, -2, 0, 2],
    "hip_rotation": [4, 3, 0, -3, -5, -3, 0, 3, 5, 6, 4],
    "knee_flexion": [4, 16, 18, 10, 5, 8, 36, 60, 45, 12, 4],
    "ankle_dorsiflexion": [0, -5, 3, 8, 10, 5, -15, -8, 0, 2, 0],
    "subtalar_inversion": [1, -3, -2, -1, 0, 2, 4, 2, 1, 1, 1],
    "pelvis_tilt": [10, 11, 10, 9, 10, 11, 10, 9, 10, 11, 10],
    "pelvis_obliquity": [0, 3, 4, 2, 0, -2, -4, -3, -1, 0, 0],
    "pelvis_rotation": [5, 4, 2, 0, -2, -4, -5, -3, 0, 3, 5],
}


def _curve(name: str, rng: np.random.Generator) -> CubicSpline:
    values = np.radians(np.asarray(GAIT_CURVES[name], dtype=float))
    scale = rng.uniform(0.85, 1.15)
    offset = np.radians(rng.uniform(-2.0, 2.0))
    mean = values[:-1].mean()
    varied = mean + offset + scale * (values - mean)
    varied[-1] = varied[0]
    return CubicSpline(_PHASE, varied, bc_type="periodic")


def _axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues rotation about a fixed unit ``axis`` (3,) by ``angle`` (T,)."""
    k = np.asarray(axis, dtype=float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


@dataclass
class SyntheticSession:
    """A generated subject: static and walking trials as Vicon would record them, and the truth."""

    subject: SyntheticSubject
    static: Trial
    walk: Trial
    truth: dict
    static_truth: dict
    seed: int
    sta_scale: float
    noise: float
    settings: dict = field(default_factory=dict)
    model: dict = field(default_factory=dict)

    def pose(self, t: np.ndarray) -> dict:
        """True segment poses of the walk at any times ``t`` (s), e.g. for independent checks of the truth."""
        m = self.model
        return _pose(self.subject, np.asarray(t, dtype=float), m["curves"], self.settings["stride_time"],
                     self.settings["speed"], False, m["phase0"], m["coupling"])


# ---------------------------------------------------------------------------------------------- kinematics
def _pose(subject: SyntheticSubject, t: np.ndarray, curves: dict, stride_time: float, speed: float,
          static: bool, rng_phase: float, knee_coupling: dict, sway: np.ndarray | None = None) -> dict:
    """True segment poses at times ``t``: rotations (T, 3, 3) and joint centres (T, 3), lab frame."""
    T = t.size
    phase_r = (t / stride_time + rng_phase) % 1.0
    phases = {"R": phase_r, "L": (phase_r + 0.5) % 1.0}
    out = {"phase": phases}
    if static:
        angle = {name: np.full(T, 0.0) for name in GAIT_CURVES}
        for name, value in (("hip_flexion", 3.0), ("knee_flexion", 4.0), ("ankle_dorsiflexion", 2.0),
                            ("pelvis_tilt", 9.0)):
            angle[name] = np.full(T, np.radians(value))
        angles = {s: angle for s in SIDES}
    else:
        angles = {s: {name: curves[s][name](phases[s]) for name in GAIT_CURVES} for s in SIDES}
    a_pel = angles["L"]
    if static:
        pelvis_clin = np.stack([a_pel["pelvis_tilt"], a_pel["pelvis_obliquity"], a_pel["pelvis_rotation"]], -1)
    else:
        # the pelvis follows the right side's curves at the right side's phase (GAIT_CURVES are the right's)
        pr = {name: curves["R"][name](phases["R"]) for name in ("pelvis_tilt", "pelvis_obliquity", "pelvis_rotation")}
        pelvis_clin = np.stack([pr["pelvis_tilt"], pr["pelvis_obliquity"], pr["pelvis_rotation"]], -1)
    # so they are read in the right side's sign convention; the static's obliquity and rotation are zero, where
    # both conventions agree
    R_pelvis = clinical_to_rotation(pelvis_clin, "Pelvis", "L" if static else "R")
    height = subject.leg_length[0] * 0.93 + subject.hip_centre[0, 2] * 0 + 0.07
    if static:
        origin = np.zeros((T, 3)) + np.array([0.0, 0.0, height])
        if sway is not None:
            origin = origin + sway
    else:
        cyc = 2 * np.pi * phase_r
        origin = np.stack([speed * t + 0.01 * np.sin(2 * cyc), 0.02 * np.sin(cyc),
                           height + 0.012 * np.cos(2 * cyc)], axis=-1)
    out.update(R_pelvis=R_pelvis, pelvis_origin=origin, angles=angles, pelvis_clinical=pelvis_clin)
    for i, side in enumerate(SIDES):
        a = angles[side]
        mirror = MIRROR[side]
        # the anteversion's share of hip rotation in walking; standing for the static, the feet are set straight
        internal = 0.0 if static else ANTEVERSION_ROTATION * (subject.anteversion[i] - ANTEVERSION_MEAN)
        hip_clin = np.stack([a["hip_flexion"], a["hip_adduction"], a["hip_rotation"] + internal], -1)
        knee_clin = coupled_knee_angles(a["knee_flexion"], knee_coupling[side])
        R_femur = R_pelvis @ clinical_to_rotation(hip_clin, "Hip", side)
        hjc = to_lab(R_pelvis, origin, subject.hip_centre[i])
        kjc = hjc - R_femur[..., 2] * subject.femur_length[i]
        R_tibia = R_femur @ clinical_to_rotation(knee_clin, "Knee", side)
        ajc = kjc - R_tibia[..., 2] * subject.tibia_length[i]
        frontal, transverse = subject.ankle_axis_tilt[i]
        ankle_axis = rot_x(mirror * frontal) @ rot_z(mirror * transverse) @ np.array([0.0, 1.0, 0.0])
        # dorsiflexion turns the foot by −angle about the (left-pointing) ankle axis; the neutral foot has X up
        # and Z backwards (Plug-in-Gait's foot axes); subtalar inversion about the foot's long axis
        # the foot turned out by the thigh–foot angle about its vertical (X)
        R_ankle = _axis_rotation(ankle_axis, -a["ankle_dorsiflexion"]) @ rot_y(-np.pi / 2) \
            @ rot_x(mirror * subject.thigh_foot_angle[i]) @ rot_z(-mirror * a["subtalar_inversion"])
        R_foot = R_tibia @ R_ankle
        # Vicon's torsioned tibia (the TI bone, the ankle angles' proximal frame): Z the tibia's, Y the ankle
        # axis made normal to it
        torsion = np.arctan2(-ankle_axis[0], ankle_axis[1])
        R_tibia_torsioned = R_tibia @ rot_z(torsion)
        out[side] = dict(R_femur=R_femur, R_tibia=R_tibia, R_tibia_torsioned=R_tibia_torsioned, R_foot=R_foot,
                         hjc=hjc, kjc=kjc, ajc=ajc,
                         ankle_axis=ankle_axis, hip_clinical=hip_clin, knee_clinical=knee_clin,
                         toe=to_lab(R_foot, ajc, subject.toe[i]), heel=to_lab(R_foot, ajc, subject.heel[i]))
    return out


def coupled_knee_angles(flexion, coupling) -> np.ndarray:
    """The true knee's Vicon angles (..., 3) at ``flexion`` (rad): ab/adduction and rotation linear in flexion,
    ``coupling = (aa_0, aa_slope, rot_0, rot_slope)`` (rad, rad per rad)."""
    flexion = np.asarray(flexion, dtype=float)
    return np.stack([flexion, coupling[0] + coupling[1] * flexion, coupling[2] + coupling[3] * flexion], -1)


def true_angles(pose: dict) -> dict[str, np.ndarray]:
    """Vicon-convention joint angles of the true segment frames (rad): the truth Plug-in-Gait is scored on."""
    out = {}
    T = pose["R_pelvis"].shape[0]
    prog = np.broadcast_to(np.eye(3), (T, 3, 3))
    for side in SIDES:
        leg = pose[side]
        out[side + "PelvisAngles"] = vicon_angle(prog, pose["R_pelvis"], ANGLE_SIGNS["Pelvis"][side])
        out[side + "HipAngles"] = vicon_angle(pose["R_pelvis"], leg["R_femur"], ANGLE_SIGNS["Hip"][side])
        out[side + "KneeAngles"] = vicon_angle(leg["R_femur"], leg["R_tibia"], ANGLE_SIGNS["Knee"][side])
        out[side + "AnkleAngles"] = vicon_angle(leg["R_tibia_torsioned"], leg["R_foot"], ANGLE_SIGNS["Ankle"][side],
                                           order=(0, 2, 1),
                                           flexion_offset=np.pi / 2)
        out[side + "FootProgressAngles"] = vicon_angle(prog, leg["R_foot"], ANGLE_SIGNS["FootProgress"][side],
                                                  order=(0, 2, 1))
    return out


# -------------------------------------------------------------------------------------------------- markers
#: Marker definitions: segment, and a function of (subject, side) giving the point in segment coordinates.
def _marker_layout(subject: SyntheticSubject, side: str, i: int, static: bool, device: bool) -> dict:
    r = subject.marker_radius
    mirror = MIRROR[side]
    Lf, Lt = subject.femur_length[i], subject.tibia_length[i]
    kw, aw = subject.knee_width[i], subject.ankle_width[i]
    frontal, transverse = subject.ankle_axis_tilt[i]
    axis = rot_x(mirror * frontal) @ rot_z(mirror * transverse) @ np.array([0.0, 1.0, 0.0])
    # ankle markers live on the tibia: the ankle axis in tibia coordinates
    ank = mirror * (aw / 2 + r) * axis + np.array([0.0, 0.0, 0.0])
    # the shank wand in the plane of the tibia's long axis and the (oblique) ankle axis, as clinicians align it
    lateral = axis - axis[2] * np.array([0.0, 0.0, 1.0])
    lateral = lateral / np.linalg.norm(lateral)
    layout = {
        side + "THI": ("femur", np.array([0.0, mirror * (kw / 2 + 0.03), 0.55 * Lf])),
        side + "KNE": ("femur", np.array([0.0, mirror * (kw / 2 + r), 0.0])),
        side + "TIB": ("tibia", mirror * (aw / 2 + 0.035) * lateral + np.array([0.0, 0.0, 0.45 * Lt])),
        side + "ANK": ("tibia", ank),
        side + "HEE": ("foot", subject.heel[i] + np.array([0.0, 0.0, r])),
        side + "TOE": ("foot", subject.toe[i] + np.array([r, 0.0, 0.0])),
    }
    if static:
        layout[side + "KNM"] = ("femur", np.array([0.0, -mirror * (kw / 2 + r), 0.0]))
        layout[side + "MMA"] = ("tibia", -mirror * (aw / 2 + r) * axis)
    if device:
        # the paper's tibia device: two markers on a rigid bow close to the anterior crest, a third on the skin
        # above the crest near the foot, medially
        layout[side + "TIBM1"] = ("tibia", np.array([0.055, mirror * 0.012, 0.70 * Lt]))
        layout[side + "TIBM2"] = ("tibia", np.array([0.050, mirror * 0.012, 0.42 * Lt]))
        layout[side + "TIBM3"] = ("tibia", np.array([0.030, -mirror * 0.018, 0.14 * Lt]))
    return layout


def _pelvis_layout(subject: SyntheticSubject) -> dict:
    a, p, d = subject.asis_half_width, subject.psis_half_width, subject.pelvis_depth
    return {"LASI": ("pelvis", np.array([0.0, a, 0.0])), "RASI": ("pelvis", np.array([0.0, -a, 0.0])),
            "LPSI": ("pelvis", np.array([-d, p, 0.0])), "RPSI": ("pelvis", np.array([-d, -p, 0.0]))}


_NEAR_JOINT = ("KNE", "THI", "ANK", "KNM", "MMA")
_ANATOMICAL = ("ASI", "PSI", "KNE", "ANK", "HEE", "TOE", "KNM", "MMA")


def _markers(subject: SyntheticSubject, pose: dict, rng: np.random.Generator, sta_scale: float, noise: float,
             static: bool, misplacement: dict, sta: dict, strikes: dict, t: np.ndarray, only=None):
    """Marker trajectories (T, N, 3) with artefact; the artefact model is drawn once per subject (``sta``)."""
    layout = dict(_pelvis_layout(subject))
    for i, side in enumerate(SIDES):
        layout.update(_marker_layout(subject, side, i, static, device=True))
    frames = {"pelvis": (pose["R_pelvis"], pose["pelvis_origin"])}
    for side in SIDES:
        leg = pose[side]
        frames[side + "femur"] = (leg["R_femur"], leg["kjc"])
        frames[side + "tibia"] = (leg["R_tibia"], leg["ajc"])
        frames[side + "foot"] = (leg["R_foot"], leg["ajc"])
    labels = [name for name in layout if only is None or name in only]
    T = t.size
    out = np.empty((T, len(labels), 3))
    drivers = _drivers(pose)
    for j, name in enumerate(labels):
        segment, local = layout[name]
        key = segment if segment == "pelvis" else name[0] + segment
        local = local + misplacement.get(name, 0.0)
        R, origin = frames[key]
        artefact = np.zeros((T, 3))
        if sta_scale > 0:
            artefact = sta_scale * _artefact(name, key, local, drivers, sta, strikes, t)
        out[:, j] = to_lab(R, origin, local + artefact)
    if noise > 0:
        out += rng.normal(scale=noise, size=out.shape)
    return labels, out


def _drivers(pose: dict) -> dict:
    """Joint angles that drive the artefact of each segment (rad), per side."""
    d = {}
    for side in SIDES:
        a = pose["angles"][side]
        d[side] = np.stack([a["hip_flexion"], a["hip_adduction"], a["hip_rotation"], a["knee_flexion"],
                            a["ankle_dorsiflexion"]], -1)
    return d


def draw_artefact_model(rng: np.random.Generator) -> dict:
    """Per-subject soft-tissue artefact coefficients (literature amplitudes; random signs per subject)."""
    def signed(lo, hi, size=None):
        return rng.uniform(lo, hi, size) * rng.choice([-1.0, 1.0], size)

    deg = np.pi / 180
    model = {}
    for side in SIDES:
        model[side + "femur"] = {
            # translation (m per rad of [hip flex, hip add, hip rot, knee flex, ankle]) in femur axes (x AP, z PD)
            "T": np.array([[0, 0, 0, signed(0.05, 0.15) * 1e-3 / deg, 0],
                           [0, 0, 0, signed(0.02, 0.06) * 1e-3 / deg, 0],
                           [signed(0.05, 0.1) * 1e-3 / deg, 0, 0, signed(0.15, 0.25) * 1e-3 / deg, 0]]),
            # rotation vector (rad per rad) about femur x, y (ML), z (long axis), literature.md's coefficients:
            # the thigh cluster turns 5–10° about the long axis over a stride
            "R": np.array([[0, 0, 0, signed(0.01, 0.03), 0],
                           [0, 0, 0, signed(0.05, 0.10), 0],
                           [0, 0, signed(0.2, 0.4), signed(0.05, 0.1), 0]]),
            "wobble": rng.uniform(0.002, 0.005), "frequency": rng.uniform(10, 20),
        }
        model[side + "tibia"] = {
            "T": np.array([[0, 0, 0, signed(0.05, 0.1) * 1e-3 / deg, 0],
                           [0, 0, 0, signed(0.02, 0.04) * 1e-3 / deg, 0],
                           [0, 0, 0, signed(0.05, 0.1) * 1e-3 / deg, 0]]),
            "R": np.array([[0, 0, 0, signed(0.005, 0.02), 0],
                           [0, 0, 0, signed(0.02, 0.04), 0],
                           [0, 0, 0, signed(0.03, 0.08), 0]]),
            "wobble": rng.uniform(0.001, 0.003), "frequency": rng.uniform(10, 20),
        }
        model[side + "foot"] = {"T": np.array([[0, 0, 0, 0, signed(0.02, 0.05) * 1e-3 / deg]] * 3),
                                "R": np.zeros((3, 5)), "wobble": 0.0, "frequency": 15.0}
    model["pelvis"] = {"T": np.array([[signed(0.1, 0.2) * 1e-3 / deg, 0, 0, 0, 0],
                                      [0, 0, 0, 0, 0], [signed(0.05, 0.1) * 1e-3 / deg, 0, 0, 0, 0]]),
                       "R": np.array([[signed(0.02, 0.05), 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 0, 0]]),
                       "wobble": 0.0, "frequency": 15.0}
    model["marker"] = {}       # per-marker terms, filled lazily (amplitude in m, direction, driver weights)
    model["rng"] = np.random.default_rng(rng.integers(2 ** 32))
    return model


def _artefact(name: str, key: str, local: np.ndarray, drivers: dict, sta: dict, strikes: dict,
              t: np.ndarray) -> np.ndarray:
    """Artefact displacement of one marker in its segment's coordinates (T, 3)."""
    side = name[0] if key != "pelvis" else "L"
    model = sta[key]
    theta = drivers[side] - drivers[side].mean(axis=0)
    if key == "pelvis":
        theta = 0.5 * (drivers["L"] + drivers["R"]) - 0.5 * (drivers["L"] + drivers["R"]).mean(axis=0)
    translation = theta @ model["T"].T
    rotation = theta @ model["R"].T                                             # small rotation vectors
    centroid = {"femur": np.array([0.0, 0.0, 0.3]), "tibia": np.array([0.0, 0.0, 0.25]),
                "foot": np.zeros(3), "pelvis": np.zeros(3)}[key[1:] if key != "pelvis" else "pelvis"]
    arm = local - centroid
    rigid = translation + np.cross(rotation, arm)
    device = "TIBM1" in name or "TIBM2" in name
    if device:
        return 0.02 * rigid                       # the rigid bow barely moves against the bone (< 1 mm)
    if name not in sta["marker"]:
        g = sta["rng"]
        base = {"femur": 0.0035, "tibia": 0.003, "foot": 0.0018, "pelvis": 0.005}[key[1:] if key != "pelvis"
                                                                                     else "pelvis"]
        if name[1:] in _NEAR_JOINT:
            base *= 2.5 if key.endswith("femur") else 1.4
        direction = g.normal(size=3)
        sta["marker"][name] = (base * g.uniform(0.7, 1.3), direction / np.linalg.norm(direction),
                               g.normal(size=5))
    amplitude, direction, weights = sta["marker"][name]
    span = np.maximum(np.ptp(theta, axis=0), 1e-3)
    signal = np.tanh((theta / span) @ weights)
    specific = amplitude * signal[:, None] * direction
    wobble = np.zeros_like(specific)
    if model["wobble"] > 0 and strikes.get(side) is not None:
        for strike in strikes[side]:
            dt = t - strike
            after = dt >= 0
            wobble[after, 0] += model["wobble"] * np.exp(-dt[after] / 0.05) * np.sin(2 * np.pi * model["frequency"]
                                                                                    * dt[after])
    return rigid + specific + wobble


# ------------------------------------------------------------------------------------------------- dynamics
def _segments(subject: SyntheticSubject, pose: dict) -> dict:
    """Mass, CoM (T, 3), rotation and inertia (3, 3, segment axes) of every segment."""
    M = subject.body_mass
    segs = {}
    for i, side in enumerate(SIDES):
        leg = pose[side]
        for name, top, bottom, R in (("thigh", leg["hjc"], leg["kjc"], leg["R_femur"]),
                                     ("shank", leg["kjc"], leg["ajc"], leg["R_tibia"])):
            frac, com, k = DEMPSTER[name]
            length = np.linalg.norm(top[0] - bottom[0])
            m = frac * M
            inertia = m * (k * length) ** 2 * np.diag([1.0, 1.0, 0.2])
            segs[side + name] = dict(m=m, com=top + com * (bottom - top), R=R, I=inertia)
        frac, com, k = DEMPSTER["foot"]
        length = np.linalg.norm(subject.toe[i] - subject.heel[i])
        m = frac * M
        centre = to_lab(leg["R_foot"], leg["ajc"], 0.5 * (subject.toe[i] + subject.heel[i]) * np.array([0.3, 1, 1]))
        segs[side + "foot"] = dict(m=m, com=centre, R=leg["R_foot"],
                                   I=m * (k * length) ** 2 * np.diag([1.0, 1.0, 0.25]))
    m_hat = M - sum(s["m"] for s in segs.values())
    segs["hat"] = dict(m=m_hat, com=to_lab(pose["R_pelvis"], pose["pelvis_origin"], np.array([-0.04, 0.0, 0.28])),
                       R=pose["R_pelvis"], I=m_hat * np.diag([0.18 ** 2, 0.17 ** 2, 0.08 ** 2]))
    return segs


def _contact(phase: np.ndarray, stance: float = 0.62) -> np.ndarray:
    return phase < stance


def _ground_reactions(subject: SyntheticSubject, pose: dict, segs: dict, dt: float, stance: float = 0.62):
    """Ground reaction force of each foot (T, 3), its COP (T, 3) on the floor (z = 0), and the total."""
    total = np.zeros_like(pose["pelvis_origin"])
    for seg in segs.values():
        _, a = time_derivatives(seg["com"], dt)
        total += seg["m"] * (a - GRAVITY)
    contact = {s: _contact(pose["phase"][s], stance) for s in SIDES}
    weight = {}
    for s in SIDES:
        other = "R" if s == "L" else "L"
        phase = pose["phase"][s]
        w = contact[s].astype(float)
        # double support after this foot's strike (the other foot still down): hand the load over smoothly
        loading = contact[s] & contact[other] & (phase < 0.5)
        ramp = np.clip(phase / (stance - 0.5), 0.0, 1.0)
        w = np.where(loading, 0.5 - 0.5 * np.cos(np.pi * ramp), w)
        unloading = contact[s] & contact[other] & (phase >= 0.5)
        down = np.clip((phase - 0.5) / (stance - 0.5), 0.0, 1.0)
        w = np.where(unloading, 0.5 + 0.5 * np.cos(np.pi * down), w)
        weight[s] = w
    norm = weight["L"] + weight["R"]
    forces, cops = {}, {}
    for i, s in enumerate(SIDES):
        share = np.divide(weight[s], norm, out=np.zeros_like(norm), where=norm > 0)
        forces[s] = total * share[:, None]
        heel, toe = pose[s]["heel"], pose[s]["toe"]
        progress = np.clip(pose["phase"][s] / stance, 0.0, 1.0) ** 0.8
        cop = heel + (toe - heel) * (0.9 * progress)[:, None]
        cop[:, 2] = 0.0
        cops[s] = np.where(share[:, None] > 0, cop, np.nan)
    return forces, cops, total, contact


def _newton_euler(segs: dict, pose: dict, forces: dict, cops: dict, dt: float) -> dict:
    """True joint reactions from the feet up: force and moment of the proximal on the distal segment (lab)."""
    out = {}
    for side in SIDES:
        leg = pose[side]
        F_d = forces[side]
        p_d = np.where(np.isfinite(cops[side]), cops[side], leg["ajc"])
        M_d = np.zeros_like(F_d)
        for seg_name, joint, centre in (("foot", "Ankle", leg["ajc"]), ("shank", "Knee", leg["kjc"]),
                                        ("thigh", "Hip", leg["hjc"])):
            seg = segs[side + seg_name]
            _, a = time_derivatives(seg["com"], dt)
            w, dw = angular_velocity(seg["R"], dt)
            F_p, M_p = proximal_reaction(seg["m"], seg["R"] @ seg["I"] @ np.swapaxes(seg["R"], 1, 2), seg["com"], a,
                                         w, dw, centre, F_d, M_d, p_d)
            out[side + joint] = dict(force=F_p, moment=M_p, centre=centre)
            F_d, M_d, p_d = -F_p, -M_p, centre
    return out


def _events(pose: dict, t: np.ndarray, stance: float) -> tuple[dict, list[Event]]:
    strikes, events = {}, []
    for s, context in (("L", "Left"), ("R", "Right")):
        phase = pose["phase"][s]
        wraps = np.flatnonzero(np.diff(phase) < -0.5) + 1
        offs = np.flatnonzero((phase[:-1] < stance) & (phase[1:] >= stance)) + 1
        strikes[s] = t[wraps]
        for k in wraps:
            events.append(("Foot Strike", context, k))
        for k in offs:
            events.append(("Foot Off", context, k))
    return strikes, events


# -------------------------------------------------------------------------------------------------- session
def _plates(pose_fine: dict, forces: dict, cops: dict, t_fine: np.ndarray, strikes: dict, stance: float,
            stride_time: float):
    """Two force plates under a right footfall near the middle of the walk and the following left one."""
    right = strikes["R"]
    middle = right[np.argmin(np.abs(right - 0.5 * t_fine[-1]))] if len(right) else np.inf
    chosen = [("R", middle)]
    left_after = strikes["L"][strikes["L"] > middle]
    if len(left_after) == 0:
        raise MobileBodyError(f"synthetic walk of {t_fine[-1]:.2f} s is too short for the two force plates (a right "
                              "footfall and the left one after it): generate at least 2 strides")
    chosen.append(("L", left_after[0]))
    corners, channels = [], []
    half = np.array([0.25, 0.20])              # plate 500 mm along progression, 400 mm wide
    for side, strike in chosen:
        on = (t_fine >= strike) & (t_fine < strike + stance * stride_time)
        centre = np.nanmean(cops[side][on, :2], axis=0)
        c = np.array([[centre[0] + half[0], centre[1] - half[1], 0.0], [centre[0] - half[0], centre[1] - half[1], 0.0],
                      [centre[0] - half[0], centre[1] + half[1], 0.0], [centre[0] + half[0], centre[1] + half[1], 0.0]])
        R = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])     # plate axes: x = c1 − c2, y = c1 − c4, z down
        grf = np.where(on[:, None], forces[side], 0.0)
        cop = np.where(on[:, None] & np.isfinite(cops[side]), cops[side], c.mean(axis=0))
        moment = np.cross(cop - c.mean(axis=0), grf)                    # about the surface centre, no free moment
        F = grf @ R                                                     # Rᵀ·F per sample (plate axes)
        Mp = moment @ R
        channels.append(np.column_stack([F, Mp * 1000.0]))              # N, N·mm
        corners.append(c)
    return chosen, np.array(corners), np.concatenate(channels, axis=1)


#: Stance as a fraction of the gait cycle.
_STANCE = 0.62

#: Landmark markers that a clinician places by palpation, so each is misplaced by a random offset.
_PALPATED = ("LASI", "RASI", "LPSI", "RPSI", "LKNE", "RKNE", "LANK", "RANK", "LHEE", "RHEE", "LTOE", "RTOE",
             "LKNM", "RKNM", "LMMA", "RMMA")

#: The medial knee and ankle markers: in every static, and worn during the walk too.
_MEDIAL = {"LKNM", "RKNM", "LMMA", "RMMA"}

#: The force plates' analog channels (plate 1, then plate 2) and their units.
_ANALOG_LABELS = tuple(f"{c}{p}" for p in (1, 2) for c in ("Fx", "Fy", "Fz", "Mx", "My", "Mz"))
_ANALOG_UNITS = ("N", "N", "N", "Nmm", "Nmm", "Nmm") * 2


@dataclass(frozen=True, eq=False)
class _GaitModel:
    """What one subject's walk is drawn from: its curves and knee coupling, stride, artefact and misplacement."""

    curves: dict                       # side → curve name → periodic spline of gait phase (rad)
    coupling: dict                     # side → knee coupling (aa_0, aa_slope, rot_0, rot_slope), rad, rad per rad
    stride_time: float                 # s
    speed: float                       # m/s
    phase0: float                      # right gait phase at t = 0
    sta: dict                          # soft-tissue artefact model (:func:`draw_artefact_model`), filled lazily
    misplacement: dict                 # marker → offset (3,) in its segment, m


@dataclass(frozen=True, eq=False)
class _WalkKinematics:
    """The walk at the marker rate: times (s), true poses, footfalls, events and the markers (m) but the medial."""

    t: np.ndarray
    pose: dict
    strikes: dict
    events: tuple[Event, ...]
    labels: list[str]
    markers: np.ndarray


@dataclass(frozen=True, eq=False)
class _WalkDynamics:
    """The walk at the analog rate: ground reactions, true joint reactions and the two force plates' recording."""

    factor: int                        # analog samples per marker frame
    forces: dict                       # side → ground reaction (Ta, 3), N
    cops: dict                         # side → centre of pressure (Ta, 3), m; NaN in swing
    contact: dict                      # side → foot on the ground (Ta,)
    joints: dict                       # joint → force (N), moment (N·m), centre (m)
    chosen: list                       # (side, strike time in s) of the footfall on each plate
    channels: np.ndarray               # (Ta, 12) plate channels, N and N·mm
    plates: ForcePlates


def generate(seed: int = 0, *, sta_scale: float = 1.0, strides: int = 8, noise: float = 0.5e-3,
             exact_landmarks: bool = False, hip_error: bool = True, oblique_ankle: bool = True,
             secondary_knee: bool = True, subtalar: bool = True, rate: float = 100.0,
             analog_rate: float = 1000.0) -> SyntheticSession:
    """Generate one synthetic subject: static and walking trials and the truth.

    Parameters
    ----------
    sta_scale : float
        Scale of the soft-tissue artefact (1 = literature amplitudes, 0 = markers rigid on the bones).
    noise : float, m
        Standard deviation of the white measurement noise.
    exact_landmarks : bool
        No landmark misplacement (markers exactly where Plug-in-Gait assumes them).
    hip_error, oblique_ankle, secondary_knee, subtalar : bool
        Realistic features that Plug-in-Gait's assumptions do not cover; all False (with ``sta_scale=0``,
        ``noise=0``, ``exact_landmarks=True``) makes Plug-in-Gait exact.
    """
    # one stream for the session's draws and every marker noise, consumed stage by stage in this order: the walk's
    # medial markers come last so that the other numbers do not change
    rng = np.random.default_rng(seed)
    subject = make_subject(seed, hip_error=hip_error, oblique_ankle=oblique_ankle)
    gait = _draw_gait(seed, rng, subject, secondary_knee=secondary_knee, subtalar=subtalar,
                      exact_landmarks=exact_landmarks)
    kinematics = _walk_kinematics(subject, gait, rng, sta_scale, noise, strides, rate)
    dynamics = _walk_dynamics(subject, gait, kinematics, rate, analog_rate)
    vicon_subject = _vicon_subject(subject, seed)
    walk = Trial(markers=kinematics.markers, labels=tuple(kinematics.labels), rate=rate, first_frame=1,
                 analog=dynamics.channels, analog_labels=_ANALOG_LABELS, analog_units=_ANALOG_UNITS,
                 analog_rate=analog_rate, force_plates=dynamics.plates, events=kinematics.events,
                 subject=vicon_subject, source=f"synthetic-{seed}-walk")
    static, pose_static, t_static = _static_trial(subject, gait, rng, sta_scale, noise, rate, vicon_subject, seed)
    walk = _with_medial_markers(walk, subject, gait, kinematics, rng, sta_scale, noise)
    truth = _walk_truth(subject, kinematics, dynamics)
    static_truth = _truth(pose_static, subject)
    static_truth["time"] = t_static
    settings = dict(seed=seed, sta_scale=sta_scale, noise=noise, strides=strides, exact_landmarks=exact_landmarks,
                    hip_error=hip_error, oblique_ankle=oblique_ankle, secondary_knee=secondary_knee,
                    subtalar=subtalar, rate=rate, analog_rate=analog_rate, stride_time=gait.stride_time,
                    speed=gait.speed)
    return SyntheticSession(subject, static, walk, truth, static_truth, seed, sta_scale, noise, settings,
                            model=dict(curves=gait.curves, coupling=gait.coupling, phase0=gait.phase0,
                                       artefact=gait.sta))


def _gait_curves(seed: int, subtalar: bool) -> dict:
    """Each side's joint-angle curves, varied per subject: each curve from a stream of its own (seed, curve,
    side), so a curve does not change when another is added."""
    curves = {s: {name: _curve(name, np.random.default_rng([seed, k, j]))
                  for k, name in enumerate(GAIT_CURVES)} for j, s in enumerate(SIDES)}
    # one pelvis: the left side's pelvis curves are the right's
    for name in ("pelvis_tilt", "pelvis_obliquity", "pelvis_rotation"):
        curves["L"][name] = curves["R"][name]
    if not subtalar:
        for s in SIDES:
            curves[s]["subtalar_inversion"] = CubicSpline(_PHASE, np.zeros(11), bc_type="periodic")
    return curves


def _draw_gait(seed: int, rng: np.random.Generator, subject: SyntheticSubject, *, secondary_knee: bool,
               subtalar: bool, exact_landmarks: bool) -> _GaitModel:
    """The subject's walk: curves, knee coupling, stride time, speed, phase, artefact model and misplacement."""
    curves = _gait_curves(seed, subtalar)
    coupling = {}
    for s in SIDES:
        if secondary_knee:
            coupling[s] = (np.radians(rng.uniform(0.5, 2.0)), rng.uniform(-0.10, -0.06),
                           np.radians(rng.uniform(-5.0, -2.0)), rng.uniform(0.15, 0.25))
        else:
            coupling[s] = (0.0, 0.0, 0.0, 0.0)
    stride_time = rng.uniform(1.0, 1.15)
    speed = 1.5 * subject.leg_length[0] * rng.uniform(0.92, 1.05) / stride_time
    phase0 = rng.uniform(0, 1)
    sta = draw_artefact_model(rng)
    misplacement = {}
    if not exact_landmarks:
        for name in _PALPATED:
            misplacement[name] = rng.normal(scale=0.003, size=3)
    return _GaitModel(curves=curves, coupling=coupling, stride_time=stride_time, speed=speed, phase0=phase0,
                      sta=sta, misplacement=misplacement)


def _walk_kinematics(subject: SyntheticSubject, gait: _GaitModel, rng: np.random.Generator, sta_scale: float,
                     noise: float, strides: int, rate: float) -> _WalkKinematics:
    """True poses, footfalls and events of ``strides`` strides at ``rate`` (Hz), and the markers but the medial."""
    n = int(round(strides * gait.stride_time * rate))
    t = np.arange(n) / rate
    pose = _pose(subject, t, gait.curves, gait.stride_time, gait.speed, False, gait.phase0, gait.coupling)
    strikes, event_list = _events(pose, t, _STANCE)
    labels, markers = _markers(subject, pose, rng, sta_scale, noise, False, gait.misplacement, gait.sta, strikes, t)
    events = tuple(sorted((Event(context, label, float(t[k]), int(k) + 1) for label, context, k in event_list),
                          key=lambda e: e.time))
    return _WalkKinematics(t=t, pose=pose, strikes=strikes, events=events, labels=labels, markers=markers)


def _walk_dynamics(subject: SyntheticSubject, gait: _GaitModel, kinematics: _WalkKinematics, rate: float,
                   analog_rate: float) -> _WalkDynamics:
    """Ground and joint reactions at ``analog_rate`` (Hz), finer than the markers for the derivatives, and the
    two force plates under a right footfall and the left one after it."""
    factor = int(round(analog_rate / rate))
    t_fine = np.arange(kinematics.t.size * factor) / analog_rate
    pose_fine = _pose(subject, t_fine, gait.curves, gait.stride_time, gait.speed, False, gait.phase0, gait.coupling)
    segs = _segments(subject, pose_fine)
    forces, cops, _, contact = _ground_reactions(subject, pose_fine, segs, 1.0 / analog_rate, _STANCE)
    joints = _newton_euler(segs, pose_fine, forces, cops, 1.0 / analog_rate)
    chosen, corners, channels = _plates(pose_fine, forces, cops, t_fine, kinematics.strikes, _STANCE,
                                        gait.stride_time)
    group = {"USED": {"value": np.array([2])}, "TYPE": {"value": np.array([2, 2])},
             "CORNERS": {"value": np.transpose(corners, (2, 1, 0)) * 1000.0},
             "ORIGIN": {"value": np.zeros((3, 2))}, "CHANNEL": {"value": np.arange(1, 13).reshape(2, 6).T}}
    plates = decode_force_plates(group, channels, analog_rate, 1e-3, "synthetic")
    return _WalkDynamics(factor=factor, forces=forces, cops=cops, contact=contact, joints=joints, chosen=chosen,
                         channels=channels, plates=plates)


def _vicon_subject(subject: SyntheticSubject, seed: int) -> Subject:
    """The subject's measurements as Vicon holds them, in SI units (m, kg)."""
    measurements = subject.vicon_measurements()
    values = {k: (v / 1000.0 if k not in ("Bodymass",) else v) for k, v in measurements.items()}
    quantities = {k: ("mass" if k == "Bodymass" else "length") for k in values}
    return Subject(values, quantities, f"synthetic subject {seed}", f"Synth{seed:03d}")


def _static_trial(subject: SyntheticSubject, gait: _GaitModel, rng: np.random.Generator, sta_scale: float,
                  noise: float, rate: float, vicon_subject: Subject, seed: int) -> tuple[Trial, dict, np.ndarray]:
    """The static trial (2 s standing still with a little sway, medial markers on), its true poses and times (s)."""
    n_static = int(round(2.0 * rate))
    t_static = np.arange(n_static) / rate
    sway = np.stack([0.002 * np.sin(2 * np.pi * 0.3 * t_static), 0.002 * np.sin(2 * np.pi * 0.2 * t_static),
                     np.zeros(n_static)], -1)
    pose_static = _pose(subject, t_static, gait.curves, gait.stride_time, gait.speed, True, gait.phase0,
                        gait.coupling, sway=sway)
    s_labels, s_markers = _markers(subject, pose_static, rng, sta_scale, noise, True, gait.misplacement, gait.sta,
                                   {}, t_static)
    static = Trial(markers=s_markers, labels=tuple(s_labels), rate=rate, first_frame=1, subject=vicon_subject,
                   source=f"synthetic-{seed}-static")
    return static, pose_static, t_static


def _with_medial_markers(walk: Trial, subject: SyntheticSubject, gait: _GaitModel, kinematics: _WalkKinematics,
                         rng: np.random.Generator, sta_scale: float, noise: float) -> Trial:
    """``walk`` with the medial knee and ankle markers worn too (the tibia-fluctuation study needs them); drawn
    after everything else so that the other markers do not change."""
    m_labels, m_markers = _markers(subject, kinematics.pose, rng, sta_scale, noise, True, gait.misplacement,
                                   gait.sta, kinematics.strikes, kinematics.t, only=_MEDIAL)
    return replace(walk, markers=np.concatenate([walk.markers, m_markers], axis=1),
                   labels=walk.labels + tuple(m_labels))


def _walk_truth(subject: SyntheticSubject, kinematics: _WalkKinematics, dynamics: _WalkDynamics) -> dict:
    """The walk's truth at the marker rate: poses, angles, ground reactions, the plates' feet, joint reactions."""
    sample = slice(None, None, dynamics.factor)
    forces, cops, contact, chosen = dynamics.forces, dynamics.cops, dynamics.contact, dynamics.chosen
    truth = _truth(kinematics.pose, subject)
    truth.update({
        "time": kinematics.t, "grf_L": forces["L"][sample], "grf_R": forces["R"][sample],
        "cop_L": cops["L"][sample], "cop_R": cops["R"][sample], "contact_L": contact["L"][sample],
        "contact_R": contact["R"][sample], "plate_feet": np.array([side for side, _ in chosen]),
        "plate_strikes": np.array([s for _, s in chosen]),
    })
    for name, j in dynamics.joints.items():
        truth[f"{name}Force"] = j["force"][sample]
        truth[f"{name}Moment"] = j["moment"][sample]
    return truth


def _truth(pose: dict, subject: SyntheticSubject) -> dict:
    truth = {f"angle_{k}": v for k, v in true_angles(pose).items()}
    truth["R_pelvis"] = pose["R_pelvis"]
    truth["pelvis_origin"] = pose["pelvis_origin"]
    for side in SIDES:
        leg = pose[side]
        for key in ("R_femur", "R_tibia", "R_tibia_torsioned", "R_foot"):
            truth[f"{key}_{side}"] = leg[key]
        for key, name in (("hjc", "HJC"), ("kjc", "KJC"), ("ajc", "AJC")):
            truth[side + name] = leg[key]
        # the talocrural axis in the lab (pointing left, as Plug-in-Gait's Y); the knee axis is the femur's Y
        truth[f"ankle_axis_{side}"] = np.einsum("tij,j->ti", leg["R_tibia"], leg["ankle_axis"])
    return truth


def write_session(session: SyntheticSession, out_dir) -> dict:
    """Write ``static.c3d``, ``walk.c3d`` (Vicon layout: mm, 100 Hz, PROCESSING, force plates, events),
    ``subject.json`` (the measurements, usable as ``--subject``), ``truth.npz`` and ``truth.json``."""
    import json
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    measurements = session.subject.vicon_measurements()
    name = session.walk.subject.name if session.walk.subject else ""
    paths = {"static": write_trial(out / "static.c3d", session.static, processing=measurements, subject_name=name),
             "walk": write_trial(out / "walk.c3d", session.walk, processing=measurements, subject_name=name)}
    with atomic_output(out / "subject.json") as temporary:
        temporary.write_text(json.dumps({"name": name, "units": {"length": "mm", "angle": "deg"}, **measurements},
                                        indent=2) + "\n")
    paths["subject"] = out / "subject.json"
    arrays = {k: np.asarray(v) for k, v in session.truth.items()}
    arrays.update({f"static_{k}": np.asarray(v) for k, v in session.static_truth.items()})
    with atomic_output(out / "truth.npz") as temporary:
        np.savez_compressed(temporary, **arrays)
    paths["truth"] = out / "truth.npz"
    meta = {"settings": session.settings, "subject": session.subject.as_dict(),
            "units": "SI (m, rad, N, N·m, s); angles in Vicon conventions; joint forces/moments: proximal on distal "
                     "segment, lab frame, about the joint centre",
            "arrays": sorted(arrays)}
    with atomic_output(out / "truth.json") as temporary:
        temporary.write_text(json.dumps(meta, indent=2, default=float) + "\n")
    paths["truth_json"] = out / "truth.json"
    return paths
