"""The elastic foot in 3-D and eq. 25 in full (paper §3.2): the six pose values of the hind-foot frame K.

The element is :class:`~mobilebody.model.foot.ElasticFoot`'s, with each circle split into a medial and a lateral
one, half the segment's contact stiffness each: under the hind foot the two processes of the calcaneal
tuberosity (``hind_half_width`` either side of ``hind_circle_y``), under the fore foot the first and fifth
metatarsal heads (``fore_half_width`` either side of ``fore_circle_y``).  Each circle lies in the plane normal to
K's lateral axis and touches the floor at its lowest point.  With the circles at one lateral position the element
is the sagittal one: under a load in the foot's plane it rests in the planar equilibrium of
:func:`~mobilebody.model.foot.static_equilibrium` (a test checks this).

Pose (the paper's): r, the ankle centre (origin of K) in the stance frame S — x along the stance's mean heading,
y left, z up, on the floor — and p, the Bryant angles of K in S, ``R = R_x(p₁) R_y(p₂) R_z(p₃)`` (p₂ toe down
positive).  K is level in the static trial (the neutral null position): its axes there are the static foot's
heading frame.

The static equilibrium under the ankle wrench determines the ankle height r_z, p₁ (roll) and p₂ (pitch), with
the fore-foot angle φ; friction carries the horizontal force and the moment about the vertical for any ankle
position and heading, so r_x, r_y and p₃ are the measured ones (:func:`static_equilibrium`).  Eq. 25 then compares
all six, three of them equal by construction; :class:`SpatialIdentification` states each one's RMS.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..constants import STANDARD_GRAVITY as G
from ..kinematics.frames import component_cross, unit
from .foot import (
    BOUNDS,
    MEASURED_DESIGN,
    POSE_SD,
    STIFFNESS_START,
    ElasticFoot,
    StanceData,
    _flat_start,
    _measured_start,
    best_fit_of_starts,
    initial_foot,
    spread_starts,
    stance_data,
)
from .inverse_dynamics import FOOT_TO_MODEL
from .kinetostatics import LoopClosureError, NewtonLoopSolver
from .simulate import neutral_foot_rotation

__all__ = ["SpatialStance", "spatial_stance_data", "static_equilibrium", "circles", "contact_forces", "FootPrior",
           "SpatialIdentification", "identify_spatial", "identify_spatial_stance", "initial_spatial_foot",
           "SPATIAL_DESIGN", "bryant_xyz", "bryant_angles", "POSE_VALUES"]

#: the six pose values of eq. 25, in the order of :attr:`SpatialStance.pose`
POSE_VALUES = ("ankle_x", "ankle_y", "ankle_z", "roll", "pitch", "yaw")
#: the circles, their segment and their lateral side (+1 the side of +y in K)
CIRCLES = (("hind", +1), ("hind", -1), ("fore", +1), ("fore", -1))


def bryant_xyz(angles: np.ndarray) -> np.ndarray:
    """``R_x(a) R_y(b) R_z(c)`` (T, 3, 3) for angles (T, 3)."""
    ca, sa = np.cos(angles[:, 0]), np.sin(angles[:, 0])
    cb, sb = np.cos(angles[:, 1]), np.sin(angles[:, 1])
    cc, sc = np.cos(angles[:, 2]), np.sin(angles[:, 2])
    R = np.empty((len(angles), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = cb * cc, -cb * sc, sb
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = sa * sb * cc + ca * sc, -sa * sb * sc + ca * cc, -sa * cb
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = -ca * sb * cc + sa * sc, ca * sb * sc + sa * cc, ca * cb
    return R


def bryant_angles(R: np.ndarray) -> np.ndarray:
    """The angles (T, 3) of :func:`bryant_xyz` (|b| < 90°)."""
    return np.stack([np.arctan2(-R[:, 1, 2], R[:, 2, 2]), np.arcsin(np.clip(R[:, 0, 2], -1.0, 1.0)),
                     np.arctan2(-R[:, 0, 1], R[:, 0, 0])], axis=-1)


def _pitch(R: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """``R R_y(φ)``: the fore foot turned by φ (toe down positive) about K's lateral axis."""
    c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
    out = R.copy()
    out[:, :, 0] = c * R[:, :, 0] - s * R[:, :, 2]
    out[:, :, 2] = s * R[:, :, 0] + c * R[:, :, 2]
    return out


