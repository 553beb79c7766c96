"""The two-segment elastic foot with circle-plane contacts (paper §3.2, Fig. 8): static equilibrium under the
ankle wrench and identification of its design vector by eq. 25.

The foot element's input frame K sits at the ankle centre, fixed to the hind foot; in the sagittal plane of the
foot (x forward along the foot's heading, z up, rotation θ of the hind foot about the lateral axis, positive toe
down) the hind foot carries a contact circle of radius R₂ at Δr₂ and the revolute joint to the fore foot at Δr₃;
the fore foot (angle φ relative to the hind foot, positive toe down) carries a circle of radius R₁ at Δr₁ from the
joint, and a nonlinear torsional spring ``τ = −k φ (1 + c φ²)`` acts in the joint.  Each circle presses on the
floor (z = 0) with the regularised normal law ``N = k_c max(R − z_centre, 0)^e`` (Hunt–Crossley exponent e = 1.5,
smooth at first contact) at the point below its centre; friction carries the horizontal ankle force, shared in
proportion to the normal forces (the statically determinate closure of equal friction utilisation).

Given the ankle wrench (force and moment the shank applies to the foot, from the inverse dynamics) and the
measured horizontal ankle position, :func:`static_equilibrium` solves the three balance equations (vertical
force, moment of the whole foot about the ankle, moment of the fore foot about its joint) for the ankle height,
θ and φ at every instant at once (the batched Newton loop solver of :mod:`.kinetostatics`).  :func:`identify`
minimises eq. 25 — the squared differences of simulated and measured ankle height and hind-foot angle — over the
design vector with ``scipy.optimize.least_squares`` and reports parameter standard deviations.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..constants import DEMPSTER
from ..constants import STANDARD_GRAVITY as G
from .kinetostatics import LoopClosureError, NewtonLoopSolver, solve_cos_sin

__all__ = ["ElasticFoot", "static_equilibrium", "identify", "FootIdentification", "DESIGN", "BOUNDS", "ExudynFoot",
           "StanceData", "stance_data", "initial_foot", "identify_stance", "MEASURED_DESIGN", "spread_starts",
           "best_fit_of_starts", "POSE_SD"]

#: the design vector x of eq. 25: fore-foot joint stiffness and the forward offsets of the circles and the joint
#: (the paper's 5 × 1 vector), plus the contact stiffness when the ankle height makes it identifiable.
DESIGN = ("joint_stiffness", "fore_circle_x", "hind_circle_x", "joint_x", "joint_z")
#: physically meaningful ranges (SI) that keep the search among feet that can stand
BOUNDS = {"joint_stiffness": (20.0, 5000.0), "fore_circle_x": (0.02, 0.20), "hind_circle_x": (-0.10, 0.02),
          "joint_x": (0.0, 0.15), "joint_z": (-0.07, -0.005), "contact_stiffness": (1e5, 1e9),
          "joint_cubic": (0.0, 50.0), "fore_half_width": (0.01, 0.06), "hind_half_width": (0.004, 0.03)}


@dataclass(frozen=True)
class ElasticFoot:
    """Parameters of the foot element (SI; offsets in K's sagittal coordinates (x forward, z up))."""

    joint_stiffness: float = 400.0          # k, N·m/rad
    joint_cubic: float = 2.0                # c, 1/rad²: the spring stiffens as the fore foot bends
    hind_circle_x: float = -0.035           # Δr₂
    hind_circle_z: float = -0.045
    hind_radius: float = 0.03               # R₂
    joint_x: float = 0.07                   # Δr₃
    joint_z: float = -0.04
    fore_circle_x: float = 0.09             # Δr₁ (from the joint, in the fore foot)
    fore_circle_z: float = -0.015         # both circles touch the floor with the ankle 75 mm up
    fore_radius: float = 0.02               # R₁
    contact_stiffness: float = 2.0e7        # k_c, N/m^e
    # the 3-D element (:mod:`.foot_spatial`): each circle split into a medial and a lateral one, in K's y (left)
    hind_circle_y: float = 0.0
    hind_half_width: float = 0.012          # the calcaneal tuberosity's two processes
    fore_circle_y: float = 0.0
    fore_half_width: float = 0.03           # the first and fifth metatarsal heads
    contact_exponent: float = 1.5
    hind_mass: float = 0.8
    fore_mass: float = 0.3
    hind_com: tuple = (0.0, -0.03)
    fore_com: tuple = (0.04, -0.02)

    def with_design(self, x, names=DESIGN) -> ElasticFoot:
        return replace(self, **{n: float(v) for n, v in zip(names, x)})

    def design(self, names=DESIGN) -> np.ndarray:
        return np.array([getattr(self, n) for n in names])


def _turned(c, s, v):
    """The components (x, z) of ``v`` turned about the lateral axis (toe down positive) by the angle of cosine
    ``c`` and sine ``s``."""
    return c * v[0] + s * v[1], -s * v[0] + c * v[1]


def _rot(theta, v):
    """Rotation about the lateral axis (toe down positive) of planar vectors ``v`` (x, z) → (T, 2)."""
    v = np.broadcast_to(np.asarray(v, dtype=float), (np.size(theta), 2)) if np.ndim(v) == 1 else v
    return np.stack(_turned(np.cos(theta), np.sin(theta), (v[:, 0], v[:, 1])), axis=-1)


def geometry(foot: ElasticFoot, ankle: np.ndarray, theta: np.ndarray, phi: np.ndarray) -> dict:
    """Planar points (T, 2): ankle, hind circle centre, joint, fore circle centre, segment CoMs."""
    joint = ankle + _rot(theta, (foot.joint_x, foot.joint_z))
    return {"ankle": ankle, "hind_circle": ankle + _rot(theta, (foot.hind_circle_x, foot.hind_circle_z)),
            "joint": joint, "fore_circle": joint + _rot(theta + phi, (foot.fore_circle_x, foot.fore_circle_z)),
            "hind_com": ankle + _rot(theta, foot.hind_com), "fore_com": joint + _rot(theta + phi, foot.fore_com)}


def contact_forces(foot: ElasticFoot, points: dict) -> tuple[np.ndarray, np.ndarray]:
    """Normal forces (T,) of the hind and fore circles."""
    def law(centre, radius):
        return foot.contact_stiffness * np.maximum(radius - centre[:, 1], 0.0) ** foot.contact_exponent

    return law(points["hind_circle"], foot.hind_radius), law(points["fore_circle"], foot.fore_radius)


def _residuals(foot: ElasticFoot, ankle_x, force, moment, unknowns):
    """Force (N) and moment (N·m) balances of the foot and of the fore foot.

    The points of :func:`geometry` and the forces of :func:`contact_forces`, in components with each rotation's
    cosine and sine taken once: Newton and eq. 25's search call this some 10⁵ times on a few hundred instants,
    where building the (T, 2) points cost four times the arithmetic."""
    z, theta, phi = unknowns[:, 0], unknowns[:, 1], unknowns[:, 2]
    c, s = np.cos(theta), np.sin(theta)
    c2, s2 = np.cos(theta + phi), np.sin(theta + phi)

    jx, jz = _turned(c, s, (foot.joint_x, foot.joint_z))
    joint_x, joint_z = ankle_x + jx, z + jz
    hx, hz = _turned(c, s, (foot.hind_circle_x, foot.hind_circle_z))
    hind_x, hind_z = ankle_x + hx, z + hz
    fx, fz = _turned(c2, s2, (foot.fore_circle_x, foot.fore_circle_z))
    fore_x, fore_z = joint_x + fx, joint_z + fz
    hcx, hcz = _turned(c, s, foot.hind_com)
    fcx, fcz = _turned(c2, s2, foot.fore_com)
    hind_com_x, hind_com_z = ankle_x + hcx, z + hcz
    fore_com_x, fore_com_z = joint_x + fcx, joint_z + fcz
    n_hind = foot.contact_stiffness * np.maximum(foot.hind_radius - hind_z, 0.0) ** foot.contact_exponent
    n_fore = foot.contact_stiffness * np.maximum(foot.fore_radius - fore_z, 0.0) ** foot.contact_exponent
    total = n_hind + n_fore
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(total > 0, n_fore / total, 0.5)
    t_fore = -force[:, 0] * share          # friction (horizontal) at each contact
    t_hind = -force[:, 0] - t_fore

    def moment_about(origin_x, origin_z, point_x, point_z, fx, fz):   # (r × f)_y, y lateral: r_z f_x − r_x f_z
        return (point_z - origin_z) * fx - (point_x - origin_x) * fz

    w_h, w_f = foot.hind_mass * G, foot.fore_mass * G
    vertical = force[:, 1] + total - w_h - w_f
    whole = (moment + moment_about(ankle_x, z, hind_x, 0.0, t_hind, n_hind)
             + moment_about(ankle_x, z, fore_x, 0.0, t_fore, n_fore)
             + moment_about(ankle_x, z, hind_com_x, hind_com_z, 0.0, -w_h)
             + moment_about(ankle_x, z, fore_com_x, fore_com_z, 0.0, -w_f))
    spring = -foot.joint_stiffness * phi * (1.0 + foot.joint_cubic * phi ** 2)
    fore = (spring + moment_about(joint_x, joint_z, fore_x, 0.0, t_fore, n_fore)
            + moment_about(joint_x, joint_z, fore_com_x, fore_com_z, 0.0, -w_f))
    return np.stack([vertical / 100.0, whole, fore], axis=-1)      # balances of similar size for Newton


def static_equilibrium(foot: ElasticFoot, ankle_x: np.ndarray, force: np.ndarray, moment: np.ndarray,
                       guess: np.ndarray, strict: bool = True, start: str = "flat") -> np.ndarray:
    """Ankle height, hind-foot angle θ and fore-foot angle φ (T, 3) in static equilibrium under the ankle wrench.

    ``force`` (T, 2): horizontal and vertical force on the foot at the ankle (N); ``moment`` (T,): moment about the
    lateral axis (N·m, toe-down positive); ``guess`` (T, 3) the starting pose (e.g. the measured one, φ = 0).
    Raises :class:`~mobilebody.model.kinetostatics.LoopClosureError` naming the instants without an equilibrium
    (e.g. the centre of pressure beyond both circles), or with ``strict=False`` returns NaN for them.
    ``start``: ``"flat"`` starts Newton with both circles on the floor at the guessed hind-foot angle;
    ``"measured"`` trusts the guessed height and angle (a measurement) and, with the heel in the air, turns only
    the fore foot onto the floor; ``"given"`` starts from ``guess`` as it is (a nearby equilibrium).
    """
    data = np.column_stack([ankle_x, force, moment])

    def g(q, x):
        return _residuals(foot, q[:, 0], q[:, 1:3], q[:, 3], x)

    guess = np.array(guess, dtype=float)
    if start == "flat":
        guess = _flat_start(foot, force, guess)
    elif start == "measured":
        guess = _measured_start(foot, force, guess)
    solver = NewtonLoopSolver(g, tol=1e-9, max_iterations=80, step=1e-7, max_step=np.array([0.002, 0.02, 0.02]))
    return solver.solve(data, guess, strict=strict)


def _press(foot: ElasticFoot, force) -> np.ndarray:
    """Penetration at which one circle alone carries the vertical load."""
    return (np.abs(force[:, 1]) / foot.contact_stiffness) ** (1.0 / foot.contact_exponent)


def _fore_on_floor(foot: ElasticFoot, z, theta, press) -> np.ndarray:
    """Fore-foot angle φ that sets the fore circle on the floor (pressed in by ``press``) at ankle height z and
    hind-foot angle θ, in closed form — joint_z − sin β Δr₁x + cos β Δr₁z = R₁ − press with β = θ + φ
    (:func:`~mobilebody.model.kinetostatics.solve_cos_sin`, the branch nearest θ); NaN where out of reach."""
    joint_z = z + _rot(theta, (foot.joint_x, foot.joint_z))[:, 1]
    c = foot.fore_radius - press - joint_z
    reachable = np.abs(c) <= np.hypot(foot.fore_circle_x, foot.fore_circle_z)
    phi = np.full_like(theta, np.nan)
    if reachable.any():
        n = int(reachable.sum())
        options = [solve_cos_sin(np.full(n, foot.fore_circle_z), np.full(n, -foot.fore_circle_x), c[reachable], b)
                   for b in (1, -1)]
        wrapped = [np.angle(np.exp(1j * (o - theta[reachable]))) for o in options]
        phi[reachable] = np.where(np.abs(wrapped[0]) < np.abs(wrapped[1]), wrapped[0], wrapped[1])
    return phi


def _flat_start(foot: ElasticFoot, force, guess):
    """Starting pose on the physical branch: at the guessed hind-foot angle, the ankle height at which the hind
    circle carries the load, and the fore foot turned onto the floor too (kept from the guess if out of reach)."""
    press, theta = _press(foot, force), guess[:, 1]
    z = foot.hind_radius - press - _rot(theta, (foot.hind_circle_x, foot.hind_circle_z))[:, 1]
    phi = _fore_on_floor(foot, z, theta, press)
    return np.column_stack([z, theta, np.clip(np.where(np.isfinite(phi), phi, guess[:, 2]), -0.6, 0.6)])


def _measured_start(foot: ElasticFoot, force, guess):
    """Start from a measured ankle height and hind-foot angle: where the hind circle is then in the air (heel
    off) the fore foot is turned onto the floor at that pose; elsewhere the flat start at the measured angle."""
    z, theta = guess[:, 0], guess[:, 1]
    start = _flat_start(foot, force, guess)
    heel_off = z + _rot(theta, (foot.hind_circle_x, foot.hind_circle_z))[:, 1] > foot.hind_radius
    phi = _fore_on_floor(foot, z, theta, _press(foot, force))
    use = heel_off & np.isfinite(phi)
    start[use] = np.column_stack([z[use], theta[use], phi[use]])
    return start


@dataclass(frozen=True)
class FootIdentification:
    foot: ElasticFoot
    names: tuple
    std: np.ndarray
    pose: np.ndarray                 # simulated (m, 3) at the optimum
    height_rms: float                # m
    angle_rms: float                 # rad, hind foot
    cost: float                      # eq. 25
    evaluations: int

    @property
    def poorly_determined(self) -> tuple[str, ...]:
        """Parameters whose standard deviation exceeds their value: the stance does not determine them."""
        values = np.abs(self.foot.design(self.names))
        return tuple(n for n, v, sd in zip(self.names, values, self.std) if np.isfinite(sd) and sd > v)


#: the measurement's accuracy that makes eq. 25's metres and radians commensurate: the ankle centre's height
#: (m) and the foot frame's angles (rad) from markers
POSE_SD = (0.002, np.radians(2.0))


def _nearest_equilibria(foot: ElasticFoot, ankle_x, force, moment, measured_height, measured_angle) -> np.ndarray:
    """Per instant, of the equilibria reached from the measured pose and from the flat foot, the one nearest the
    measurement in its σ (a foot can rest in more than one pose under one load).  The starts do not depend on
    the feet tried before, so eq. 25's cost is a function of the foot alone."""
    guess = np.column_stack([measured_height, measured_angle, np.zeros_like(measured_angle)])
    stacked = np.stack([static_equilibrium(foot, ankle_x, force, moment, guess, strict=False, start="measured"),
                        static_equilibrium(foot, ankle_x, force, moment, guess, strict=False)])
    distance = (np.abs(stacked[..., 0] - measured_height) / POSE_SD[0]
                + np.abs(stacked[..., 1] - measured_angle) / POSE_SD[1])
    best = np.argmin(np.where(np.isfinite(distance), distance, np.inf), axis=0)
    return stacked[best, np.arange(len(best))]


def _misfit(pose: np.ndarray, measured_height, measured_angle) -> np.ndarray:
    """Eq. 25's residuals in the measurement's σ; an instant without equilibrium gets a large, flat residual."""
    r = np.concatenate([(pose[:, 0] - measured_height) / POSE_SD[0], (pose[:, 1] - measured_angle) / POSE_SD[1]])
    return np.where(np.isfinite(r), r, 10.0)


def identify(foot: ElasticFoot, ankle_x, force, moment, measured_height, measured_angle, names=DESIGN,
             bounds: dict | None = None) -> FootIdentification:
    """Minimise eq. 25, ``½ Σ (r_meas − r_sim)² + (p_meas − p_sim)²`` over the design parameters ``names``
    (measured ankle height in m and hind-foot angle in rad at m stance instants), starting from ``foot``, each
    term in the measurement's σ (:data:`POSE_SD`): as written, eq. 25 adds metres to radians, and a centimetre of
    ankle height then weighs as much as half a degree, so the fitted foot could stand a centimetre off the floor
    the markers show."""
    from scipy.optimize import least_squares

    x0 = foot.design(names)
    bounds = {**BOUNDS, **(bounds or {})}
    lower = np.array([bounds.get(n, (-np.inf, np.inf))[0] for n in names])
    upper = np.array([bounds.get(n, (-np.inf, np.inf))[1] for n in names])
    x0 = np.clip(x0, lower, upper)
    scale = np.where(np.abs(x0) > 0, np.abs(x0), 1.0)
    guess = np.column_stack([measured_height, measured_angle, np.zeros_like(measured_angle)])
    state = {}

    def solve(candidate):
        return _nearest_equilibria(candidate, ankle_x, force, moment, measured_height, measured_angle)

    def misfit(pose):
        return _misfit(pose, measured_height, measured_angle)

    def residual(u):
        pose = solve(foot.with_design(u * scale, names))
        state["at"], state["base"] = np.array(u, dtype=float), pose
        return misfit(pose)

    def jacobian(u):
        """Forward differences that follow each instant's equilibrium branch from the point's own pose (the
        three-start choice of :func:`solve` could switch branches between a point and its neighbour)."""
        if "at" not in state or not np.array_equal(state["at"], u):
            residual(u)
        base = state["base"]
        start = np.where(np.isfinite(base), base, guess)
        r0 = misfit(base)
        J = np.empty((r0.size, len(u)))
        for k in range(len(u)):
            h = 1e-6 * max(1.0, abs(u[k]))
            shifted = u.copy()
            shifted[k] = u[k] + h if u[k] + h <= upper[k] / scale[k] else u[k] - h
            pose = static_equilibrium(foot.with_design(shifted * scale, names), ankle_x, force, moment, start,
                                      strict=False, start="given")
            J[:, k] = (misfit(pose) - r0) / (shifted[k] - u[k])
        return J

    # a bounded number of evaluations: a start from which the branch switching keeps the search wandering (seen
    # from a 30 N·m/rad fore foot: over 12 minutes) stops at 20 per parameter (btk set A's fits take 30–50)
    fit = least_squares(residual, x0 / scale, jac=jacobian, bounds=(lower / scale, upper / scale), x_scale="jac",
                        max_nfev=20 * len(names))
    fit.x = np.clip(fit.x, lower / scale + 1e-4, upper / scale - 1e-4)      # room for the differences below
    best = foot.with_design(fit.x * scale, names)
    pose = solve(best)
    r = residual(fit.x)
    dof = max(r.size - len(names), 1)
    # Jacobian by central differences at the optimum (least_squares' own is zero along active bounds)
    step = 1e-4
    J = np.stack([(residual(fit.x + step * e) - residual(fit.x - step * e)) / (2 * step * scale[k])
                  for k, e in enumerate(np.eye(len(names)))], axis=1)
    U, singular, Vt = np.linalg.svd(J, full_matrices=False)
    determined = singular > 1e-8 * singular.max() if singular.max() > 0 else np.zeros_like(singular, bool)
    variance = (r @ r) / dof
    std = np.sqrt(np.einsum("kj,k->j", Vt[determined] ** 2, variance / singular[determined] ** 2))
    # a parameter with weight in an undetermined direction has no finite uncertainty
    std[np.abs(Vt[~determined]).max(axis=0, initial=0.0) > 0.1] = np.inf
    m = len(ankle_x)
    return FootIdentification(best, tuple(names), std, pose, float(np.sqrt(np.mean(r[:m] ** 2))) * POSE_SD[0],
                              float(np.sqrt(np.mean(r[m:] ** 2))) * POSE_SD[1], float(0.5 * r @ r), int(fit.nfev))



class ExudynFoot:
    """The foot element in Exudyn: hind and fore foot as rigid bodies joined by a revolute joint about the
    lateral axis with the nonlinear torsional spring in parallel, each with a circle-plane penalty contact
    (``RollingDiscPenalty``: linear normal law, regularised Coulomb friction) on the floor z = 0.

    :meth:`settle` loads the hind foot at the ankle with a constant ankle wrench and runs damped forward dynamics
    until the foot rests in its static equilibrium; a guide (generic joint) holds the ankle's horizontal position
    and the foot's roll and yaw — the role of the measured ankle position in :func:`static_equilibrium` — and
    friction is off so that the rest pose does not depend on the path. (Exudyn's ``SolveStatic`` with load steps
    lands on flipped branches or fails for many of these loads.) Segment masses sit at the ankle and the joint.
    """

    def __init__(self, foot: ElasticFoot, friction: float = 0.8):
        if foot.contact_exponent != 1.0:
            raise ValueError("Exudyn's RollingDiscPenalty has a linear normal law: use contact_exponent=1")
        self.foot, self.friction = foot, friction

    def build(self, force=(0.0, 0.0), moment: float = 0.0, damping: float = 0.0):
        """A fresh system (SystemContainer, mbs, hind and fore body) with the ankle load applied, assembled in the
        unloaded pose (both circles touching the floor)."""
        import exudyn as exu
        from exudyn.utilities import RigidBodyInertia

        exu.config.printToConsole = False
        foot, friction = self.foot, self.friction
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        ground = mbs.CreateGround()
        z0 = foot.hind_radius - foot.hind_circle_z                  # both circles touching, unloaded
        joint = np.array([foot.joint_x, 0.0, z0 + foot.joint_z])

        def inertia(m):
            return RigidBodyInertia(mass=m, inertiaTensor=np.diag([1e-3, 1e-3, 1e-3]) * m, com=[0, 0, 0],
                                    inertiaTensorAtCOM=True)

        gravity = [0.0, 0.0, -G]
        hind = mbs.CreateRigidBody(inertia=inertia(max(foot.hind_mass, 1e-3)), referencePosition=[0, 0, z0],
                                   gravity=gravity)
        fore = mbs.CreateRigidBody(inertia=inertia(max(foot.fore_mass, 1e-3)), referencePosition=list(joint),
                                   gravity=gravity)
        mbs.CreateRevoluteJoint(itemNumbers=[hind, fore], position=list(joint), axis=[0, 1, 0])
        k, c = foot.joint_stiffness, foot.joint_cubic

        def spring_torque(mbs_, t, item, rotation, omega, stiffness, damping, offset):
            return k * rotation * (1.0 + c * rotation ** 2) + damping * 0.01 * omega   # replaces the built-in law

        mbs.CreateTorsionalSpringDamper(itemNumbers=[hind, fore], position=list(joint), axis=[0, 1, 0],
                                        stiffness=k, damping=damping * 0.01, springTorqueUserFunction=spring_torque)
        for body, centre, radius in ((hind, [foot.hind_circle_x, 0.0, foot.hind_circle_z], foot.hind_radius),
                                     (fore, [foot.fore_circle_x, 0.0, foot.fore_circle_z], foot.fore_radius)):
            mbs.CreateRollingDiscPenalty(bodyNumbers=[ground, body], axisPosition=centre, axisVector=[0, 1, 0],
                                         discRadius=radius, planeNormal=[0, 0, 1],
                                         contactStiffness=foot.contact_stiffness, contactDamping=damping,
                                         dryFriction=[friction, friction], dryFrictionProportionalZone=0.01,
                                         useLinearProportionalZone=True)
        mbs.CreateGenericJoint(itemNumbers=[ground, hind], position=[0, 0, z0], constrainedAxes=[1, 1, 0, 1, 0, 1])
        mbs.CreateForce(itemNumber=hind, loadVector=[float(force[0]), 0.0, float(force[1])])
        mbs.CreateTorque(itemNumber=hind, loadVector=[0.0, float(moment), 0.0])
        mbs.Assemble()
        return SC, mbs, hind, fore

    def settle(self, force: np.ndarray, moment: np.ndarray, duration: float = 1.0, step: float = 1e-3,
               damping: float = 3000.0) -> np.ndarray:
        """Ankle height, θ and φ (T, 3) after ``duration`` s of forward dynamics under each constant ankle load,
        from the unloaded pose, with contact and joint damping: the damped motion comes to rest in the static
        equilibrium (robust where the static solver's load stepping is not)."""
        import exudyn as exu

        ss = exu.SimulationSettings()
        ss.solution.file.write = False
        ss.timeIntegration.verboseMode = 0
        ss.timeIntegration.endTime = duration
        ss.timeIntegration.numberOfSteps = int(round(duration / step))
        ss.timeIntegration.newton.useModifiedNewton = True
        out = np.empty((len(moment), 3))
        for i, (f, m) in enumerate(zip(force, moment)):
            SC, mbs, hind, fore = self.build(f, m, damping=damping)
            try:
                mbs.SolveDynamic(ss)
            except exu.SolverError as error:
                raise LoopClosureError(f"Exudyn foot: simulation under load {i} failed: {error}") from None
            out[i] = self._pose(mbs, hind, fore)
        return out

    @staticmethod
    def _pose(mbs, hind, fore) -> np.ndarray:
        import exudyn as exu

        position = mbs.GetObjectOutputBody(hind, exu.OutputVariableType.Position, localPosition=[0, 0, 0])
        R_h = np.asarray(mbs.GetObjectOutputBody(hind, exu.OutputVariableType.RotationMatrix)).reshape(3, 3)
        R_f = np.asarray(mbs.GetObjectOutputBody(fore, exu.OutputVariableType.RotationMatrix)).reshape(3, 3)
        theta = np.arctan2(R_h[0, 2], R_h[0, 0])
        return np.array([position[2], theta, np.arctan2(R_f[0, 2], R_f[0, 0]) - theta])


# --------------------------------------------------------------------------------------- measured stance data
@dataclass(frozen=True)
class StanceData:
    """One foot's stance on a force plate in its sagittal plane (x along the foot's heading, z up)."""

    side: str
    frames: np.ndarray               # indices into the trial
    ankle_x: np.ndarray              # m, along the heading
    height: np.ndarray               # ankle centre above the floor, m
    hind_angle: np.ndarray           # hind-foot angle from the static (neutral) pose, rad, toe down positive
    force: np.ndarray                # (m, 2) N, the shank's load on the foot at the ankle
    moment: np.ndarray               # (m,) N·m about the lateral axis
    cop: np.ndarray                  # (m,) COP ahead of the ankle, m
    neutral_height: float            # static ankle height, m


def _sagittal(trial, result, side):
    heel, toe, ankle = trial.marker(side + "HEE"), trial.marker(side + "TOE"), result.joint_centres[side + "AJC"]
    heading = toe - heel
    heading[:, 2] = 0.0
    heading /= np.linalg.norm(heading, axis=1)[:, None]
    lateral = np.cross(np.array([0.0, 0.0, 1.0]), heading)
    back = ankle - heel                       # heel marker → ankle centre: fixed in the hind foot
    angle = np.arctan2(back[:, 2], np.einsum("ti,ti->t", back, heading))
    return heading, lateral, angle, ankle


def stance_data(trial, result, kinetics, static_trial, static_result, side: str, trim: float = 0.08,
                threshold: float = 0.15) -> StanceData:
    """Stance instants of ``side`` on a plate (vertical GRF above ``threshold`` body weights, the first and last
    ``trim`` of the contact left out), with the ankle wrench of the inverse dynamics (``kinetics`` from
    :func:`~mobilebody.model.inverse_dynamics.leg_inverse_dynamics`) and the hind-foot angle relative to the
    static trial (the paper's neutral null position)."""
    heading, lateral, angle, ankle = _sagittal(trial, result, side)
    _, _, static_angle, static_ankle = _sagittal(static_trial, static_result, side)
    loaded = np.flatnonzero(kinetics.grf[side][:, 2] > threshold * kinetics.body_mass * G)
    if loaded.size < 10:
        raise LoopClosureError(f"{trial.source}: the {side} foot has no stance on a force plate")
    n = loaded.size
    frames = loaded[int(trim * n): n - int(trim * n)]
    F, M = kinetics.forces[side + "Ankle"][frames], kinetics.moments[side + "Ankle"][frames]
    h = heading[frames]
    return StanceData(side, frames, np.einsum("ti,ti->t", ankle[frames], h), ankle[frames, 2],
                      np.nanmean(static_angle) - angle[frames],
                      np.column_stack([np.einsum("ti,ti->t", F, h), F[:, 2]]),
                      np.einsum("ti,ti->t", M, lateral[frames]),
                      np.einsum("ti,ti->t", kinetics.cop[side][frames] - ankle[frames], h),
                      float(np.nanmean(static_ankle[:, 2])))


#: the design vector used on measured data: eq. 25's five plus the circles' heights (the static pose fixes
#: neither the contact depth below the ankle nor the fore circle's)
MEASURED_DESIGN = DESIGN + ("hind_circle_z", "fore_circle_z")


def initial_foot(data: StanceData, body_mass: float, hind_radius: float = 0.03, fore_radius: float = 0.02):
    """Starting geometry: circles spanning the measured COP path (heel end, fore-foot end), joint half way, both
    circles on the floor in the neutral pose; Dempster's foot mass split 3 : 1 between hind and fore foot."""
    back, front = data.cop.min() - 0.01, data.cop.max() + 0.01
    z = data.neutral_height
    joint_x, joint_z = 0.5 * front, -0.5 * z
    mass = DEMPSTER["foot"][0] * body_mass
    return ElasticFoot(hind_circle_x=back - 0.005, hind_circle_z=hind_radius - z, hind_radius=hind_radius,
                       joint_x=joint_x, joint_z=joint_z, fore_circle_x=front + 0.005 - joint_x,
                       fore_circle_z=fore_radius - z - joint_z, fore_radius=fore_radius,
                       hind_mass=0.75 * mass, fore_mass=0.25 * mass)


#: fore-foot joint stiffness (N·m/rad) of the initial foot on measured stances (the first of the starts,
#: :func:`spread_starts` spreads the others over the whole range): a fit stays near its start in k (where the heel
#: lifts, the equilibrium jumps between branches and the cost is piecewise in k; the stiffness's standard
#: deviation comes out unbounded), and a soft fore foot lets the heel rise gradually as the measurement does.
STIFFNESS_START = 50.0


#: starts the multi-start fits of eq. 25 try besides the initial foot (:func:`spread_starts`), and how many of
#: the cheapest a fit refines
STARTS, LOCAL_FITS = 32, 2


def spread_starts(foot: ElasticFoot, n: int = STARTS, seed: int = 0) -> list[ElasticFoot]:
    """``n`` variants of ``foot`` spreading what the COP path does not place (a Latin hypercube, seeded: the same
    stance gives the same starts): the fore-foot joint's stiffness (log-uniform over its range), the circle pairs'
    half widths, the joint's position between the ankle's vertical and the fore circle and below the ankle; the
    circles stay where ``foot`` has them.  Eq. 25's cost has a local minimum wherever an instant's equilibrium
    changes branch, and a start in the wrong basin ends there."""
    rng = np.random.default_rng(seed)
    u = (rng.permuted(np.tile(np.arange(n), (5, 1)), axis=1).T + rng.random((n, 5))) / n
    (k_lo, k_hi), (f_lo, f_hi), (h_lo, h_hi) = (BOUNDS[k] for k in ("joint_stiffness", "fore_half_width",
                                                                     "hind_half_width"))
    fore_x, fore_z = foot.joint_x + foot.fore_circle_x, foot.joint_z + foot.fore_circle_z
    z_lo, z_hi = BOUNDS["joint_z"]
    variants = []
    for row in u:
        joint_x = float(np.clip((0.05 + 0.9 * row[3]) * fore_x, *BOUNDS["joint_x"]))
        joint_z = float(z_hi + row[4] * (max(z_lo, -0.055) - z_hi))
        variants.append(replace(foot, joint_stiffness=float(k_lo * (k_hi / k_lo) ** row[0]),
                                fore_half_width=float(f_lo + row[1] * (f_hi - f_lo)),
                                hind_half_width=float(h_lo + row[2] * (h_hi - h_lo)),
                                joint_x=joint_x, joint_z=joint_z, fore_circle_x=fore_x - joint_x,
                                fore_circle_z=fore_z - joint_z))
    return variants


def best_fit_of_starts(starts: list, cost, fit):
    """``fit`` from the :data:`LOCAL_FITS` of ``starts`` with the lowest ``cost`` (the first of equal ones),
    the fit with the lowest ``.cost`` kept."""
    ranked = sorted(starts, key=cost)
    return min((fit(start) for start in ranked[:LOCAL_FITS]), key=lambda result: result.cost)


def identify_stance(data: StanceData, body_mass: float) -> FootIdentification:
    """Eq. 25 on one measured stance (:func:`stance_data`): from :func:`initial_foot` with the fore-foot joint
    stiffness :data:`STIFFNESS_START` and its :func:`spread_starts`, the cheapest :data:`LOCAL_FITS` refined and
    the best fit kept."""
    start = replace(initial_foot(data, body_mass), joint_stiffness=STIFFNESS_START)
    measured = (data.ankle_x, data.force, data.moment, data.height, data.hind_angle)

    def cost(foot):
        r = _misfit(_nearest_equilibria(foot, *measured), data.height, data.hind_angle)
        return float(r @ r)

    return best_fit_of_starts([start] + spread_starts(start), cost, lambda foot: identify(
        foot, *measured, names=MEASURED_DESIGN, bounds={"hind_circle_z": (-0.12, 0.0), "fore_circle_z": (-0.10, 0.05)}))
