"""Forward dynamics of the 24-DOF lower body with two elastic feet on the floor (paper §3.1–3.2): the measured
walk re-simulated in Exudyn.

Model.  The 24-DOF ``ObjectKinematicTree`` of :class:`~mobilebody.model.lowerbody.LowerBody` (pelvis free joint,
hips, knees, ankles as three revolute joints each) plus, per foot, a fore-foot link on a revolute joint about the
lateral axis at Δr₃ with the identified joint stiffness (the element of :mod:`.foot`; the kinematic tree's joint
P control with zero offset is a linear torsional spring, so the cubic stiffening is not carried over), and two
pairs of circle-plane penalty contacts (``ObjectConnectorRollingDiscPenalty``: radius R₂ at Δr₂ on the hind foot,
R₁ at Δr₁ on the fore foot, each a medial and a lateral circle as the 3-D element of :mod:`.foot_spatial`,
regularised Coulomb friction).  The contact's normal law is linear: its stiffness is the secant of the identified
Hunt–Crossley law at half body weight.

Drive.  Every coordinate gets the inverse-dynamics generalised force of eq. 24 at that instant (feed-forward, from
the measured motion and ground reactions) plus a PD tracking controller towards the measured coordinates — the
kinematic tree's own joint P/D control towards the measured trajectory at the step's end (where generalised-α
balances the equations).  The control's offsets stay zero: its reference part P q_ref + D q̇_ref enters with the
feed-forward as one joint force vector, set every step (one Exudyn call rather than three).  The six pelvis
coordinates have no muscles: everything applied to them is a residual force (the "hand of god" of tracking
simulations, as OpenSim's residual actuators) — the inverse dynamics' own pelvis residual (where measured motion,
body model and plates disagree) as feed-forward plus the PD terms; the total and both parts are reported so that
their size can be judged.

Solver.  Generalised-α with modified Newton and Newton matrices of :func:`_newton_jacobian_function` (mass matrix,
joint gains and the touching circles' analytic terms, rather than Exudyn's numerical differentiation of every
circle through the tree's marker kinematics); the circles' normal forces are computed after the run from the
recorded states (:func:`_contact_loads`).

Residuals first.  Before the run the pelvis trajectory is adjusted within 5 mm and 2° so that the inverse
dynamics balances the plates where every load is measured (:mod:`.residuals`, as OpenSim's RRA): the feed-forward
then asks less of the residual actuators.

Safety.  The run stops with :class:`SimulationError` naming the time and the state when a coordinate leaves the
measured trajectory by more than ``divergence`` (pelvis 0.15 m, joints 45°), a contact penetrates more than
``penetration`` or the solver fails; it never hangs (a fixed step count).
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from ..constants import CONTACT_THRESHOLD
from ..constants import STANDARD_GRAVITY as G
from ..errors import MobileBodyError
from ..kinematics.frames import time_derivatives
from ..preprocess import lowpass
from ..preprocess.gait import cycles, gait_events, stance
from ..trial import missing_runs
from .foot import ElasticFoot, LoopClosureError, identify_stance, stance_data
from .inverse_dynamics import (
    FOOT_TO_MODEL,
    assign_plates,
    coordinate_dynamics,
    lower_body_from_kinematics,
    model_coordinates,
)
from .kinetostatics import Chain, FrameState, Revolute, RigidLink, cross
from .lowerbody import COORDINATES, LowerBody, leg_coordinates, tree_links
from .residuals import measured_loads, reduce_residuals

# exudyn is imported inside the functions that build or run a system, as in .lowerbody and .foot: importing this
# module does not load its C++ extension

__all__ = ["SimulationError", "SimulationResult", "simulate_walk", "TrackingGains", "neutral_foot_rotation",
           "identified_feet", "simulation_window"]



class SimulationError(MobileBodyError):
    """A forward simulation diverged, penetrated the floor or failed to converge (message: time and state)."""


@dataclass(frozen=True)
class TrackingGains:
    """PD gains per coordinate group (SI: N/m, N·s/m for the pelvis translations; N·m/rad, N·m·s/rad else),
    scaled by body mass / 75 kg.

    The joints' feedback only corrects what the inverse dynamics' feed-forward leaves: held tighter, a reference
    whose feet stand a few millimetres off the floor is pressed into it, and the contacts' loads follow those
    millimetres.  Halving the joints' gains (from 600/30, 600/30, 400/20) lowers both the vertical GRF error and
    the residual actuators on btk sets A and B and on synthetic subjects 3, 7, 11, 13, 31 and 32 (seed 21: the
    residual only; seed 22 ran into the floor before and now runs; seed 12 does either way, its identified right
    foot starting 42 mm deep), with the joints tracked to 1.0–2.7° RMS; on pyCGM's stair walk to 4.9° (2.4°)."""

    pelvis_translation: tuple = (2.0e4, 1.5e3)
    pelvis_rotation: tuple = (2.0e3, 1.5e2)
    hip: tuple = (3.0e2, 1.5e1)
    knee: tuple = (3.0e2, 1.5e1)
    ankle: tuple = (2.0e2, 1.0e1)
    fore_foot_damping: float = 2.0


@dataclass
class SimulationResult:
    time: np.ndarray                     # (T,) s
    q: np.ndarray                        # (T, 26) simulated coordinates (24 model + 2 fore-foot joints)
    q_reference: np.ndarray              # (T, 24) measured
    contact_normal: dict                 # side → (T, 2) normal forces of the hind and fore circle, N
    grf_measured: dict                   # side → (T, 3) measured ground reaction on the subject, N
    residual_force: np.ndarray           # (T, 6) pelvis feed-forward + PD (N, N·m): what the residual actuators
    #                                      supplied
    tracking_residual: np.ndarray        # (T, 6) the PD part of it
    wall_time: float                     # s
    real_time_factor: float              # simulated time / wall time
    metrics: dict = field(default_factory=dict)
    contact_shear: dict = field(default_factory=dict)    # side → (T, 2) simulated friction on the foot (lab x, y), N
    contact_cop: dict = field(default_factory=dict)      # side → (T, 2) simulated centre of pressure (x, y), m
    cop_measured: dict = field(default_factory=dict)     # side → (T, 2) measured centre of pressure, m (NaN off)


def _secant_stiffness(foot: ElasticFoot, load: float) -> float:
    """Linear stiffness with the same deflection as the Hunt–Crossley law ``k δ^e`` at ``load``."""
    if foot.contact_exponent == 1.0:
        return foot.contact_stiffness
    deflection = (load / foot.contact_stiffness) ** (1.0 / foot.contact_exponent)
    return load / deflection


def _foot_offsets(foot: ElasticFoot, K_to_link: np.ndarray) -> dict:
    """The element's offsets (given in K: x along the heading, y left, z up, in the neutral pose) in the foot
    link's frame (``K_to_link`` rotates K coordinates into it); the fore circles' are relative to the joint.
    ``hind_discs`` and ``fore_discs`` are the medial and lateral circles of each pair
    (:mod:`mobilebody.model.foot_spatial`: the calcaneal tuberosity's two processes, the first and fifth metatarsal
    heads), ``half_width`` either side of the pair's centre."""
    def to_link(x, y, z):
        return K_to_link @ np.array([x, y, z])

    def pair(x, y, half_width, z):
        return tuple(to_link(x, y + sign * half_width, z) for sign in (+1.0, -1.0))

    return {"joint": to_link(foot.joint_x, 0.0, foot.joint_z),
            "hind_discs": pair(foot.hind_circle_x, foot.hind_circle_y, foot.hind_half_width, foot.hind_circle_z),
            "fore_discs": pair(foot.fore_circle_x, foot.fore_circle_y, foot.fore_half_width, foot.fore_circle_z)}


def neutral_foot_rotation(static_trial, static_result, side: str) -> np.ndarray:
    """Rotation from the foot element's frame K in the neutral pose (x along the heel→toe heading, z up; the
    static trial) to the 24-DOF model's foot frame, averaged over the static trial."""
    heel, toe = static_trial.marker(side + "HEE"), static_trial.marker(side + "TOE")
    heading = toe - heel
    heading[:, 2] = 0.0
    heading /= np.linalg.norm(heading, axis=1)[:, None]
    up = np.broadcast_to([0.0, 0.0, 1.0], heading.shape)
    K = np.stack([heading, np.cross(up, heading), up], axis=-1)
    link = static_result.frames[f"{side} foot"] @ FOOT_TO_MODEL
    M = np.nanmean(np.swapaxes(link, 1, 2) @ K, axis=0)
    U, _, Vt = np.linalg.svd(M)
    return U @ Vt


#: a contact switched on reaches its stiffness over this time (s)
CONTACT_RAMP = 0.02
#: the measured stance widened by this much (s) at each end: the contacts are switched on a little before the
#: measured strike and off a little after the measured toe-off, as events lie a frame or two from the touch
STANCE_MARGIN = 0.03
#: in stance, a circle more than this speed (m/s) × the time step above the floor is switched off until it comes
#: nearer: a circle does not cover that distance in a step (at most 1.4 m/s on btk sets A and B), so it is back on,
#: with its state refreshed, before it can touch; the run is the same as with all circles on, a fifth faster
PARKING_SPEED = 5.0
#: Exudyn's solver timers reported with the setting ``show.computationTime`` (``python`` is the pre-step function)
EXUDYN_TIMERS = ("jacobianODE2", "ODE2RHS", "massMatrix", "factorization", "newtonIncrement", "postNewton", "python",
                 "total")