def circles(foot: ElasticFoot, ankle: np.ndarray, R: np.ndarray, phi: np.ndarray) -> dict:
    """Circle centres (4 × (T, 3), order :data:`CIRCLES`), the joint, the segment CoMs and the fore foot's
    rotation, in S, for ankle positions (T, 3), K's rotations (T, 3, 3) and fore-foot angles (T,)."""
    joint = ankle + R @ np.array([foot.joint_x, 0.0, foot.joint_z])
    R_fore = _pitch(R, phi)
    centres = []
    for segment, sign in CIRCLES:
        if segment == "hind":
            local = (foot.hind_circle_x, foot.hind_circle_y + sign * foot.hind_half_width, foot.hind_circle_z)
            centres.append(ankle + R @ np.array(local))
        else:
            local = (foot.fore_circle_x, foot.fore_circle_y + sign * foot.fore_half_width, foot.fore_circle_z)
            centres.append(joint + R_fore @ np.array(local))
    return {"centres": centres, "joint": joint, "R_fore": R_fore,
            "hind_com": ankle + R @ np.array([foot.hind_com[0], 0.0, foot.hind_com[1]]),
            "fore_com": joint + R_fore @ np.array([foot.fore_com[0], 0.0, foot.fore_com[1]])}


def contact_forces(foot: ElasticFoot, R: np.ndarray, centres: list) -> tuple[list, list]:
    """Normal forces (4 × (T,)) and contact points on the floor (4 × (T, 3)) of the circles: each touches at its
    lowest point, the circle's radius below its centre along the vertical's part normal to K's lateral axis."""
    n = R[:, :, 1]
    down = np.array([0.0, 0.0, 1.0]) - n[:, 2:3] * n
    drop = np.linalg.norm(down, axis=1)
    down /= drop[:, None]
    forces, points = [], []
    for (segment, _), centre in zip(CIRCLES, centres):
        radius = foot.hind_radius if segment == "hind" else foot.fore_radius
        depth = np.maximum(radius * drop - centre[:, 2], 0.0)
        forces.append(0.5 * foot.contact_stiffness * depth ** foot.contact_exponent)
        point = centre - radius * down
        point[:, 2] = 0.0
        points.append(point)
    return forces, points


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise ``a × b`` of (T, 3) arrays (or a (3,) ``b``) by :func:`~mobilebody.kinematics.frames.
    component_cross` (NumPy's ``cross`` spends most of this module's time in its per-call axis handling)."""
    return component_cross(a.T, np.asarray(b).T).T


def _residuals(foot: ElasticFoot, data: np.ndarray, unknowns: np.ndarray) -> np.ndarray:
    """Vertical force (N / 100), the moments about S's horizontal axes at the ankle and the fore foot's moment
    about its joint axis (N·m); ``data`` (T, 9): ankle x, y, yaw, force (3), moment (3) on the foot at the ankle;
    ``unknowns`` (T, 4): ankle height, roll, pitch, fore-foot angle."""
    ankle = np.column_stack([data[:, 0], data[:, 1], unknowns[:, 0]])
    R = bryant_xyz(np.column_stack([unknowns[:, 1], unknowns[:, 2], data[:, 2]]))
    force, moment, phi = data[:, 3:6], data[:, 6:9], unknowns[:, 3]
    geo = circles(foot, ankle, R, phi)
    normal, points = contact_forces(foot, R, geo["centres"])
    total = sum(normal)
    with np.errstate(invalid="ignore", divide="ignore"):
        shares = [np.where(total > 0, N / total, 0.25) for N in normal]
    w_hind, w_fore = foot.hind_mass * G, foot.fore_mass * G
    whole = moment.copy()
    fore = np.zeros(len(ankle))
    axis = R[:, :, 1]
    for (segment, _), N, share, point in zip(CIRCLES, normal, shares, points):
        f = np.column_stack([-force[:, 0] * share, -force[:, 1] * share, N])   # friction takes the horizontal load
        whole += _cross_rows(point - ankle, f)
        if segment == "fore":
            fore += np.einsum("ti,ti->t", _cross_rows(point - geo["joint"], f), axis)
    for com, w in ((geo["hind_com"], w_hind), (geo["fore_com"], w_fore)):
        whole += _cross_rows(com - ankle, np.array([0.0, 0.0, -w]))
    weight_arm = _cross_rows(geo["fore_com"] - geo["joint"], np.array([0.0, 0.0, -w_fore]))
    fore += np.einsum("ti,ti->t", weight_arm, axis)
    fore -= foot.joint_stiffness * phi * (1.0 + foot.joint_cubic * phi ** 2)
    vertical = force[:, 2] + total - w_hind - w_fore
    return np.column_stack([vertical / 100.0, whole[:, 0], whole[:, 1], fore])


def static_equilibrium(foot: ElasticFoot, ankle_xy: np.ndarray, yaw: np.ndarray, force: np.ndarray,
                       moment: np.ndarray, guess: np.ndarray, strict: bool = True, start: str = "flat") -> np.ndarray:
    """Ankle height, roll, pitch and fore-foot angle (T, 4) in static equilibrium under the ankle wrench
    (``force``, ``moment`` (T, 3) in S, on the foot at the ankle centre), with the ankle's horizontal position
    ``ankle_xy`` (T, 2) and the yaw (T,) held.  ``guess`` (T, 4); ``start`` as in
    :func:`mobilebody.model.foot.static_equilibrium`, applied in the foot's plane (the roll kept from the guess).
    Raises :class:`~mobilebody.model.kinetostatics.LoopClosureError` naming the instants without an equilibrium
    (the centre of pressure outside the circles' support), or with ``strict=False`` returns NaN there."""
    data = np.column_stack([ankle_xy, yaw, force, moment])
    guess = np.array(guess, dtype=float)
    if start in ("flat", "measured"):
        planar = np.column_stack([force[:, 0], force[:, 2]])
        begin = _flat_start if start == "flat" else _measured_start
        sagittal = begin(foot, planar, guess[:, [0, 2, 3]])
        guess = np.column_stack([sagittal[:, 0], guess[:, 1], sagittal[:, 1], sagittal[:, 2]])

    def g(q, x):
        return _residuals(foot, q, x)

    # 40 steps: an instant without equilibrium (the COP outside the circles' support) stops there
    solver = NewtonLoopSolver(g, tol=1e-9, max_iterations=40, step=1e-7,
                              max_step=np.array([0.002, 0.02, 0.02, 0.02]))
    return solver.solve(data, guess, strict=strict)


# --------------------------------------------------------------------------------------- measured stance data
@dataclass(frozen=True)
class SpatialStance:
    """One foot's stance on a force plate in 3-D, in the stance frame S (x along the mean heading, y left, z up,
    origin on the floor below the lab's origin)."""

    sagittal: StanceData             # the same instants in the foot's plane (:func:`mobilebody.model.foot.stance_data`)
    heading: np.ndarray              # (3,) S's x axis in the lab
    pose: np.ndarray                 # (m, 6) measured r (m) and p (rad), order POSE_VALUES
    force: np.ndarray                # (m, 3) N, the shank's load on the foot at the ankle, in S
    moment: np.ndarray               # (m, 3) N·m
    cop: np.ndarray                  # (m, 3) centre of pressure in K's neutral axes relative to the ankle, m
    ankle_axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))   # (3,) K's neutral axes, left

    @property
    def side(self) -> str:
        return self.sagittal.side

    @property
    def frames(self) -> np.ndarray:
        return self.sagittal.frames


def _heading_frame(heel: np.ndarray, toe: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) with x along the mean horizontal heel → toe direction, z up."""
    heading = np.nanmean(toe - heel, axis=0)
    heading[2] = 0.0
    x = unit(heading)
    z = np.array([0.0, 0.0, 1.0])
    return np.column_stack([x, np.cross(z, x), z])


def spatial_stance_data(trial, result, kinetics, static_trial, static_result, side: str, trim: float = 0.08,
                        threshold: float = 0.15) -> SpatialStance:
    """The stance of :func:`mobilebody.model.foot.stance_data` with the six pose values of K from the kinematic
    model's foot frame (``result.frames["<side> foot"]``) and ankle centre, and the ankle wrench in 3-D."""
    sagittal = stance_data(trial, result, kinetics, static_trial, static_result, side, trim, threshold)
    frames = sagittal.frames
    foot_key = f"{side} foot"
    # K in the foot frame: the static heel → toe heading frame (the simulation's neutral rotation), PiG foot axes
    K_in_foot = FOOT_TO_MODEL @ neutral_foot_rotation(static_trial, static_result, side)
    S = _heading_frame(trial.marker(side + "HEE")[frames], trial.marker(side + "TOE")[frames])
    K = np.einsum("ji,tjk,kl->til", S, result.frames[foot_key][frames], K_in_foot)
    ankle = result.joint_centres[side + "AJC"][frames] @ S
    pose = np.column_stack([ankle, bryant_angles(K)])
    if not np.isfinite(pose).all():
        bad = frames[~np.isfinite(pose).all(axis=1)]
        raise LoopClosureError(f"{trial.source}: the {side} foot frame or ankle centre is missing at frames "
                               f"{(bad[:5] + trial.first_frame).tolist()} of the stance")
    force = kinetics.forces[side + "Ankle"][frames] @ S
    moment = kinetics.moments[side + "Ankle"][frames] @ S
    cop = np.einsum("tji,tj->ti", K, kinetics.cop[side][frames] @ S - ankle)
    return SpatialStance(sagittal, S[:, 0], pose, force, moment, cop,
                         _static_ankle_axis(static_result, side, K_in_foot))