def measured_stance(trial, margin: float = STANCE_MARGIN) -> dict:
    """Per side, (T,) bool: the foot is in stance by the gait events, widened by ``margin`` s at each end."""
    return stance(gait_events(trial), trial.n_frames, int(round(margin * trial.rate)))


@dataclass(frozen=True)
class _Reference:
    """The measured motion that drives the run, per trial sample: coordinates ``q`` (T, 24; m, rad), their rates
    ``qd`` and the inverse-dynamics generalised forces ``Q`` of eq. 24 (N, N·m); ``t`` (T,) s from the window's
    first sample ``start``; the window ends at sample ``stop``."""

    q: np.ndarray
    qd: np.ndarray
    Q: np.ndarray
    t: np.ndarray
    start: int
    stop: int
    stance: dict = field(default_factory=dict)   # side → (T,) bool: the measured foot may touch the floor
    floors: np.ndarray | None = None             # (T, 2): the floor each foot (L, R) stands on (m), None: z = 0

    def in_stance(self, side: str, t: float) -> bool:
        """Whether the measured ``side`` foot is in stance (with :data:`STANCE_MARGIN`) at solver time ``t``."""
        if side not in self.stance:
            return True
        k = int(round(np.interp(t, self.t[self.start:self.stop + 1], np.arange(self.start, self.stop + 1))))
        return bool(self.stance[side][k])

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``q``, ``qd`` and ``Q`` interpolated linearly to solver time ``t`` (s)."""
        u = np.interp(t, self.t[self.start:self.stop + 1], np.arange(self.start, self.stop + 1))
        k = min(int(np.floor(u)), self.stop - 1)
        w = u - k
        return ((1 - w) * self.q[k] + w * self.q[k + 1], (1 - w) * self.qd[k] + w * self.qd[k + 1],
                (1 - w) * self.Q[k] + w * self.Q[k + 1])

    def on_grid(self, step: float, steps: int) -> _Drive:
        """The :class:`_Drive` at solver times ``k · step``, k = 0..``steps``: :meth:`at` and :meth:`in_stance`
        evaluated for all of them at once."""
        window = slice(self.start, self.stop + 1)
        u = np.interp(np.arange(steps + 1) * step, self.t[window], np.arange(self.start, self.stop + 1))
        k = np.minimum(np.floor(u).astype(int), self.stop - 1)
        w = (u - k)[:, None]
        nearest = np.round(u).astype(int)
        zeros = np.zeros((steps + 1, 2))
        rows = [np.hstack([(1 - w) * x[k] + w * x[k + 1], zeros]) for x in (self.q, self.qd, self.Q)]
        stance = np.column_stack([self.stance[s][nearest] if s in self.stance else np.ones(steps + 1, bool)
                                  for s in "LR"])
        floors = np.zeros((steps + 1, 2)) if self.floors is None else self.floors[nearest]
        return _Drive(step, *rows, stance, floors=floors)


@dataclass(frozen=True)
class _Drive:
    """The reference on the solver's step grid ``k · step``: the PD offsets ``q``, ``qd`` and the feed-forward ``Q``
    (steps + 1, 26; zero on the two fore-foot joints) and whether each measured foot (columns L, R) is in stance.
    The pre-step function reads rows instead of interpolating: a step's Python work is then a few Exudyn calls."""

    step: float
    q: np.ndarray
    qd: np.ndarray
    Q: np.ndarray
    stance: np.ndarray
    gains: tuple = ()                  # the tree's joint gains (P, D), each (26,), as :meth:`with_gains` set them
    forces: np.ndarray | None = None   # (steps + 1, 26): P q + D q̇ + Q, the joint force with zero PD offsets
    floors: np.ndarray | None = None   # (steps + 1, 2): the floor each foot (L, R) stands on (m)

    def with_gains(self, P: np.ndarray, D: np.ndarray) -> _Drive:
        """The drive with its joint force rows ``P q + D q̇ + Q`` for the tree's gains ``P``, ``D`` (26,)."""
        return replace(self, gains=(P, D), forces=P * self.q + D * self.qd + self.Q)

    def joint_force(self, t: float, applied: tuple) -> np.ndarray:
        """The joint force for the step from solver time ``t`` (after :meth:`with_gains`): the precomputed row of
        the step's end on the grid, else from ``applied``, the rows :meth:`rows` returned."""
        k = int(round(t / self.step))
        if k < len(self.q) and abs(t - k * self.step) <= 1e-9 * self.step:
            return self.forces[min(k + 1, len(self.q) - 1)]
        P, D = self.gains
        return P * applied[0] + D * applied[1] + applied[2]

    def floor_at(self, t: float, side: int) -> float:
        """The floor (m) foot ``side`` (0 L, 1 R) stands on at solver time ``t`` (the nearest step's)."""
        return float(self.floors[min(max(int(round(t / self.step)), 0), len(self.floors) - 1), side])

    def rows(self, t: float, reference: _Reference) -> tuple[tuple, tuple, np.ndarray]:
        """For the step from solver time ``t``: the ``(q, qd, Q)`` (26,) to apply, the reference at the step's end
        ``t + step`` where generalised-α balances the equations (the reference at ``t`` would lag the measured
        motion by a step, with tracking and GRF errors in proportion to the step); the ``(q, qd, Q)`` at ``t``,
        which acted at the end of the step before; and the stance (2,) at ``t``.  Off the grid (the solver has
        reduced its step after a failed Newton iteration) they are interpolated."""
        k = int(round(t / self.step))
        if k < len(self.q) and abs(t - k * self.step) <= 1e-9 * self.step:
            end = min(k + 1, len(self.q) - 1)
            return (self.q[end], self.qd[end], self.Q[end]), (self.q[k], self.qd[k], self.Q[k]), self.stance[k]
        applied, now = (tuple(np.concatenate([x, np.zeros(2)]) for x in reference.at(time))
                        for time in (t + self.step, t))
        return applied, now, np.array([reference.in_stance(s, t) for s in "LR"])


@dataclass(frozen=True)
class _Contact:
    """One circle-plane penalty contact: ``circle`` is ``"hind"`` or ``"fore"``; ``number`` its Exudyn object,
    ``marker`` the circle's centre on the tree and ``node`` its data node (slip velocity and gap of the last step),
    whose gap is entry ``gap_index`` of the system's data coordinates (known once assembled); ``stiffness`` N/m,
    ``damping`` N·s/m, ``radius`` m, ``floor`` the floor's height (m) at the run's start, ``friction`` the Coulomb
    coefficient and ``friction_zone`` (m/s) the slip speed up to which friction grows linearly; the circle's axis is
    its link's y axis."""

    side: str
    circle: str
    number: int
    stiffness: float
    radius: float
    damping: float = 0.0
    node: int = -1
    marker: int = -1
    floor: float = 0.0
    friction: float = 0.0
    friction_zone: float = 1.0
    gap_index: int = -1
    centre: tuple = ()          # the circle's centre in its link's frame (m; the fore foot's from its joint)
    floor_marker: int = -1      # the ground marker its floor is laid at (one per foot; moved from stance to stance)


@dataclass(frozen=True)
class _Model:
    """The Exudyn system before assembly: ``container`` keeps the ``SystemContainer`` (and so ``mbs``) alive;
    ``tree`` and ``tree_node`` are the kinematic tree's object and node; ``P``, ``D`` its joint gains (26,);
    ``body`` the 24-DOF body it is built from and ``fore_joints`` the fore-foot joints' offsets in the foot frames
    (left, right)."""

    container: object
    mbs: object
    tree: int
    tree_node: int
    P: np.ndarray
    D: np.ndarray
    contacts: tuple[_Contact, ...]
    body: LowerBody | None = None
    fore_joints: tuple = ()

    @cached_property
    def contacts_of(self) -> dict:
        """Side → that foot's contacts."""
        return {side: tuple(c for c in self.contacts if c.side == side) for side in "LR"}


@dataclass(frozen=True)
class _Failure:
    """Why the pre-step function stopped the run: at solver time ``t`` (s) in state ``q``."""

    reason: str
    t: float
    q: np.ndarray