def _static_ankle_axis(static_result, side: str, K_in_foot: np.ndarray) -> np.ndarray:
    """The ankle axis in K's neutral axes (unit, pointing left), averaged over the static trial: the kinematic
    model's identified axis (``joint_axes["<side>AnkleAxis"]``, MobileBody's) or else the foot frame's lateral axis
    (Plug-in-Gait's: the tibia's ankle axis square to the foot's long axis)."""
    axis = (static_result.joint_axes or {}).get(side + "AnkleAxis")
    if axis is None:
        in_K = K_in_foot.T @ np.array([0.0, 1.0, 0.0])
    else:
        K = static_result.frames[f"{side} foot"] @ K_in_foot
        in_K = np.einsum("tji,tj->ti", K, axis)
        in_K = np.nanmean(in_K * np.sign(in_K[:, 1:2]), axis=0)
    return unit(in_K * np.sign(in_K[1]))


# ------------------------------------------------------------------------------------------- eq. 25 in full
#: eq. 25's design vector in 3-D: the sagittal one of :data:`mobilebody.model.foot.MEASURED_DESIGN` and the
#: circles' lateral placement
SPATIAL_DESIGN = MEASURED_DESIGN + ("fore_half_width", "fore_circle_y", "hind_half_width", "hind_circle_y")
SPATIAL_BOUNDS = {**BOUNDS, "hind_circle_z": (-0.12, 0.0), "fore_circle_z": (-0.10, 0.05),
                  "fore_circle_y": (-0.04, 0.04), "hind_circle_y": (-0.03, 0.03),
                  "hind_radius": (0.005, 0.05), "fore_radius": (0.004, 0.04)}
#: σ (m) of the circles' lowest points below the ankle in the static trial (the static's load presses the circles
#: in by about a millimetre, the ankle centre's height is the markers')
STANDING_SD = 0.003
#: a prior's σ that the stance shrinks by less than this share leaves the parameter at the prior (not identified)
IDENTIFIED_SHRINK = 0.7


def _hind_centre(f: ElasticFoot) -> np.ndarray:
    """The hind pair's centre in K's neutral axes (m)."""
    return np.array([f.hind_circle_x, f.hind_circle_y, f.hind_circle_z])


def _fore_centre(f: ElasticFoot, sign: int) -> np.ndarray:
    """The fore pair's left (``sign`` +1) or right (−1) circle's centre in K's neutral axes (φ = 0, m)."""
    return np.array([f.joint_x + f.fore_circle_x, f.fore_circle_y + sign * f.fore_half_width,
                     f.joint_z + f.fore_circle_z])


def _heading(v: np.ndarray, axis: np.ndarray) -> float:
    """The angle (rad) of ``v`` out of the plane normal to the ankle ``axis`` (K's neutral axes, pointing left),
    towards the left positive: the MRI's :func:`mobilebody.mri.foot.foot_prior` measures it the same way on the
    bones, in any ankle flexion of the scan."""
    return float(np.arcsin(v @ axis / np.linalg.norm(v)))


#: prior quantities of a foot and the ankle axis (K's neutral axes, m): the circle pairs' centres and the fore
#: pair's half width
PRIOR_QUANTITIES = {
    "hind_x": lambda f, a: f.hind_circle_x, "hind_y": lambda f, a: f.hind_circle_y,
    "hind_z": lambda f, a: f.hind_circle_z, "fore_x": lambda f, a: f.joint_x + f.fore_circle_x,
    "fore_y": lambda f, a: f.fore_circle_y, "fore_z": lambda f, a: f.joint_z + f.fore_circle_z,
    "fore_half_width": lambda f, a: f.fore_half_width,
    # frame-free: distances from the ankle centre to the hind pair's centre and to the fore pair's left or right
    # circle, and between them
    "hind_distance": lambda f, a: float(np.linalg.norm(_hind_centre(f))),
    "fore_left_distance": lambda f, a: float(np.linalg.norm(_fore_centre(f, +1))),
    "fore_right_distance": lambda f, a: float(np.linalg.norm(_fore_centre(f, -1))),
    "hind_fore_left_span": lambda f, a: float(np.linalg.norm(_fore_centre(f, +1) - _hind_centre(f))),
    "hind_fore_right_span": lambda f, a: float(np.linalg.norm(_fore_centre(f, -1) - _hind_centre(f))),
    # the heel circle → left / right fore circle line's angle out of the plane normal to the ankle axis (rad)
    "hind_fore_left_heading": lambda f, a: _heading(_fore_centre(f, +1) - _hind_centre(f), a),
    "hind_fore_right_heading": lambda f, a: _heading(_fore_centre(f, -1) - _hind_centre(f), a),
    # the hind pair's centre along the ankle axis from the ankle centre (m, left positive)
    "hind_across": lambda f, a: float(_hind_centre(f) @ a),
    "hind_radius": lambda f, a: f.hind_radius, "fore_radius": lambda f, a: f.fore_radius,
    # the circles' lowest points below the ankle in the neutral pose (m, negative)
    "hind_bottom": lambda f, a: f.hind_circle_z - f.hind_radius,
    "fore_bottom": lambda f, a: f.joint_z + f.fore_circle_z - f.fore_radius,
}


@dataclass(frozen=True)
class FootPrior:
    """Independent Gaussian knowledge of the foot's contact geometry (e.g. from MRI, :func:`mobilebody.mri.foot.
    foot_prior`): quantity of :data:`PRIOR_QUANTITIES` → (mean, σ) in K's neutral axes, the circles' radii (fixed
    in the element) and the ankle axis the headings are measured from (K's neutral axes, pointing left; K's y
    until :meth:`standing` gives the measured one)."""

    quantities: dict
    hind_radius: float
    fore_radius: float
    source: str = ""
    ankle_axis: tuple = (0.0, 1.0, 0.0)

    def value(self, quantity: str, foot: ElasticFoot) -> float:
        """``foot``'s value of ``quantity`` (:data:`PRIOR_QUANTITIES`)."""
        return PRIOR_QUANTITIES[quantity](foot, np.asarray(self.ankle_axis))

    def residuals(self, foot: ElasticFoot) -> np.ndarray:
        return np.array([(self.value(k, foot) - mean) / sd for k, (mean, sd) in self.quantities.items()])

    def standing(self, height: float, ankle_axis=None, sd: float = STANDING_SD) -> FootPrior:
        """This prior and the neutral pose's: in the static trial the foot stands flat on its circles, their
        lowest points ``height`` (the static ankle height, m) below the ankle centre; the ankle axis (K's neutral
        axes, e.g. :attr:`SpatialStance.ankle_axis`) where the kinematics give it."""
        axis = self.ankle_axis if ankle_axis is None else tuple(float(c) for c in unit(np.asarray(ankle_axis)))
        return replace(self, quantities={**self.quantities, "hind_bottom": (-height, sd), "fore_bottom": (-height, sd)},
                       ankle_axis=axis)


@dataclass(frozen=True)
class SpatialIdentification:
    """Eq. 25 in full on one stance: the identified foot, each design parameter's σ (prior and stance together),
    the simulated pose (m, 4: ankle height, roll, pitch, fore-foot angle) and the six pose values' RMS."""

    foot: ElasticFoot
    names: tuple
    std: np.ndarray
    prior_std: np.ndarray            # the prior's σ of each parameter (inf without a prior on it)
    pose: np.ndarray
    measured: np.ndarray             # (m, 6) r and p of the measured K, order POSE_VALUES
    simulated: np.ndarray            # (m, 6) the simulated K's
    pose_rms: dict                   # POSE_VALUES → RMS (m or rad); r_x, r_y and yaw are held (0 by construction)
    held: tuple                      # the pose values the equilibrium does not determine
    undetermined: tuple              # parameters the stance does not identify (with the reason)
    cost: float
    evaluations: int


def _pose_misfit(stance: SpatialStance, pose: np.ndarray) -> np.ndarray:
    """Eq. 25's residuals in the measurement's σ (:data:`POSE_SD`): ankle height, roll and pitch; an instant
    without equilibrium gets a large, flat residual."""
    measured = stance.pose
    r = np.concatenate([(pose[:, 0] - measured[:, 2]) / POSE_SD[0], (pose[:, 1] - measured[:, 3]) / POSE_SD[1],
                        (pose[:, 2] - measured[:, 4]) / POSE_SD[1]])
    return np.where(np.isfinite(r), r, 10.0)