@dataclass
class _Recording:
    """What the pre-step function records each step: solver time (s), the 26 coordinates and their rates, the
    drive's rows ``(q, qd, Q)`` it applied and each contact's stiffness fraction where its law acts (-1 elsewhere;
    in the order of the model's contacts).  ``contact``: each foot's normal forces of the hind and fore circles (N,
    keyed by side and circle), from :func:`_contact_loads` after the run."""

    t: list = field(default_factory=list)
    q: list = field(default_factory=list)
    qd: list = field(default_factory=list)
    drive: list = field(default_factory=list)
    ramps: list = field(default_factory=list)
    contact: dict = field(default_factory=dict)
    switched_on: dict = field(default_factory=dict)   # side → solver time its circles were switched on, None if off
    ramped: dict = field(default_factory=dict)        # side → the fraction of their stiffness they have now
    parked: dict = field(default_factory=dict)        # contact object switched off far above the floor → solver
    #                                                   time it may have come down to the clearance
    floor_now: dict = field(default_factory=dict)     # side → the floor its circles stand on now (m)
    floors: list = field(default_factory=list)        # per step, (L, R) floors (m)
    failure: _Failure | None = None
    python_time: float = 0.0                          # wall time (s) spent in the pre-step function
    jacobian_time: float = 0.0                        # wall time (s) spent in the Newton Jacobian function

    def pelvis_forces(self, P: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pelvis's PD force and its feed-forward (T, 6; N, N·m) at the recorded steps."""
        q, qd = np.asarray(self.q)[:, :6], np.asarray(self.qd)[:, :6]
        q_r, qd_r, Q_r = (np.asarray([row[i][:6] for row in self.drive]) for i in range(3))
        return P[:6] * (q_r - q) + D[:6] * (qd_r - qd), Q_r


@dataclass(frozen=True)
class _Run:
    """The solver's run: wall time (s), simulated duration (s), the requested step count and Newton statistics."""

    wall_time: float
    duration: float
    steps: int
    statistics: dict


def _measured_reference(trial, result, body_mass: float, plates, start: int, stop: int,
                        reduce: bool = True, feet_first: bool = False) -> tuple[LowerBody, _Reference, object, float]:
    """The 24-DOF body and the :class:`_Reference` over the trial (the generalised forces of eq. 24), with the
    pelvis trajectory and trunk centre of mass adjusted first by :func:`.residuals.reduce_residuals` over the
    window's frames whose loads are all measured (``reduce``; the reduction is returned, None if not run, and its
    wall time in s); raises when the window is outside the trial or lacks data."""
    if not 0 <= start < stop <= trial.n_frames - 2:
        raise MobileBodyError(f"{trial.source}: simulation window {start}..{stop} outside the trial's "
                              f"{trial.n_frames} samples (the last two have no inverse dynamics)")
    body = lower_body_from_kinematics(trial, result, body_mass)
    ground, cops, _ = assign_plates(trial, plates)
    q_ref = model_coordinates(result)
    reduction, reduction_time = None, 0.0
    if reduce:
        window = np.zeros(trial.n_frames, bool)
        window[start:stop + 1] = True
        known = measured_loads(trial, ground)
        frames = known["L"] & known["R"] & window & np.isfinite(q_ref).all(axis=1)
        if frames.sum() >= 10:
            started = _time.perf_counter()
            reduction = reduce_residuals(body, q_ref, trial.rate, ground, cops, frames)
            reduction_time = _time.perf_counter() - started
            body, q_ref = reduction.body, reduction.q
    if feet_first:
        q_ref = q_ref + _low_passed(feet_at_measured_poses(body, q_ref, result) - q_ref, trial.rate,
                                    FEET_FIRST_CUTOFF)
    dynamics = coordinate_dynamics(body, q_ref, trial.rate, ground, cops)
    Q_ref = dynamics.residuals
    qd_ref = time_derivatives(q_ref, 1.0 / trial.rate)[0]
    window = slice(start, stop + 1)
    if not (np.isfinite(q_ref[window]).all() and np.isfinite(Q_ref[window]).all()):
        bad = start + int(np.flatnonzero(~(np.isfinite(q_ref[window]).all(axis=1)
                                           & np.isfinite(Q_ref[window]).all(axis=1)))[0])
        raise MobileBodyError(f"{trial.source}: no kinematics or inverse dynamics at frame "
                              f"{trial.frames[bad]}: choose a window with complete data")
    return (body, _Reference(q_ref, qd_ref, Q_ref, trial.time - trial.time[start], start, stop,
                             measured_stance(trial)), reduction, reduction_time)


#: how freely each leg coordinate (hip, knee, ankle: flexion, ab/adduction, rotation) moves to put a foot in place
FEET_FIRST_FREEDOM = np.array([1.0, 0.3, 0.3, 1.0, 0.1, 0.1, 1.0, 0.3, 0.3])
#: Levenberg–Marquardt damping of the foot's pose steps (m², rad²) and the largest step of a coordinate (rad)
FEET_FIRST_DAMPING = 1e-4
#: the same for the pelvis's position (x, y, z; m² per rad²): it rises and falls with the legs' length; moved
#: along the floor, it would shift both feet's errors onto the trunk's acceleration
FEET_FIRST_PELVIS_FREEDOM = np.array([0.003, 0.003, 0.3])
FEET_FIRST_STEP = np.radians(5.0)


#: the feet's placement changes the coordinates below this frequency (Hz; Winter's cut-off for gait kinematics):
#: the measured ankle centres carry the markers' noise, which the chain's angles average out, and its second
#: derivative would enter the inverse dynamics
FEET_FIRST_CUTOFF = 6.0


def _low_passed(x: np.ndarray, rate: float, cutoff: float) -> np.ndarray:
    """``x`` (T, n) through :func:`~mobilebody.preprocess.lowpass` (zero lag, ``cutoff`` Hz), each stretch of finite
    rows on its own; stretches too short to filter keep their values."""
    out = x.copy()
    finite = np.isfinite(x).all(axis=1)
    for a, length in missing_runs(finite):   # loop over the finite stretches (one in a complete trial)
        if length > 12:
            out[a:a + length] = lowpass(x[a:a + length], rate, cutoff)
    return out


def feet_at_measured_poses(body: LowerBody, q: np.ndarray, result, iterations: int = 8) -> np.ndarray:
    """``q`` (T, 24) with the legs' joint coordinates and the pelvis's position changed, least in a weighted norm
    (:data:`FEET_FIRST_FREEDOM`), so that each chain's foot frame stands where the markers put the foot: its origin
    at the measured ankle centre, its orientation the measured foot's (``result``'s ``AJC`` and foot frame); the
    pelvis's orientation is kept.

    The model's segments have one length each, while the measured joint centres' distances vary by 1–3 cm over a
    walk (soft tissue on the thigh and shank), so the chain from the pelvis down puts the feet up to a centimetre or
    two off the measured ones — and the pelvis adjustment of the residual reduction (a couple of degrees) moves
    them further.  A foot off its measured place stands off the floor or in it, and the simulation's contacts then
    carry the wrong load.  The feet come first, as in the paper's chains from the feet upward: the joint angles and
    the pelvis's position take up the difference (Levenberg–Marquardt on both feet's pose errors with the chains'
    own Jacobians, all frames at once)."""
    q = q.copy()
    T = len(q)
    zeros = np.zeros((T, 9))
    still = np.zeros((T, 6))
    targets = [(result.joint_centres[side + "AJC"], result.frames[f"{side} foot"] @ FOOT_TO_MODEL) for side in "LR"]
    usable = np.isfinite(q).all(axis=1)
    for r, R in targets:
        usable &= np.isfinite(r).all(axis=1) & np.isfinite(R).all(axis=(1, 2))
    columns = np.r_[0:3, 6:24]
    freedom = np.concatenate([FEET_FIRST_PELVIS_FREEDOM, FEET_FIRST_FREEDOM, FEET_FIRST_FREEDOM])
    for _ in range(iterations):
        pelvis = body.pelvis_chain().motion(FrameState.at_rest(T), q[:, :6], still, still)[-1]
        J = np.zeros((T, 12, 21))
        error = np.empty((T, 12))
        for i, (target_r, target_R) in enumerate(targets):
            rows, leg = slice(6 * i, 6 * i + 3), body.leg_chain(i)
            J[:, rows, :3] = np.eye(3)            # the pelvis's translation carries the foot along
            for j in range(9):
                rate = zeros.copy()
                rate[:, j] = 1.0
                foot = leg.motion(pelvis, q[:, leg_coordinates(i)], rate, zeros)[-1]
                J[:, 6 * i:6 * i + 3, 3 + 9 * i + j], J[:, 6 * i + 3:6 * i + 6, 3 + 9 * i + j] = foot.v, foot.w
            turn = target_R @ np.swapaxes(foot.R, 1, 2)          # the small rotation still to go, lab components
            error[:, 6 * i:6 * i + 3] = target_r - foot.r
            error[:, 6 * i + 3:6 * i + 6] = 0.5 * np.stack([turn[:, 2, 1] - turn[:, 1, 2],
                                                            turn[:, 0, 2] - turn[:, 2, 0],
                                                            turn[:, 1, 0] - turn[:, 0, 1]], axis=-1)
        error[~usable] = 0.0
        J[~usable] = 0.0
        JW = J * freedom
        normal = JW @ np.swapaxes(J, 1, 2) + FEET_FIRST_DAMPING * np.eye(12)
        step = np.einsum("tji,tj->ti", JW, np.linalg.solve(normal, error[:, :, None])[:, :, 0])
        q[:, columns] += np.clip(step, -FEET_FIRST_STEP, FEET_FIRST_STEP)
    return q


def _links_with_fore_feet(body: LowerBody, feet: dict[str, ElasticFoot], offsets: dict) -> tuple[list, list[int]]:
    """The model's tree links plus, per foot, a fore-foot link on a revolute joint about the lateral axis at the
    element's joint offset; and the link indices of the two (hind) feet."""
    import exudyn as exu
    from exudyn.utilities import RigidBodyInertia

    _, foot_links = tree_links(body)
    fore = []
    for i, side in enumerate("LR"):
        fore_mass = max(feet[side].fore_mass, 0.05)
        fore.append((exu.JointType.RevoluteY, foot_links[i], RigidBodyInertia(
            mass=fore_mass, inertiaTensor=np.eye(3) * fore_mass * 0.03 ** 2, com=[0.03, 0, 0],
            inertiaTensorAtCOM=True), offsets[side]["joint"]))
    return tree_links(body, fore)


def _gain_vectors(gains: TrackingGains, feet: dict[str, ElasticFoot], scale: float,
                  n: int) -> tuple[np.ndarray, np.ndarray]:
    """Joint P and D gains (n,) of the kinematic tree: the tracking gains scaled by ``scale`` (body mass / 75 kg)
    on the 24 model coordinates, the identified joint stiffness and ``fore_foot_damping`` on the two fore feet."""
    P = np.zeros(n)
    D = np.zeros(n)
    groups = [(slice(0, 3), gains.pelvis_translation), (slice(3, 6), gains.pelvis_rotation)]
    for i in range(2):
        base = leg_coordinates(i).start
        groups += [(slice(base, base + 3), gains.hip), (slice(base + 3, base + 6), gains.knee),
                   (slice(base + 6, base + 9), gains.ankle)]
    for cols, (kp, kd) in groups:
        P[cols], D[cols] = kp * scale, kd * scale
    for i, side in enumerate("LR"):
        P[24 + i] = feet[side].joint_stiffness
        D[24 + i] = gains.fore_foot_damping
    return P, D


def _contact_stiffness(setting: float | str, foot: ElasticFoot, body_mass: float) -> float:
    """The contact's linear stiffness (N/m) for ``simulate_walk``'s ``contact_stiffness`` setting."""
    if setting == "heel pad":
        return body_mass * G / 0.004
    if setting == "identified":
        return _secant_stiffness(foot, 0.5 * body_mass * G)
    return float(setting)


def plate_floors(trial, plates) -> np.ndarray:
    """(T, 2): the floor (m) each foot (L, R) stands on, per trial sample: in each of its stances, the surface of
    the plate under it (the height its centre of pressure lies at, :func:`.inverse_dynamics.assign_plates`), the
    lab's z = 0 in a stance on no plate; between stances, the coming stance's (its contacts are switched on a little
    before the strike).  On a level walkway all are 0; on stairs with plates in the steps (pyCGM's sample walk
    descends four steps of 0.19–0.2 m) each stance its step."""
    _, cops, _ = assign_plates(trial, plates)
    standing = stance(gait_events(trial), trial.n_frames)
    out = np.zeros((trial.n_frames, 2))
    for i, side in enumerate("LR"):
        previous_end = 0
        for a, length in missing_runs(standing[side]):     # loop over the foot's stances (a few per trial)
            b = a + length
            height = cops[side][a:b, 2]
            height = height[np.isfinite(height)]
            out[previous_end:b, i] = float(np.median(height)) if height.size else 0.0
            previous_end = b
        if previous_end and previous_end < trial.n_frames:
            out[previous_end:, i] = out[previous_end - 1, i]
    return out


def floor_heights(body: LowerBody, q: np.ndarray, offsets: dict, feet: dict[str, ElasticFoot], ground: dict,
                  body_mass: float) -> dict:
    """Per side, the floor height (m) the foot's circles stand on in the measured motion: the median, over the
    frames the foot carries half the body weight, of its lower circle's lowest point (fore-foot joint at rest).
    The identified element places its circles from the centre of pressure and the ankle's height, and can put
    them a centimetre into the lab's floor or above it: the simulated floor is laid where they stand, so that
    a measured heel strike does not strike a centimetre deep."""
    T = q.shape[0]
    rest = np.zeros_like(q)
    pelvis = body.pelvis_chain().motion(FrameState.at_rest(T), q[:, :6], rest[:, :6], rest[:, :6])[-1]
    out = {}
    for i, side in enumerate("LR"):
        cols = leg_coordinates(i)
        foot = body.leg_chain(i).motion(pelvis, q[:, cols], rest[:, cols], rest[:, cols])[-1]
        hind = [foot.r[:, 2] + (foot.R @ disc)[:, 2] - feet[side].hind_radius for disc in offsets[side]["hind_discs"]]
        fore = [foot.r[:, 2] + (foot.R @ (offsets[side]["joint"] + disc))[:, 2] - feet[side].fore_radius
                for disc in offsets[side]["fore_discs"]]
        lowest = np.min(np.stack(hind + fore), axis=0)
        loaded = (ground["force"][side][:, 2] > 0.5 * body_mass * G) & np.isfinite(lowest)
        out[side] = float(np.median(lowest[loaded])) if loaded.any() else 0.0
    return out


def _add_contacts(mbs, tree: int, feet: dict[str, ElasticFoot], offsets: dict, foot_links: list[int],
                  body_mass: float, stiffness_setting: float | str, friction: float,
                  friction_zone: float, floors: dict | None = None) -> tuple[_Contact, ...]:
    """Per foot, the hind circles (radius R₂ at Δr₂ on the foot link) and the fore circles (R₁ at Δr₁ on the
    fore-foot link), a medial and a lateral one each with half the stiffness and damping, as penalty contacts
    with the floor (``floors``: side → its height at the start, m; z = 0 if not given), with regularised Coulomb
    friction: a pair rests on the floor as one circle under loads in the foot's plane and resists the foot's roll,
    which a single disc leaves to the joints."""
    from exudyn.itemInterface import (
        MarkerBodyRigid,
        MarkerKinematicTreeRigid,
        NodeGenericData,
        ObjectConnectorRollingDiscPenalty,
        ObjectGround,
    )

    fore_links = [24, 25]               # the fore feet are the links appended after the model's 24
    ground = mbs.AddObject(ObjectGround())
    contacts = []
    for i, side in enumerate("LR"):
        foot = feet[side]
        floor = (floors or {}).get(side, 0.0)
        m_ground = mbs.AddMarker(MarkerBodyRigid(bodyNumber=ground, localPosition=[0, 0, floor]))
        pair_stiffness = _contact_stiffness(stiffness_setting, foot, body_mass)
        stiffness, damping = 0.5 * pair_stiffness, 0.5 * 0.05 * np.sqrt(pair_stiffness * body_mass)
        for name, link, radius in (("hind", foot_links[i], foot.hind_radius),
                                   ("fore", fore_links[i], foot.fore_radius)):
            for centre in offsets[side][name + "_discs"]:
                marker = mbs.AddMarker(MarkerKinematicTreeRigid(objectNumber=tree, linkNumber=link,
                                                                localPosition=list(centre)))
                node = mbs.AddNode(NodeGenericData(initialCoordinates=[0, 0, 0], numberOfDataCoordinates=3))
                contact = mbs.AddObject(ObjectConnectorRollingDiscPenalty(
                    markerNumbers=[m_ground, marker], nodeNumber=node, discRadius=radius, discAxis=[0, 1, 0],
                    planeNormal=[0, 0, 1], contactStiffness=stiffness, contactDamping=damping,
                    dryFriction=[friction, friction], dryFrictionProportionalZone=friction_zone,
                    useLinearProportionalZone=True))
                contacts.append(_Contact(side, name, contact, stiffness, radius, damping, node, marker, floor,
                                         friction, friction_zone, centre=tuple(centre), floor_marker=m_ground))
    return tuple(contacts)


def _build_model(body: LowerBody, feet: dict[str, ElasticFoot], rotation: dict, gains: TrackingGains, body_mass: float,
                 reference: _Reference, contact_stiffness: float | str, friction: float,
                 friction_zone: float, floors: dict | None = None) -> _Model:
    """The Exudyn system: the kinematic tree with fore feet, starting from the measured state at the window's
    start (fore-foot joints at rest), its joint P/D control as the tracking controller, and the eight contacts."""
    import exudyn as exu

    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    offsets = {side: _foot_offsets(feet[side], rotation.get(side, np.eye(3))) for side in "LR"}
    links, foot_links = _links_with_fore_feet(body, feet, offsets)
    n = len(links)
    P, D = _gain_vectors(gains, feet, body_mass / 75.0, n)
    q0 = np.concatenate([reference.q[reference.start], np.zeros(2)])
    qd0 = np.concatenate([reference.qd[reference.start], np.zeros(2)])
    tree = mbs.CreateKinematicTree(listOfTreeLinks=links, referenceCoordinates=np.zeros(n),
                                   initialCoordinates=q0, initialCoordinates_t=qd0, gravity=[0, 0, -G],
                                   baseGraphicsDataList=[])
    # zero offsets: the reference enters as the joint force P q0 + D q̇0 (no force at the measured start state)
    for name, value in (("jointPositionOffsetVector", np.zeros(n)), ("jointVelocityOffsetVector", np.zeros(n)),
                        ("jointForceVector", P * q0 + D * qd0), ("jointPControlVector", P), ("jointDControlVector", D)):
        mbs.SetObjectParameter(tree, name, value)
    tree_node = mbs.GetObjectParameter(tree, "nodeNumber")
    contacts = _add_contacts(mbs, tree, feet, offsets, foot_links, body_mass, contact_stiffness, friction,
                             friction_zone, floors)
    return _Model(SC, mbs, tree, tree_node, P, D, contacts, body, tuple(offsets[side]["joint"] for side in "LR"))


def _assembled(model: _Model) -> _Model:
    """Assemble the system; the model with each contact's ``gap_index`` (its gap in the data coordinates)."""
    model.mbs.Assemble()
    if model.mbs.systemData.ODE2Size() != len(model.P):     # the pre-step reads the tree's state as the system's
        raise MobileBodyError("the simulation model has second-order coordinates beside the kinematic tree's")
    contacts = tuple(replace(c, gap_index=int(model.mbs.systemData.GetNodeLTGData(c.node)[2])) for c in model.contacts)
    return replace(model, contacts=contacts)


def _contact_jacobian(mbs_, contact: _Contact, data: np.ndarray, floor: float, stiffness_factor: float,
                      damping_factor: float) -> np.ndarray:
    """One touching circle's part of the Newton matrix (26, 26), with the solver's factors of the stiffness
    (d RHS/dq) and damping (d RHS/dq̇) terms: its force ``f_n (n - μ σ)`` at the circle's lowest point, ``f_n`` the
    normal law on gap and gap rate, differentiated through that point's Jacobian (translation and rotation of the
    foot link).  The friction regime is the last step's (``data``, the system's data coordinates: its slip
    velocity in the circle's frame, as Exudyn decides it): within the linear zone ``σ`` is the slip velocity over
    the zone, beyond it the last step's slip direction, whatever the slip is now.  Left out: the terms of the
    point's and the friction frame's motion along the rolling, a few per cent of the normal stiffness (a step that
    does not converge gets Exudyn's own numerical Jacobian, see :func:`_newton_jacobian_function`).  The floor's
    normal n is z: the tangential plane is x, y."""
    import exudyn as exu

    marker = exu.MarkerIndex(contact.marker)
    kinematics = mbs_.ComputeItem(marker, exu.ComputeItemType.Kinematics)
    # 3-vectors in Python floats: numpy's call overhead exceeds the arithmetic here
    R = kinematics["rotationMatrix"].tolist()
    ax, ay, az = R[0][1], R[1][1], R[2][1]               # the circles' axis is the link's y axis
    dx, dy, dz = az * ax, az * ay, az * az - 1.0          # towards the floor in the circle's plane
    scale = contact.radius / (dx * dx + dy * dy + dz * dz) ** 0.5
    lx, ly, lz = dx * scale, dy * scale, dz * scale       # centre → lowest point
    wl = kinematics["angularVelocityLocal"].tolist()
    wx, wy, wz = (R[i][0] * wl[0] + R[i][1] * wl[1] + R[i][2] * wl[2] for i in range(3))
    v = kinematics["velocity"].tolist()
    vx, vy, vz = v[0] + wy * lz - wz * ly, v[1] + wz * lx - wx * lz, v[2] + wx * ly - wy * lx
    rot = mbs_.ComputeItem(marker, exu.ComputeItemType.RotationJacobian)
    J = mbs_.ComputeItem(marker, exu.ComputeItemType.PositionJacobian)
    J[0] += rot[1] * lz - rot[2] * ly                    # the lowest point's velocity: v + ω × r
    J[1] += rot[2] * lx - rot[0] * lz
    J[2] += rot[0] * ly - rot[1] * lx
    k = mbs_.GetObjectParameter(contact.number, "contactStiffness")
    d = mbs_.GetObjectParameter(contact.number, "contactDamping")
    gap = float(kinematics["position"][2]) + lz - floor
    normal = -k * gap - d * vz                           # Exudyn's law, unclipped
    mu, zone = contact.friction, contact.friction_zone
    # the last step's slip in the circle's frame: along n × e and along e, e the unit vector along axis × n
    lateral, forward = data[contact.gap_index - 2], data[contact.gap_index - 1]
    slip = (lateral * lateral + forward * forward) ** 0.5
    if slip < zone:
        sx, sy = vx / zone, vy / zone
        tangent = np.array([[1.0, 0.0], [0.0, 1.0]]) * (-damping_factor * mu * normal / zone)   # d σ/d v = 1/zone
    else:
        scale = 1.0 / (slip * (ax * ax + ay * ay) ** 0.5)
        sx, sy = (lateral * ax + forward * ay) * scale, (lateral * ay - forward * ax) * scale
        tangent = None
    out = np.outer(J.T @ np.array([-mu * sx, -mu * sy, 1.0]), -(stiffness_factor * k + damping_factor * d) * J[2])
    if tangent is not None:
        out += J[:2].T @ tangent @ J[:2]
    return out


def _newton_jacobian_function(model: _Model, recording: _Recording):
    """Exudyn's ``ComputeNewtonJacobian`` user function ``(solver, mbs, settings)``: Newton's matrix
    ``(1 - α_m)/(1 - α_f) M - β h² dRHS/dq - γ h dRHS/dq̇`` (Exudyn's scaling by β h²) from the mass matrix, the
    tree's joint P and D gains and the touching circles' terms of :func:`_contact_jacobian`.  Exudyn's own Jacobian
    differentiates each active circle numerically by all 26 coordinates and rates, each time through the tree's
    marker kinematics, which took most of the solver's time; the tree's gravity and velocity terms it adds are a
    few per cent of the mass matrix's at 2 ms steps and change Newton's contraction by 1–3 %.  A second Jacobian
    within one step (modified Newton did not converge with the first) is Exudyn's own, so that such a step
    converges as with Exudyn's Jacobian alone and is not cut (which would move the run off its step grid); a
    circle the last step left above the floor has no force whatever the state, so it is switched off meanwhile.
    The mass matrix is the solver's own, which its residual has just computed at this state."""
    last = [None]
    mass_factor = None

    def jacobian(solver_, mbs_, settings):
        nonlocal mass_factor
        started = _time.perf_counter()
        h = solver_.it.currentStepSize
        stiffness_factor, damping_factor = -solver_.newmarkBeta * h * h, -solver_.newmarkGamma * h
        if mass_factor is None:
            mass_factor = (1.0 - solver_.alphaM) / (1.0 - solver_.alphaF)
        t = mbs_.systemData.GetTime()
        numerical = last[0] == t
        last[0] = t
        data = mbs_.systemData.GetDataCoordinates()
        active = [c for c in model.contacts if mbs_.GetObjectParameter(c.number, "activeConnector")]
        if numerical:
            idle = [c for c in active if data[c.gap_index] >= 0.0]
            for contact in idle:
                mbs_.SetObjectParameter(contact.number, "activeConnector", False)
            solver_.ComputeJacobianODE2RHS(mbs_, stiffness_factor, damping_factor, 1.0)
            for contact in idle:
                mbs_.SetObjectParameter(contact.number, "activeConnector", True)
            J = np.array(solver_.GetSystemJacobian())
        else:
            J = np.diag(-stiffness_factor * model.P - damping_factor * model.D)
            for contact in active:
                if data[contact.gap_index] < 0.0:
                    J += _contact_jacobian(mbs_, contact, data, recording.floor_now.get(contact.side, contact.floor),
                                           stiffness_factor, damping_factor)
        J += mass_factor * np.asarray(solver_.GetSystemMassMatrix())
        solver_.SetSystemJacobian(J)
        recording.jacobian_time += _time.perf_counter() - started

    return jacobian


def _switch_contacts(mbs_, t: float, contacts: tuple[_Contact, ...], on: bool, recording: _Recording,
                     penetration: float, step: float, q: np.ndarray, data: np.ndarray, ramps: list,
                     floor: float = 0.0) -> bool:
    """One pre-step of one foot's circles: switch them on or off with the measured stance, ramp their stiffness,
    park the ones far above the floor; append to ``ramps`` each circle's stiffness fraction where its contact law
    acts (-1 where it does not: its normal force is then zero; :func:`_contact_loads` computes the others after
    the run); False (with ``recording.failure`` set) when a circle penetrates the floor.  ``data``: the system's
    data coordinates (the circles' gaps of the last step); ``floor``: the height (m) of the floor the coming stance
    stands on, laid when the circles are switched on (a stair's steps differ)."""
    import exudyn as exu

    side = contacts[0].side
    clearance = PARKING_SPEED * step
    # a foot touches the floor only in its measured stance: in swing its circles are switched off, and on again
    # with their stiffness ramped up over CONTACT_RAMP, so that a circle already below the floor at the switch
    # does not kick the body
    since = recording.switched_on.get(side, 0.0)
    if (since is not None) != on:
        for contact in contacts:
            mbs_.SetObjectParameter(contact.number, "activeConnector", on)
            recording.parked.pop(contact.number, None)
        if on and floor != recording.floor_now.get(side, contacts[0].floor):
            mbs_.SetMarkerParameter(contacts[0].floor_marker, "localPosition", [0.0, 0.0, floor])
        if on:
            recording.floor_now[side] = floor
        since = t if on else None
        recording.switched_on[side] = since
    if not on:          # a switched-off circle carries nothing
        ramps.extend([-1.0] * len(contacts))
    else:
        ramp = min(1.0, (t - since) / CONTACT_RAMP) if since > 0.0 else 1.0
        ramping = ramp < 1.0 or recording.ramped.get(side, 0.0) < 1.0
        recording.ramped[side] = ramp
        for contact in contacts:
            if ramping:
                mbs_.SetObjectParameter(contact.number, "contactStiffness", contact.stiffness * ramp)
                mbs_.SetObjectParameter(contact.number, "contactDamping", contact.damping * np.sqrt(ramp))
            if contact.number in recording.parked:
                # looked at only when it can have come down to the clearance; it wakes there, more than a step's
                # travel above the floor: it then has a step (as active) to refresh its gap and slip velocity
                # before it can touch, and meanwhile its kept gap (> 0) means no force
                if t >= recording.parked[contact.number]:
                    height = (mbs_.GetObjectOutput(contact.number, exu.OutputVariableType.Position)[2]
                              - recording.floor_now.get(side, contact.floor))
                    if height < clearance:
                        mbs_.SetObjectParameter(contact.number, "activeConnector", True)
                        del recording.parked[contact.number]
                    else:
                        recording.parked[contact.number] = t + (height - clearance) / PARKING_SPEED
                ramps.append(-1.0)
                continue
            # the contact law acts only where the last step left the circle below the floor (the gap in its data
            # node, which is the gap now unless the circles were switched on just now): elsewhere the normal force
            # is zero
            gap = data[contact.gap_index]
            ramps.append(ramp if gap < 0.0 else -1.0)
            if gap >= 0.0:
                # an active circle costs the solver a marker evaluation of the tree in every residual even without
                # force: one that the last step left far above the floor is parked (switched off) until it comes near;
                # the gap is the last step's unless the circles were switched on just now
                if gap > clearance and since != t:
                    mbs_.SetObjectParameter(contact.number, "activeConnector", False)
                    recording.parked[contact.number] = t + (gap - clearance) / PARKING_SPEED
                continue
            if -gap > penetration and since != t:
                recording.failure = _Failure(f"the {side} {contact.circle}-foot circle penetrates the floor by "
                                             f"{-1000 * gap:.0f} mm", t, q)
                return False
    return True


def _track_step(mbs_, t: float, model: _Model, drive: _Drive, reference: _Reference, recording: _Recording,
                limits: np.ndarray, penetration: float) -> bool:
    """One pre-step at solver time ``t``: set the joint force (the PD law's reference part and the feed-forward of
    eq. 24) for the measured state at the step's end (:meth:`_Drive.rows`), record the state, and return False
    (with ``recording.failure`` set) when a contact penetrates or a coordinate leaves the measured trajectory by more
    than ``limits`` (24,)."""
    applied, (q_r, qd_r, Q_r), stance = drive.rows(t, reference)
    # the PD law P (q_ref - q) + D (q̇_ref - q̇) with zero offsets: its reference part joins the feed-forward
    mbs_.SetObjectParameter(model.tree, "jointForceVector", drive.joint_force(t, applied))
    # the tree's node holds all the system's second-order coordinates (reference zero): the system's vectors are its
    q = mbs_.systemData.GetODE2Coordinates()
    recording.t.append(t)
    recording.q.append(q)
    recording.qd.append(mbs_.systemData.GetODE2Coordinates_t())
    recording.drive.append((q_r, qd_r, Q_r))
    data = mbs_.systemData.GetDataCoordinates()
    ramps = []
    for i, side in enumerate("LR"):
        if not _switch_contacts(mbs_, t, model.contacts_of[side], bool(stance[i]), recording, penetration,
                                drive.step, q, data, ramps, drive.floor_at(t, i)):
            return False
    recording.ramps.append(ramps)
    recording.floors.append(tuple(recording.floor_now.get(side, model.contacts_of[side][0].floor) for side in "LR"))
    error = q[:24] - q_r[:24]
    if not (np.abs(error) <= limits).all() or not np.isfinite(q[24] + q[25]):      # NaN fails the comparison
        worst = np.abs(error) / limits
        j = int(np.nanargmax(worst)) if np.isfinite(worst).any() else 0
        recording.failure = _Failure(f"{COORDINATES[j]} left the measured trajectory by "
                                     f"{abs(error[j]) * (1.0 if j < 3 else np.degrees(1.0)):.3g} "
                                     f"{'m' if j < 3 else 'deg'}", t, q)
        return False
    return True


def _pre_step_function(model: _Model, drive: _Drive, reference: _Reference, recording: _Recording,
                       divergence: tuple, penetration: float, progress=None, duration: float = 0.0):
    """The Exudyn pre-step user function ``(mbs, t) -> bool`` running :func:`_track_step`; it calls
    ``progress(t, duration)`` every 2 % of the simulated span."""
    n = len(model.P)
    limits = np.concatenate([np.full(3, divergence[0]), np.full(21, divergence[1])])
    due = [0.0]

    def pre_step(mbs_, t):
        if progress is not None and t >= due[0]:
            progress(t, duration)
            due[0] = t + 0.02 * duration
        started = _time.perf_counter()
        try:
            return _track_step(mbs_, t, model, drive, reference, recording, limits, penetration)
        except Exception as error:       # an exception inside a user function would surface as a bare solver error
            recording.failure = _Failure(f"{type(error).__name__}: {error}", t, np.full(n, np.nan))
            return False
        finally:
            recording.python_time += _time.perf_counter() - started

    return pre_step


def _simulation_settings(duration: float, steps: int, tolerance: float, modified_newton: bool,
                         solver_options: dict | None):
    """Exudyn's generalised-α settings for ``steps`` fixed steps over ``duration`` s, then ``solver_options``
    (dotted setting path → value) on top."""
    import exudyn as exu

    ss = exu.SimulationSettings()
    ss.solution.file.write = False
    ss.timeIntegration.verboseMode = 0
    ss.timeIntegration.endTime = duration
    ss.timeIntegration.startTime = 0.0
    ss.timeIntegration.numberOfSteps = steps
    ss.timeIntegration.newton.useModifiedNewton = modified_newton
    # Newton's relative tolerance 1e-2 (the residual's reduction within a step): on btk sets A and B (identified
    # feet) the vertical GRF, the residual force and the joint angles differ from a 0.25 ms, 1e-4 reference as much as
    # with 1e-3, with a quarter fewer Newton iterations and Jacobians; 3e-2 raises set A's GRF difference by a fifth
    ss.timeIntegration.newton.relativeTolerance = tolerance
    ss.timeIntegration.newton.maxIterations = 25
    ss.timeIntegration.stepInformation = 0
    ss.timeIntegration.generalizedAlpha.spectralRadius = 0.8
    # contact switching is taken up in the next step rather than iterated within it (5 → 1 iteration): with
    # tolerance 1e-4 this is 2.4× faster and changes the GRF comparison by < 0.01 BW (against 1e-5 and 5 iterations)
    ss.timeIntegration.discontinuous.maxIterations = 1
    for path, value in (solver_options or {}).items():     # e.g. {"timeIntegration.adaptiveStep": False}
        *parents, leaf = path.split(".")
        target = ss
        for name in parents:
            target = getattr(target, name)
        if not hasattr(target, leaf):
            raise MobileBodyError(f"unknown Exudyn simulation setting {path!r}")
        setattr(target, leaf, value)
    return ss


def _solve(trial, start: int, model: _Model, ss, steps: int, recording: _Recording) -> _Run:
    """Run the assembled system with generalised-α and the Newton Jacobian of :func:`_newton_jacobian_function`;
    raise :class:`SimulationError` with trial time, frame and state when the solver fails, the pre-step function
    stopped the run or the window's end is not reached."""
    import exudyn as exu

    mbs = model.mbs
    t_offset = float(trial.time[start])     # solver time runs from the window's start; messages give trial time
    solver = exu.MainSolverImplicitSecondOrder()
    solver.SetUserFunctionComputeNewtonJacobian(mbs, _newton_jacobian_function(model, recording))
    mbs.sys["dynamicSolver"] = solver
    wall, cpu = _time.perf_counter(), _time.thread_time()
    try:
        ok = solver.SolveSystem(mbs, ss)
        if not ok and recording.failure is None:
            raise exu.SolverError(solver.GetErrorString() or "the solver did not converge")
    except Exception as error:   # exudyn raises its own solver error types; report time and state
        at = recording.t[-1] if recording.t else 0.0
        raise SimulationError(f"{trial.source}: forward simulation failed at t = {at + t_offset:.3f} s "
                              f"(frame {trial.frames[start] + int(round(at * trial.rate))}): "
                              f"{str(error).splitlines()[0] if str(error) else type(error).__name__}") from None
    wall, cpu = _time.perf_counter() - wall, _time.thread_time() - cpu
    # the wall time splits into the pre-step and Jacobian functions (Python, with the Exudyn calls they make) and the
    # rest, Exudyn's solver; with the setting show.computationTime Exudyn's own timers split the latter
    # the solver runs in this thread: its CPU time is about the wall time it would take on an idle machine
    solver_statistics = {"solver_wall_s": wall, "solver_cpu_s": cpu, "prestep_python_s": recording.python_time,
                         "jacobian_python_s": recording.jacobian_time}
    try:
        solver_statistics.update(newton_steps=int(solver.it.newtonStepsCount),
                                 jacobians=int(solver.it.newtonJacobiCount))
        if ss.show.computationTime:
            solver_statistics["exudyn_timers_s"] = {name: float(getattr(solver.timer, name)) for name in EXUDYN_TIMERS}
    except (KeyError, AttributeError, TypeError):
        pass
    failure = recording.failure
    if failure is not None:
        frame = trial.frames[start] + int(round(failure.t * trial.rate))
        q = failure.q
        raise SimulationError(f"{trial.source}: forward simulation stopped at t = {failure.t + t_offset:.3f} s (frame "
                              f"{frame}): {failure.reason}; pelvis at ({q[0]:.3f}, {q[1]:.3f}, {q[2]:.3f}) m")
    if ok is False:
        raise SimulationError(f"{trial.source}: forward simulation did not reach the end of the window")
    return _Run(wall, float(ss.timeIntegration.endTime), steps, solver_statistics)


def _contact_loads(model: _Model, recording: _Recording) -> dict:
    """Each foot's normal forces (T,) of its hind and fore circles (N; keyed by side and circle) at the recorded
    instants, from the recorded coordinates and rates by the body's kinematics, all instants at once: the penalty
    law ``-k g - d ġ`` of ``ObjectConnectorRollingDiscPenalty`` (Exudyn's own output to 1e-12 N) at each circle's
    lowest point, with the stiffness fraction the run had there (``k`` by it, ``d`` by its root), where the law
    acts.  Also per foot (keyed by side and ``"shear"`` / ``"cop"``): the friction on it (T, 2; lab x, y, N), the
    connector's regularised Coulomb law at the contact points' slip, and its centre of pressure (T, 2; m, NaN
    where it carries less than :data:`~mobilebody.constants.CONTACT_THRESHOLD`).  Asked of Exudyn in the
    pre-step, the force cost a marker evaluation of the tree per touching circle."""
    q, qd = np.asarray(recording.q), np.asarray(recording.qd)
    ramps = np.asarray(recording.ramps, dtype=float).reshape(len(q), len(model.contacts))
    floors = np.asarray(recording.floors, dtype=float).reshape(len(q), 2)
    T = len(q)
    rest = np.zeros((T, 9))
    pelvis = model.body.pelvis_chain().motion(FrameState.at_rest(T), q[:, :6], qd[:, :6], rest[:, :6])[-1]
    loads = {(c.side, c.circle): np.zeros(T) for c in model.contacts}
    shear = {side: np.zeros((T, 2)) for side in "LR"}
    moment = {side: np.zeros((T, 2)) for side in "LR"}       # Σ f_n (x, y) of the contact points, for the COP
    for i, side in enumerate("LR"):
        cols = leg_coordinates(i)
        hind = model.body.leg_chain(i).motion(pelvis, q[:, cols], qd[:, cols], rest)[-1]
        fore = Chain((RigidLink(np.asarray(model.fore_joints[i], dtype=float)), Revolute(np.array([0.0, 1.0, 0.0])))
                     ).motion(hind, q[:, 24 + i:25 + i], qd[:, 24 + i:25 + i], rest[:, :1])[-1]
        for j, contact in enumerate(model.contacts):
            if contact.side != side:
                continue
            link = hind if contact.circle == "hind" else fore
            arm = np.einsum("tij,j->ti", link.R, np.asarray(contact.centre, dtype=float))
            axis = link.R[:, :, 1]
            down = axis[:, 2:3] * axis
            down[:, 2] -= 1.0
            lowest = contact.radius * down / np.linalg.norm(down, axis=1)[:, None]
            gap = link.r[:, 2] + arm[:, 2] + lowest[:, 2] - floors[:, i]
            rate = (link.v + cross(link.w, arm + lowest))[:, 2]
            acts = ramps[:, j] >= 0.0
            ramp = np.where(acts, ramps[:, j], 0.0)
            normal = np.where(acts, -(contact.stiffness * ramp) * gap - (contact.damping * np.sqrt(ramp)) * rate, 0.0)
            loads[(side, contact.circle)] += normal
            # regularised Coulomb friction against the contact point's slip in the floor's plane (the connector's
            # linear proportional zone): -μ f_n v_t / max(|v_t|, zone)
            slip = (link.v + cross(link.w, arm + lowest))[:, :2]
            speed = np.maximum(np.linalg.norm(slip, axis=1), contact.friction_zone)
            shear[side] -= (contact.friction * normal / speed)[:, None] * slip
            moment[side] += normal[:, None] * (link.r + arm + lowest)[:, :2]
    for side in "LR":
        loads[(side, "shear")] = shear[side]
        total = loads[(side, "hind")] + loads[(side, "fore")]
        with np.errstate(invalid="ignore", divide="ignore"):
            loads[(side, "cop")] = np.where((total > CONTACT_THRESHOLD)[:, None], moment[side] / total[:, None], np.nan)
    return loads


def _collect_result(trial, plates, reference: _Reference, recording: _Recording, run: _Run, model: _Model,
                    body_mass: float, settle: float) -> SimulationResult:
    """The :class:`SimulationResult` at the recorded instants (trial time), with the measured coordinates and
    ground reactions interpolated to them and the metrics of the GRF comparison and the residuals."""
    t_samples = reference.t
    t_rec = np.asarray(recording.t)
    q_rec = np.asarray(recording.q)
    # the measured ground reactions at the recorded instants
    ground, cops, _ = assign_plates(trial, plates)
    grf = {s: np.stack([np.interp(t_rec, t_samples, ground["force"][s][:, k]) for k in range(3)], axis=-1)
           for s in "LR"}
    nearest = np.clip(np.round(np.interp(t_rec, t_samples, np.arange(len(t_samples)))).astype(int), 0,
                      trial.n_frames - 1)
    recording.contact = _contact_loads(model, recording)
    normals = {s: np.column_stack([recording.contact[(s, "hind")], recording.contact[(s, "fore")]]) for s in "LR"}
    q_measured = np.stack([np.interp(t_rec, t_samples, reference.q[:, k]) for k in range(24)], axis=-1)
    tracking, feed_forward = recording.pelvis_forces(model.P, model.D)
    result = SimulationResult(t_rec + float(trial.time[reference.start]), q_rec, q_measured, normals, grf,
                              tracking + feed_forward, tracking, run.wall_time,
                              run.duration / run.wall_time,
                              contact_shear={s: recording.contact[(s, "shear")] for s in "LR"},
                              contact_cop={s: recording.contact[(s, "cop")] for s in "LR"},
                              cop_measured={s: cops[s][nearest, :2] for s in "LR"})
    result.metrics = _metrics(result, body_mass, _known_grf(trial, plates, t_rec, t_samples, settle))
    result.metrics.update(run.statistics, steps=run.steps)
    # the check: no simulated load while the measured foot swings (the events themselves, no margin)
    sample = np.clip(np.round(np.interp(t_rec, t_samples, np.arange(len(t_samples)))).astype(int), 0,
                     trial.n_frames - 1)
    swing = {s: ~v[sample] for s, v in measured_stance(trial, margin=0.0).items()}
    for s in "LR":
        loaded = normals[s].sum(axis=1) > CONTACT_THRESHOLD
        result.metrics[s]["swing_contact_fraction"] = float((loaded & swing[s]).sum() / max(swing[s].sum(), 1))
    return result


def simulate_walk(trial, result, body_mass: float, feet: dict[str, ElasticFoot], *, start: int, stop: int,
                  plates=None, step: float = 2e-3, gains: TrackingGains = TrackingGains(), friction: float = 0.8,
                  foot_rotation: dict | None = None, divergence: tuple = (0.15, np.radians(45.0)),
                  penetration: float = 0.04, contact_stiffness: float | str = "heel pad", friction_zone: float = 0.2,
                  tolerance: float = 1e-2, modified_newton: bool = True, settle: float = 0.05,
                  solver_options: dict | None = None, reduce: bool = True, floor: str = "plates",
                  feet_first: bool = False, progress=None) -> SimulationResult:
    """Forward simulation of ``trial`` samples ``start``..``stop`` (indices) from the measured state there.

    ``result``: the kinematics (:func:`~mobilebody.kinematics.plug_in_gait`) giving the 24 coordinates;
    ``feet``: side → identified :class:`ElasticFoot`; ``foot_rotation``: side → rotation from the element's frame
    K to the model's foot frame (:func:`neutral_foot_rotation`; default: identity).
    ``contact_stiffness`` (N/m, linear): ``"heel pad"`` (default) — body weight over 4 mm, the compression of the
    heel's soft tissue; ``"identified"`` — the secant of the identified Hunt–Crossley law at half body weight
    (about 5e5 N/m: stiffer, so a millimetre of kinematic mismatch is 500 N; about as fast to simulate); or a number.
    The first ``settle`` seconds (the start from the measured state) and the samples where a foot stands off
    the force plates are left out of the GRF comparison.  ``reduce``: adjust the pelvis trajectory and the trunk's
    centre of mass to the plates first (:func:`.residuals.reduce_residuals`; reported in ``metrics``).
    ``floor``: ``"plates"`` (default) lays each foot's floor, stance by stance, at the surface of the plate it
    stands on (:func:`plate_floors`: the lab's z = 0 on a level walkway and off the plates, each step's height on a
    staircase with plates set in its steps — pyCGM's sample walk: residual actuators 1.06 -> 0.28 BW where every
    load is measured, pelvis 20.8 -> 4.1 mm, since on z = 0 its feet never touch); ``"lab"`` keeps the lab's z = 0;
    ``"stance"`` lays each foot's floor where its circles
    stand in the measured loaded stance (:func:`floor_heights`): on btk set A the right foot's vertical GRF then
    falls from 0.42 to 0.18 BW RMS and the left's from 0.29 to 0.27, but the residual actuators supply more
    (0.33 -> 0.47 BW), and on set B the right foot's rises (0.23 -> 0.27 BW), so it is not the default.
    ``friction_zone`` (m/s): the slip speed up to which the circles' friction grows linearly.  Narrower, the
    friction of a foot at rest chatters from step to step (0.05: ±1 BW on btk set A's right foot through its
    stance, an anterior-posterior shear error of 0.34 BW where zero shear scores 0.09); at 0.2 set A's shear errs
    by 0.04 and 0.03 BW on its feet (zero shear: 0.08 and 0.09; metrics ``ap_shear_rms_bw``), set B's by 0.04 and
    0.04 (0.07, 0.08), while the GRF, residual and tracking figures move by less than 0.02 BW, 0.2 mm and 0.05 deg.
    Set B's right foot, which strikes at the run's start, still chatters for its first 40 ms (the start from the
    measured state, which ``settle`` leaves out of the comparisons).  On walks the zone was not chosen on
    (synthetic 7, 21, 31, 32, pyCGM's stairs) the shear error falls 1.1–7× to 0.06–0.15 BW, still above zero
    shear's 0.02–0.06.
    ``feet_first``: after the reduction, move the legs' joints and the pelvis's height so that the chain's feet
    stand at the measured foot poses (:func:`feet_at_measured_poses`, below 6 Hz).  The chain from the pelvis down
    puts them 5–8 mm off on btk set A (up to 21 mm, more after the reduction).  With the default gains: set A GRF
    L/R 0.21/0.13 -> 0.20/0.10 BW, residual 0.33 -> 0.35 BW (0.24 both where every load is measured), pelvis
    3.9 -> 2.0 mm; set B 0.15/0.18 -> 0.12/0.09 BW, residual 0.23 -> 0.19 BW, pelvis 3.4 -> 1.6 mm.  It is not the
    default: on synthetic subjects 3, 7, 11, 13, 21, 31 and 32 the GRF improves on three and worsens on three, and
    the residual rises on six (the inverse dynamics' own by 0.06–0.15 BW: the measured ankle centres carry the
    markers' noise and soft-tissue shifts into it).
    ``progress``: called as ``progress(t, duration)`` (simulated seconds) every 2 % of the span while it runs.
    Exudyn's fast module (``sys.exudynFast = True`` before exudyn is first imported, as ``bench/bench_simulate.py``
    does) solves in about two thirds of the standard module's instructions.
    """
    import exudyn as exu

    exu.config.printToConsole = False
    if plates is None:
        plates = trial.force_plates_at_marker_rate()
    if plates is None:
        raise MobileBodyError(f"{trial.source}: no force plates: the simulation is driven by inverse dynamics")
    clock = [_time.perf_counter()]
    body, reference, reduction, reduction_time = _measured_reference(trial, result, body_mass, plates, start, stop,
                                                                     reduce, feet_first)
    clock.append(_time.perf_counter())
    if floor not in ("plates", "lab", "stance"):
        raise ValueError(f"floor must be 'plates', 'lab' or 'stance', not {floor!r}")
    floors = np.zeros((trial.n_frames, 2))
    if floor == "plates":
        floors = plate_floors(trial, plates)
    if floor == "stance":
        offsets = {side: _foot_offsets(feet[side], (foot_rotation or {}).get(side, np.eye(3))) for side in "LR"}
        heights = floor_heights(body, reference.q, offsets, feet, assign_plates(trial, plates)[0], body_mass)
        floors[:] = [heights["L"], heights["R"]]
    reference = replace(reference, floors=floors)
    model = _build_model(body, feet, foot_rotation or {}, gains, body_mass, reference, contact_stiffness, friction,
                         friction_zone, {side: floors[start, i] for i, side in enumerate("LR")})
    t_samples = reference.t
    steps = int(round((t_samples[stop] - t_samples[start]) / step))
    recording = _Recording()
    duration = float(t_samples[stop] - t_samples[start])
    model = _assembled(model)
    drive = reference.on_grid(duration / steps, steps).with_gains(model.P, model.D)
    model.mbs.SetPreStepUserFunction(_pre_step_function(model, drive, reference, recording, divergence, penetration,
                                                        progress, duration))
    ss = _simulation_settings(duration, steps, tolerance, modified_newton, solver_options)
    clock.append(_time.perf_counter())
    run = _solve(trial, start, model, ss, steps, recording)
    clock.append(_time.perf_counter())
    out = _collect_result(trial, plates, reference, recording, run, model, body_mass, settle)
    out.metrics["residual_reduction"] = reduction.as_json() if reduction is not None else None
    # the floors each foot stood on: one height on a level walkway, a step's each on stairs
    out.metrics["floor_height_mm"] = {}
    for i, side in enumerate("LR"):
        heights = [round(1000 * float(v), 2) for v in dict.fromkeys(floors[start:stop + 1, i])]
        out.metrics["floor_height_mm"][side] = heights[0] if len(heights) == 1 else heights
    # the wall time (s) around the solve: the drive (inverse dynamics with the residual reduction), the model
    # (built, assembled) and the results
    out.metrics["setup_wall_s"] = {"inverse_dynamics": clock[1] - clock[0] - reduction_time,
                                   "residual_reduction": reduction_time, "model": clock[2] - clock[1],
                                   "results": _time.perf_counter() - clock[3]}
    return out


def _known_grf(trial, plates, t_rec, t_samples, settle: float) -> dict:
    """Per side, the recorded instants where the measured vertical GRF is known: after ``settle`` s, and either
    on a plate or in swing (a stance off the plates has an unmeasured load)."""
    ground, _, _ = assign_plates(trial, plates)
    sample = np.clip(np.round(np.interp(t_rec, t_samples, np.arange(len(t_samples)))).astype(int), 0,
                     trial.n_frames - 1)
    known = measured_loads(trial, ground)
    return {s: known[s][sample] & (t_rec >= settle) for s in "LR"}


def _metrics(r: SimulationResult, body_mass: float, known: dict) -> dict:
    weight = body_mass * G
    out = {"duration_s": float(r.time[-1] - r.time[0]), "real_time_factor": float(r.real_time_factor)}
    travel = r.q[-1, :2] - r.q[0, :2]
    along = travel / max(float(np.linalg.norm(travel)), 1e-9)          # the walk's direction on the floor
    for s in "LR":
        mask = known[s]
        simulated = r.contact_normal[s].sum(axis=1)[mask]
        measured = r.grf_measured[s][mask, 2]
        rms = float(np.sqrt(np.mean((simulated - measured) ** 2))) if mask.any() else float("nan")
        shear = r.grf_measured[s][mask, :2] @ along
        shear_error = (r.contact_shear[s][mask] @ along - shear) if r.contact_shear else np.full(mask.sum(), np.nan)
        out[s] = {"vertical_grf_rms_N": rms, "vertical_grf_rms_bw": rms / weight,
                  # the shear along the walk, and what zero shear would score
                  "ap_shear_rms_bw": float(np.sqrt(np.mean(shear_error ** 2)) / weight) if mask.any() else np.nan,
                  "ap_shear_zero_rms_bw": float(np.sqrt(np.mean(shear ** 2)) / weight) if mask.any() else np.nan,
                  "compared_fraction": float(mask.mean()),
                  "peak_simulated_bw": float(simulated.max() / weight) if mask.any() else float("nan"),
                  "peak_measured_bw": float(measured.max() / weight) if mask.any() else float("nan")}
    error = r.q[:, :24] - r.q_reference
    out["pelvis_tracking_rms_m"] = float(np.sqrt(np.mean(error[:, :3] ** 2)))
    out["joint_tracking_rms_deg"] = float(np.degrees(np.sqrt(np.mean(error[:, 6:] ** 2))))
    def rms(x):
        return float(np.sqrt(np.mean(np.sum(x ** 2, axis=1))))

    feed_forward = r.residual_force - r.tracking_residual
    out["residual_force_rms_bw"] = rms(r.residual_force[:, :3]) / weight
    out["residual_torque_rms_nm"] = rms(r.residual_force[:, 3:])
    out["tracking_residual_force_rms_bw"] = rms(r.tracking_residual[:, :3]) / weight
    out["inverse_dynamics_residual_force_rms_bw"] = rms(feed_forward[:, :3]) / weight
    # where a stance foot is off the plates, the inverse dynamics lacks its ground reaction and the residual carries
    # the body: the same figures over the samples with every ground reaction measured
    both = known["L"] & known["R"]
    out["measured_fraction"] = float(both.mean())
    for name, x in (("residual_force", r.residual_force), ("tracking_residual_force", r.tracking_residual),
                    ("inverse_dynamics_residual_force", feed_forward)):
        out[name + "_rms_bw_where_measured"] = rms(x[both, :3]) / weight if both.any() else float("nan")
    return out


def identified_feet(trial, result, kinetics, static_trial, static_result, body_mass: float) -> tuple[dict, dict]:
    """Both feet identified by eq. 25 from their stance on a force plate (:func:`.foot.identify_stance`); a foot
    without a plate stance keeps the default element (reported in the second dict)."""
    feet, notes = {}, {}
    for side in "LR":
        try:
            fit = identify_stance(stance_data(trial, result, kinetics, static_trial, static_result, side), body_mass)
            feet[side] = fit.foot
            notes[side] = {"identified": True, "hind_angle_rms_deg": float(np.degrees(fit.angle_rms)),
                           "ankle_height_rms_m": fit.height_rms, "poorly_determined": list(fit.poorly_determined)}
        except LoopClosureError as error:
            feet[side] = ElasticFoot()
            notes[side] = {"identified": False, "reason": str(error)}
    return feet, notes


def simulation_window(trial, plates) -> tuple[int, int, str]:
    """The first gait cycle (foot strike to foot strike of one side) during which that foot stands on a plate:
    sample indices and the side."""
    events = gait_events(trial)
    ground, _, _ = assign_plates(trial, plates)
    for side in "RL":
        on_plate = ground["force"][side][:, 2] > CONTACT_THRESHOLD
        for a, b in cycles(events, side):
            if on_plate[a:b].any() and b <= trial.n_frames - 3 and a >= 2:
                return a, b, side
    raise MobileBodyError(f"{trial.source}: no complete gait cycle with a foot on a force plate")