class _Equilibria:
    """The stance's equilibria for candidate feet, each instant on the branch nearest the measurement (height,
    roll and pitch in the measurement's σ) of the starts from the measured pose and from the flat foot: a foot can
    rest in more than one pose under one load (e.g. rolled onto one circle).  The starts do not depend on the
    feet tried before, so eq. 25's cost is a function of the foot alone and a search cannot lose ground by
    revisiting it."""

    def __init__(self, stance: SpatialStance):
        self.stance = stance
        p = stance.pose
        self.guess = np.column_stack([p[:, 2], p[:, 3], p[:, 4], np.zeros(len(p))])

    def solve(self, foot: ElasticFoot, start: np.ndarray | None = None) -> np.ndarray:
        s, p = self.stance, self.stance.pose
        args = (foot, p[:, :2], p[:, 5], s.force, s.moment)
        if start is not None:                   # one start, followed from a nearby equilibrium
            return static_equilibrium(*args, start, strict=False, start="given")
        options = np.stack([static_equilibrium(*args, self.guess, strict=False, start="measured"),
                            static_equilibrium(*args, self.guess, strict=False)])
        distance = (np.abs(options[..., 0] - p[:, 2]) / POSE_SD[0]
                    + np.abs(options[..., 1:3] - p[:, 3:5]).sum(axis=-1) / POSE_SD[1])
        best = np.argmin(np.where(np.isfinite(distance), distance, np.inf), axis=0)
        return options[best, np.arange(len(best))]


def identify_spatial(stance: SpatialStance, foot: ElasticFoot, prior: FootPrior | None = None,
                     names=SPATIAL_DESIGN, bounds: dict | None = None) -> SpatialIdentification:
    """Minimise eq. 25 over all six pose values (the three the equilibrium determines weighted by the
    measurement's σ, :data:`POSE_SD`), with a ``prior`` on the contact geometry added as independent Gaussian
    terms (a maximum a posteriori fit), from ``foot``.  Where the element misses the stance by more than the
    measurement's σ, the stance's residuals are weighted by that misfit and the fit repeated, so that the model's
    own error does not outweigh the prior.  σ: the Gauss–Newton covariance at the optimum.  A parameter is reported
    undetermined where the prior's σ of a quantity it carries shrinks by less than :data:`IDENTIFIED_SHRINK`, or,
    without a prior, where its σ exceeds a quarter of its allowed range."""
    from scipy.optimize import least_squares

    if prior is not None:
        foot = replace(foot, hind_radius=prior.hind_radius, fore_radius=prior.fore_radius)
        # radii the prior gives with a σ are fitted with it: a scan's radius 2–3 mm off moves the circles'
        # centres as far when it is held
        names = tuple(names) + tuple(n for n in ("hind_radius", "fore_radius")
                                     if n in prior.quantities and n not in names)
    bounds = {**SPATIAL_BOUNDS, **(bounds or {})}
    lower, upper = (np.array([bounds[n][k] for n in names]) for k in (0, 1))
    x0 = np.clip(foot.design(names), lower, upper)
    scale = np.where(np.abs(x0) > 0.01, np.abs(x0), 0.01)
    equilibria, state = _Equilibria(stance), {"weight": 1.0}

    def residual(u, start=None):
        candidate = foot.with_design(u * scale, names)
        pose = equilibria.solve(candidate, start)
        if start is None:
            state["at"], state["pose"] = np.array(u, dtype=float), pose
        r = _pose_misfit(stance, pose) * state["weight"]
        return r if prior is None else np.concatenate([r, prior.residuals(candidate)])

    def jacobian(u):
        if "at" not in state or not np.array_equal(state["at"], u):
            residual(u)
        base = np.where(np.isfinite(state["pose"]), state["pose"], equilibria.guess)
        r0 = residual(u, base)
        J = np.empty((r0.size, len(u)))
        for k in range(len(u)):
            h = 1e-6 * max(1.0, abs(u[k]))
            shifted = u.copy()
            shifted[k] = u[k] + h if u[k] + h <= upper[k] / scale[k] else u[k] - h
            J[:, k] = (residual(shifted, base) - r0) / (shifted[k] - u[k])
        return J

    # at most 12 evaluations per parameter: a stance with instants outside the circles' support (no equilibrium,
    # a flat residual) keeps the search wandering (btk set A's left foot: 220 evaluations, 4 minutes, for 0.1 mm
    # and 0.2° of the RMS); the others stop after 3 per parameter
    fit = least_squares(residual, x0 / scale, jac=jacobian, bounds=(lower / scale, upper / scale), x_scale="jac",
                        max_nfev=12 * len(names))
    evaluations = fit.nfev
    data = fit.fun[:3 * len(stance.pose)]
    misfit = np.sqrt(float(data @ data) / max(data.size - len(names), 1))
    if prior is not None and misfit > 1.5:
        state["weight"] = 1.0 / misfit
        state.pop("at", None)
        fit = least_squares(residual, fit.x, jac=jacobian, bounds=(lower / scale, upper / scale), x_scale="jac",
                            max_nfev=12 * len(names))
        evaluations += fit.nfev
    state["weight"] = 1.0
    state.pop("at", None)
    u = np.clip(fit.x, lower / scale + 1e-4, upper / scale - 1e-4)
    best = foot.with_design(u * scale, names)
    r = residual(u)
    pose = state["pose"]
    J = jacobian(u) / scale
    return _spatial_result(stance, best, names, pose, r, J, prior, lower, upper, evaluations)


def _spatial_result(stance, foot, names, pose, r, J, prior, lower, upper, evaluations) -> SpatialIdentification:
    """σ, the simulated pose values and the parameters the stance leaves undetermined (:func:`identify_spatial`)."""
    m = len(stance.pose)
    data = r[:3 * m]
    # the element's misfit beyond the measurement's σ widens the stance's σ, not the prior's
    misfit = np.sqrt(max(1.0, float(data @ data) / max(data.size - len(names), 1)))
    J = np.vstack([J[:3 * m] / misfit, J[3 * m:]])
    U, singular, Vt = np.linalg.svd(J, full_matrices=False)
    determined = singular > 1e-9 * singular.max() if singular.max() > 0 else np.zeros_like(singular, bool)
    covariance = (Vt[determined].T / singular[determined] ** 2) @ Vt[determined]
    std = np.sqrt(np.diag(covariance))
    std[np.abs(Vt[~determined]).max(axis=0, initial=0.0) > 0.1] = np.inf
    prior_std = np.full(len(names), np.inf)
    undetermined = []
    if prior is not None:
        J_prior = J[3 * m:]
        for row, (quantity, (_, sd)) in zip(J_prior, prior.quantities.items()):
            carried = np.abs(row) * sd > 1e-6
            prior_std[carried] = np.minimum(prior_std[carried], sd / np.abs(row[carried]))
            gradient = row * sd                              # the quantity's derivative in the parameters
            posterior = float(np.sqrt(max(gradient @ covariance @ gradient, 0.0)))
            if posterior > IDENTIFIED_SHRINK * sd:
                undetermined.append(f"{quantity}: the stance leaves the prior's σ at {posterior / sd:.0%}")
    free = ~np.isfinite(prior_std) & (std > 0.25 * (upper - lower))
    undetermined += [f"{n}: σ {s:.3g} over a quarter of its range" for n, s in zip(np.array(names)[free], std[free])]
    measured = stance.pose
    simulated = np.column_stack([measured[:, 0], measured[:, 1], pose[:, 0], pose[:, 1], pose[:, 2], measured[:, 5]])
    finite = np.isfinite(simulated).all(axis=1)
    rms = np.sqrt(np.mean((simulated[finite] - measured[finite]) ** 2, axis=0)) if finite.any() \
        else np.full(6, np.nan)
    return SpatialIdentification(foot, tuple(names), std, prior_std, pose, measured, simulated,
                                 dict(zip(POSE_VALUES, rms)), ("ankle_x", "ankle_y", "yaw"), tuple(undetermined),
                                 float(0.5 * r @ r),
                                 int(evaluations))


def identify_spatial_stance(stance: SpatialStance, body_mass: float,
                            prior: FootPrior | None = None) -> SpatialIdentification:
    """Eq. 25 in full on one measured stance, from :func:`initial_spatial_foot`; a ``prior`` (the scan's, e.g.
    :func:`mobilebody.mri.foot.foot_prior`) with the static trial's neutral pose added (:meth:`FootPrior.standing`)."""
    if prior is not None:
        prior = prior.standing(stance.sagittal.neutral_height, stance.ankle_axis)
    return best_fit_of_starts(_starts(stance, initial_spatial_foot(stance, body_mass, prior), prior),
                              lambda foot: _start_cost(stance, foot, prior),
                              lambda foot: identify_spatial(stance, foot, prior))


def _start_cost(stance: SpatialStance, foot: ElasticFoot, prior: FootPrior | None) -> float:
    """Eq. 25's cost of ``foot`` as :func:`identify_spatial` starts it (the prior's terms added)."""
    r = _pose_misfit(stance, _Equilibria(stance).solve(foot))
    return float(r @ r) + (0.0 if prior is None else float(np.sum(prior.residuals(foot) ** 2)))


def _starts(stance: SpatialStance, foot: ElasticFoot, prior: FootPrior | None) -> list[ElasticFoot]:
    """``foot`` and its :func:`mobilebody.model.foot.spread_starts`; with a prior, each variant's circles placed
    by the prior's triangle (:func:`_prior_start`: the fore circle kept as the half width changes).  From the
    initial foot alone, phantom feet end at 2–4 times the truth's cost."""
    variants = spread_starts(foot)
    if prior is not None:
        variants = [_prior_start(v, stance.sagittal.neutral_height, prior) for v in variants]
    return [foot] + variants


def initial_spatial_foot(stance: SpatialStance, body_mass: float, prior: FootPrior | None = None) -> ElasticFoot:
    """:func:`mobilebody.model.foot.initial_foot` (the sagittal COP path) with each circle pair spanning the COP's
    lateral range, with 5 mm to spare, in the first and last fifth of the stance (where the hind and the fore
    foot carry the load alone): an instant whose COP lies outside the pairs has no equilibrium, and eq. 25's cost
    does not show the way back in.  With a ``prior`` of the triangle ankle centre – heel circle – first metatarsal
    circle (:func:`mobilebody.mri.foot.foot_prior`), that triangle placed on the neutral foot standing flat
    (:func:`_prior_start`)."""
    foot = initial_foot(stance.sagittal, body_mass)
    fifth = max(len(stance.cop) // 5, 1)
    pairs = {}
    for name, part, (lo, hi) in (("hind", stance.cop[:fifth, 1], SPATIAL_BOUNDS["hind_half_width"]),
                                 ("fore", stance.cop[-fifth:, 1], SPATIAL_BOUNDS["fore_half_width"])):
        centre = 0.5 * (part.min() + part.max())
        pairs[name + "_circle_y"] = float(np.clip(centre, *SPATIAL_BOUNDS[name + "_circle_y"]))
        pairs[name + "_half_width"] = float(np.clip(0.5 * np.ptp(part) + 0.005, lo, hi))
    foot = replace(foot, joint_stiffness=STIFFNESS_START, **pairs)
    return foot if prior is None else _prior_start(foot, stance.sagittal.neutral_height, prior)


def _prior_start(foot: ElasticFoot, height: float, prior: FootPrior) -> ElasticFoot:
    """``foot`` with the prior's radii and its triangle ankle – heel circle – first metatarsal circle placed on the
    foot standing flat with the ankle ``height`` (m) up: both circles touch the floor, the heel circle keeps its
    lateral position and lies behind the ankle, the metatarsal circle ahead of it on the prior's side."""
    q = {k: v[0] for k, v in prior.quantities.items()}
    sign = +1 if "fore_left_distance" in q else -1
    side = "left" if sign > 0 else "right"
    if not {"hind_distance", f"fore_{side}_distance", f"hind_fore_{side}_span"} <= set(q):
        return replace(foot, hind_radius=prior.hind_radius, fore_radius=prior.fore_radius)
    z_h, z_m = prior.hind_radius - height, prior.fore_radius - height
    a = np.asarray(prior.ankle_axis)
    y_h = foot.hind_circle_y
    for _ in range(3 if "hind_across" in q else 1):
        x_h = -np.sqrt(max(q["hind_distance"] ** 2 - y_h ** 2 - z_h ** 2, 1e-6))
        if "hind_across" in q:
            y_h = float(np.clip((q["hind_across"] - x_h * a[0] - z_h * a[2]) / a[1], *SPATIAL_BOUNDS["hind_circle_y"]))
    reach = np.sqrt(max(q[f"hind_fore_{side}_span"] ** 2 - (z_m - z_h) ** 2, 1e-6))      # in the floor's plane
    if f"hind_fore_{side}_heading" in q:
        # the span's component along the ankle axis a is |span| sin(heading): solved for its y part with the x
        # part (forward, a_x small) from the last pass
        along_axis = q[f"hind_fore_{side}_span"] * np.sin(q[f"hind_fore_{side}_heading"]) - (z_m - z_h) * a[2]
        forward = reach
        for _ in range(3):
            across = float(np.clip((along_axis - forward * a[0]) / a[1], -reach, reach))
            forward = np.sqrt(max(reach ** 2 - across ** 2, 0.0))
        x_m, y_m = x_h + forward, y_h + across
    else:
        # in the plane z = z_m: on the circle about the ankle's vertical and the one about the heel circle's, the
        # intersection on the prior's side
        A = max(q[f"fore_{side}_distance"] ** 2 - z_m ** 2, 1e-6)
        C = 0.5 * (A - reach ** 2 + x_h ** 2 + y_h ** 2)
        n = np.hypot(x_h, y_h)
        along, across = C / n, np.sqrt(max(A - (C / n) ** 2, 0.0))
        u = np.array([x_h, y_h]) / n
        options = [along * u + t * np.array([-u[1], u[0]]) for t in (across, -across)]
        x_m, y_m = max(options, key=lambda p: sign * p[1])
    return replace(foot, hind_radius=prior.hind_radius, fore_radius=prior.fore_radius, hind_circle_x=float(x_h),
                   hind_circle_y=float(y_h), hind_circle_z=float(z_h), fore_circle_x=float(x_m - foot.joint_x),
                   fore_circle_z=float(z_m - foot.joint_z),
                   fore_circle_y=float(y_m - sign * foot.fore_half_width))
