"""The Thelen (2003) Hill-type muscle as OpenSim 4.6's ``Thelen2003Muscle`` implements it, vectorised over frames.

Thelen DG (2003), "Adjustment of muscle mechanics model parameters to simulate dynamic contractions in older
adults", J Biomech Eng 125:70-77: a contractile fibre (Gaussian active force-length curve, exponential passive
force-length curve, Hill-type force-velocity curve whose shape depends on activation) in series with an
exponential-then-linear tendon, the fibre pennated at a fixed parallelogram height (OpenSim's
``MuscleFixedWidthPennationModel``).  The formulas are OpenSim's, not the paper's where the two differ: the tendon's
toe strain and stiffness are exact (not the paper's rounded 0.609 e0), the force-velocity multiplier continues
linearly above ``fv_linear_extrap_threshold`` · Flen (fast lengthening) and is zero beyond the maximum shortening
velocity (0.25 + 0.75 a) · vmax, the pennation angle stops at ``maximum_pennation_angle`` and the fibre at the length
that angle gives.

Two variants:

* rigid tendon (:func:`rigid_tendon_active_force`, :func:`rigid_tendon_passive_force`): the tendon stays at its
  slack length, so the fibre follows the path; the active force per unit activation is what OpenSim's static
  optimisation (``use_muscle_physiology``) multiplies its activations by
  (``Thelen2003Muscle::calcInextensibleTendonActiveFiberForce``);
* elastic tendon (:func:`equilibrium`): the fibre length at which fibre and tendon forces balance at zero speed,
  what OpenSim's ``computeInitialFiberEquilibrium`` finds, solved by safeguarded Newton steps over all frames and
  muscles at once.

Arrays are time-first with muscles last: every function takes (..., M) arrays and the (M,) parameters broadcast
along the last axis.  SI units: metres, seconds, newtons, radians; fibre velocities are normalised by
``optimal_fiber_length · max_contraction_velocity``, forces by ``max_isometric_force``, lengths by the optimal
fibre length (fibre) or the slack length (tendon strain = length / slack length - 1).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from math import acos

import numpy as np

from ...io.osim import OsimMuscle

__all__ = ["ThelenParameters", "thelen_parameters", "active_force_length", "passive_force_length",
           "tendon_force_length", "force_velocity", "force_velocity_inverse", "pennation_angle",
           "rigid_tendon_active_force", "rigid_tendon_passive_force", "MuscleEquilibrium", "equilibrium",
           "THELEN_DEFAULTS", "EQUILIBRIUM_TOLERANCE"]

KIND = "Thelen2003Muscle"
#: OpenSim 4.6's values for the properties a <Thelen2003Muscle> may leave out (Muscle.cpp, Thelen2003Muscle.cpp);
#: max_isometric_force, optimal_fiber_length and tendon_slack_length have placeholder defaults there, so a muscle
#: must give them
THELEN_DEFAULTS = {"pennation_angle_at_optimal": 0.0, "max_contraction_velocity": 10.0, "FmaxTendonStrain": 0.04,
                   "FmaxMuscleStrain": 0.6, "KshapeActive": 0.45, "KshapePassive": 5.0, "Af": 0.25, "Flen": 1.4,
                   "fv_linear_extrap_threshold": 0.95, "maximum_pennation_angle": acos(0.1),
                   "minimum_activation": 0.01}
REQUIRED = ("max_isometric_force", "optimal_fiber_length", "tendon_slack_length")
#: the equilibrium's force balance, in units of max_isometric_force (OpenSim stops at 1e-8)
EQUILIBRIUM_TOLERANCE = 1e-12
# below this optimal pennation angle OpenSim treats a muscle as straight (SimTK::Eps)
_STRAIGHT = np.finfo(float).eps
# SimTK::SignificantReal: a maximum pennation angle below it makes the pennation model's minimum fibre length 1 %
_SIGNIFICANT = np.finfo(float).eps ** 0.875
# the tendon's toe region (Thelen 2003, eq. 5): force 0.33 at the toe strain, exponential shape factor 3
_FTOE, _KTOE = 0.33, 3.0


@dataclass(frozen=True)
class ThelenParameters:
    """The Thelen2003Muscle properties of M muscles, each field an (M,) array in model order."""

    names: tuple[str, ...]
    max_isometric_force: np.ndarray
    optimal_fiber_length: np.ndarray
    tendon_slack_length: np.ndarray
    pennation_angle_at_optimal: np.ndarray
    max_contraction_velocity: np.ndarray
    FmaxTendonStrain: np.ndarray
    FmaxMuscleStrain: np.ndarray
    KshapeActive: np.ndarray
    KshapePassive: np.ndarray
    Af: np.ndarray
    Flen: np.ndarray
    fv_linear_extrap_threshold: np.ndarray
    maximum_pennation_angle: np.ndarray
    minimum_activation: np.ndarray

    @property
    def parallelogram_height(self) -> np.ndarray:
        """(M,) the fixed width of the pennation model: optimal fibre length · sin(optimal pennation angle)."""
        return self.optimal_fiber_length * np.sin(self.pennation_angle_at_optimal)

    @property
    def minimum_fiber_length(self) -> np.ndarray:
        """(M,) the fibre length at the maximum pennation angle (1 % of the optimal length if that angle is 0).

        OpenSim's Thelen2003Muscle takes only the pennation model's bound, no bound from the active force-length
        curve (Thelen's Gaussian never reaches zero), so a straight muscle may shorten to zero length.
        """
        return np.where(self.maximum_pennation_angle > _SIGNIFICANT,
                        self.parallelogram_height / np.sin(self.maximum_pennation_angle),
                        0.01 * self.optimal_fiber_length)

    @property
    def minimum_fiber_length_along_tendon(self) -> np.ndarray:
        """(M,) the minimum fibre length projected on the tendon."""
        return self.minimum_fiber_length * np.cos(self.maximum_pennation_angle)


def thelen_parameters(muscles: tuple[OsimMuscle, ...] | list[OsimMuscle]) -> ThelenParameters:
    """The :class:`ThelenParameters` of ``muscles`` (from :func:`mobilebody.io.osim.read_osim`), OpenSim's defaults
    for the properties a muscle leaves out.  A muscle of another kind, without one of :data:`REQUIRED` or with a
    value OpenSim would refuse is a ``ValueError`` naming the muscle."""
    names = [field.name for field in fields(ThelenParameters) if field.name != "names"]
    rows = []
    for muscle in muscles:
        if muscle.kind != KIND:
            raise ValueError(f"muscle {muscle.name!r} is a {muscle.kind}, not a {KIND}")
        missing = [tag for tag in REQUIRED if tag not in muscle.properties]
        if missing:
            raise ValueError(f"muscle {muscle.name!r} has no {', '.join(missing)}")
        row = {**THELEN_DEFAULTS, **{tag: muscle.properties[tag] for tag in names if tag in muscle.properties}}
        _check(muscle.name, row)
        rows.append([float(row[tag]) for tag in names])
    table = np.array(rows, float).reshape(len(rows), len(names))
    return ThelenParameters(tuple(m.name for m in muscles), *(table[:, k].copy() for k in range(len(names))))


def _check(name: str, p: dict) -> None:
    """The property checks of OpenSim's extendFinalizeFromProperties: it refuses the model otherwise."""
    problems = [text for text, bad in (
        ("max_isometric_force must be positive", p["max_isometric_force"] <= 0),
        ("optimal_fiber_length must be positive", p["optimal_fiber_length"] <= 0),
        ("tendon_slack_length must be positive", p["tendon_slack_length"] <= 0),
        ("max_contraction_velocity must be positive", p["max_contraction_velocity"] <= 0),
        ("pennation_angle_at_optimal must be in [0, pi/2)",
         not 0 <= p["pennation_angle_at_optimal"] < np.pi / 2 - 1e-14),
        ("maximum_pennation_angle must be in [0, pi/2]", not 0 <= p["maximum_pennation_angle"] <= np.pi / 2),
        ("FmaxTendonStrain, FmaxMuscleStrain, KshapeActive, KshapePassive and Af must be positive",
         min(p[k] for k in ("FmaxTendonStrain", "FmaxMuscleStrain", "KshapeActive", "KshapePassive", "Af")) <= 0),
        ("Flen must exceed 1", p["Flen"] <= 1),
        ("fv_linear_extrap_threshold must exceed 1/Flen", p["fv_linear_extrap_threshold"] * p["Flen"] <= 1),
        ("minimum_activation must be at least 0.01", p["minimum_activation"] < 0.01)) if bad]
    if problems:
        raise ValueError(f"muscle {name!r}: {'; '.join(problems)}")


# --- the curves --------------------------------------------------------------------------------------------------

def active_force_length(params: ThelenParameters, norm_fiber_length: np.ndarray) -> np.ndarray:
    """Thelen's eq. 3: exp(-(l - 1)² / KshapeActive), l the fibre length over its optimal length."""
    return np.exp(-(np.asarray(norm_fiber_length, float) - 1.0) ** 2 / params.KshapeActive)


def _active_force_length_slope(params: ThelenParameters, norm_fiber_length: np.ndarray) -> np.ndarray:
    x = np.asarray(norm_fiber_length, float) - 1.0
    return -2.0 * x / params.KshapeActive * np.exp(-x ** 2 / params.KshapeActive)


def passive_force_length(params: ThelenParameters, norm_fiber_length: np.ndarray) -> np.ndarray:
    """Thelen's eq. 2: (exp(KshapePassive (l - 1) / FmaxMuscleStrain) - 1) / (exp(KshapePassive) - 1) for l > 1,
    zero below (OpenSim leaves out the paper's negative branch)."""
    stretch = np.maximum(np.asarray(norm_fiber_length, float) - 1.0, 0.0)
    return np.expm1(params.KshapePassive * stretch / params.FmaxMuscleStrain) / np.expm1(params.KshapePassive)


def _passive_force_length_slope(params: ThelenParameters, norm_fiber_length: np.ndarray) -> np.ndarray:
    stretch = np.asarray(norm_fiber_length, float) - 1.0
    rate = params.KshapePassive / params.FmaxMuscleStrain
    return np.where(stretch > 0, rate * np.exp(rate * np.maximum(stretch, 0.0)) / np.expm1(params.KshapePassive),
                    0.0)


def _tendon_toe(params: ThelenParameters) -> tuple[np.ndarray, np.ndarray]:
    """The toe strain and linear stiffness that make the tendon curve C1 with force 1 at FmaxTendonStrain (OpenSim's
    exact values: e_toe = 99 e0 e³ / (166 e³ - 67), k_lin = 0.67 / (e0 - e_toe))."""
    e3 = np.exp(3.0)
    toe = 99.0 * params.FmaxTendonStrain * e3 / (166.0 * e3 - 67.0)
    return toe, 0.67 / (params.FmaxTendonStrain - toe)


def tendon_force_length(params: ThelenParameters, tendon_strain: np.ndarray) -> np.ndarray:
    """Thelen's eq. 5, the tendon force over max_isometric_force: zero when slack, exponential up to the toe
    strain, linear beyond."""
    strain = np.asarray(tendon_strain, float)
    toe, stiffness = _tendon_toe(params)
    exponential = _FTOE / np.expm1(_KTOE) * np.expm1(_KTOE * np.clip(strain, 0.0, toe) / toe)
    return np.where(strain > toe, stiffness * (strain - toe) + _FTOE, np.where(strain > 0, exponential, 0.0))


def _tendon_force_length_slope(params: ThelenParameters, tendon_strain: np.ndarray) -> np.ndarray:
    strain = np.asarray(tendon_strain, float)
    toe, stiffness = _tendon_toe(params)
    exponential = _FTOE / np.expm1(_KTOE) * _KTOE / toe * np.exp(_KTOE * np.clip(strain, 0.0, toe) / toe)
    return np.where(strain > toe, stiffness, np.where(strain > 0, exponential, 0.0))


def _fv_shape(params: ThelenParameters, activation: np.ndarray):
    """The constants of Thelen's eqs. 6-7 written for fv = F / (a f_AL) (the fibre velocity depends on the force only
    through fv): the concentric scale c = 0.25 + 0.75 a, the eccentric scale g = c (Flen - 1) / (2 + 2/Af), the
    extrapolation threshold fv_t, its velocity v_t and the slope dv/dfv beyond it."""
    c = 0.25 + 0.75 * np.asarray(activation, float)
    g = c * (params.Flen - 1.0) / (2.0 + 2.0 / params.Af)
    fv_t = params.fv_linear_extrap_threshold * params.Flen
    v_t = g * (fv_t - 1.0) / (params.Flen - fv_t)
    return c, g, fv_t, v_t, g * (params.Flen - 1.0) / (params.Flen - fv_t) ** 2


def force_velocity_inverse(params: ThelenParameters, fv: np.ndarray, activation: np.ndarray) -> np.ndarray:
    """Thelen's eq. 6 (OpenSim's ``calcdlceN``): the normalised fibre velocity (lengthening positive) at which the
    fibre develops ``fv`` times its isometric force at ``activation``, with OpenSim's linear extrapolation below
    fv = 0 and above fv_linear_extrap_threshold · Flen."""
    fv = np.asarray(fv, float)
    c, g, fv_t, v_t, slope_t = _fv_shape(params, activation)
    below = c * (fv - 1.0) / (1.0 + np.maximum(fv, 0.0) / params.Af)
    above = g * (fv - 1.0) / (params.Flen - np.minimum(fv, fv_t))
    return np.where(fv <= 0.0, -c + c * (1.0 + 1.0 / params.Af) * fv,
                    np.where(fv <= 1.0, below, np.where(fv < fv_t, above, v_t + slope_t * (fv - fv_t))))


def force_velocity(params: ThelenParameters, norm_fiber_velocity: np.ndarray, activation: np.ndarray) -> np.ndarray:
    """The force-velocity multiplier at a normalised fibre velocity (lengthening positive) and activation: the
    closed-form inverse of :func:`force_velocity_inverse`, zero at and beyond the activation-dependent maximum
    shortening velocity -(0.25 + 0.75 a), linear beyond v_t.  OpenSim (``calcfvInv``) gets it by Newton steps."""
    v = np.asarray(norm_fiber_velocity, float)
    c, g, fv_t, v_t, slope_t = _fv_shape(params, activation)
    concentric = np.maximum(v + c, 0.0) / (c - np.minimum(v, 0.0) / params.Af)
    eccentric = (np.maximum(v, 0.0) * params.Flen + g) / (np.maximum(v, 0.0) + g)
    return np.where(v <= 0.0, concentric, np.where(v < v_t, eccentric, fv_t + (v - v_t) / slope_t))


def pennation_angle(params: ThelenParameters, fiber_length: np.ndarray) -> np.ndarray:
    """The fixed-width pennation model: asin(height / fibre length), held at the maximum pennation angle at and below
    the minimum fibre length; zero for a straight muscle."""
    lce = np.asarray(fiber_length, float)
    above = lce > params.minimum_fiber_length
    sin_phi = params.parallelogram_height / np.where(above, lce, 1.0)
    phi = np.where(above & (sin_phi < np.sin(params.maximum_pennation_angle)),
                   np.arcsin(np.minimum(sin_phi, 1.0)), params.maximum_pennation_angle)
    return np.where(params.pennation_angle_at_optimal > _STRAIGHT, phi, 0.0)


# --- rigid tendon ------------------------------------------------------------------------------------------------

def _rigid_fiber(params: ThelenParameters, mt_length: np.ndarray):
    """Fibre length and pennation angle with the tendon at its slack length (OpenSim's calcFiberLength: the minimum
    fibre length when the path is too short for it)."""
    along = np.asarray(mt_length, float) - params.tendon_slack_length
    fits = along >= params.minimum_fiber_length_along_tendon
    lce = np.where(fits, np.hypot(params.parallelogram_height, along), params.minimum_fiber_length)
    return lce, pennation_angle(params, lce)


def rigid_tendon_active_force(params: ThelenParameters, mt_length: np.ndarray, mt_speed: np.ndarray) -> np.ndarray:
    """(..., M) the active fibre force along the tendon per unit activation, N, with an inextensible tendon at the
    musculotendon length and lengthening speed ``mt_length``, ``mt_speed`` (..., M): max_isometric_force · f_AL ·
    f_V · cos(pennation), f_V at activation 1 and the fibre velocity speed · cos(pennation); zero with the fibre at
    its minimum length.  OpenSim's ``calcInextensibleTendonActiveFiberForce(state, 1.0)``, the force static
    optimisation scales by its activations."""
    lce, phi = _rigid_fiber(params, mt_length)
    cos_phi = np.cos(phi)
    velocity = np.asarray(mt_speed, float) * cos_phi / (params.optimal_fiber_length * params.max_contraction_velocity)
    force = (params.max_isometric_force * active_force_length(params, lce / params.optimal_fiber_length)
             * force_velocity(params, velocity, 1.0) * cos_phi)
    return np.where(lce > params.minimum_fiber_length, force, 0.0)


def rigid_tendon_passive_force(params: ThelenParameters, mt_length: np.ndarray,
                               mt_speed: np.ndarray | None = None) -> np.ndarray:
    """(..., M) the passive fibre force along the tendon, N, with an inextensible tendon: max_isometric_force ·
    f_PE · cos(pennation).  Thelen's parallel element has no damping, so ``mt_speed`` only sets the output's shape.
    (OpenSim's static optimisation applies none of it: its muscles' actuation is activation · active force.)"""
    lce, phi = _rigid_fiber(params, mt_length)
    force = params.max_isometric_force * passive_force_length(params, lce / params.optimal_fiber_length) * np.cos(phi)
    return force if mt_speed is None else force + np.zeros(np.shape(mt_speed))


# --- elastic-tendon equilibrium ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class MuscleEquilibrium:
    """The static fibre-tendon equilibrium, each field (..., M).  Forces in N: the tendon force, the fibre's active
    (activation · f_AL · max_isometric_force; zero with the fibre clamped, as OpenSim does) and passive forces along
    the fibre.  ``at_minimum``: the path is too short for the tendon to balance the fibre, which rests at its minimum
    length (OpenSim's "at its minimum fiber length" warning); ``converged``: the force balance holds within
    :data:`EQUILIBRIUM_TOLERANCE` · max_isometric_force, or the fibre is at its minimum."""

    fiber_length: np.ndarray
    pennation_angle: np.ndarray
    tendon_force: np.ndarray
    active_fiber_force: np.ndarray
    passive_fiber_force: np.ndarray
    at_minimum: np.ndarray
    converged: np.ndarray


def _balance(params: ThelenParameters, along, mt_length, activation):
    """The force balance (fibre force along the tendon - tendon force) / max_isometric_force and its derivative with
    respect to the fibre length along the tendon y (fibre length l = hypot(h, y), cos(pennation) = y / l)."""
    h = np.where(params.pennation_angle_at_optimal > _STRAIGHT, params.parallelogram_height, 0.0)
    lce = np.hypot(h, along)
    safe = np.where(lce > 0, lce, 1.0)
    cos_phi = np.where(lce > 0, along / safe, 1.0)
    norm = lce / params.optimal_fiber_length
    fiber = activation * active_force_length(params, norm) + passive_force_length(params, norm)
    stiffness = activation * _active_force_length_slope(params, norm) + _passive_force_length_slope(params, norm)
    strain = (mt_length - along) / params.tendon_slack_length - 1.0
    error = fiber * cos_phi - tendon_force_length(params, strain)
    slope = (stiffness / params.optimal_fiber_length * cos_phi ** 2 + fiber * h ** 2 / safe ** 3
             + _tendon_force_length_slope(params, strain) / params.tendon_slack_length)
    return error, slope


def equilibrium(params: ThelenParameters, mt_length: np.ndarray, activation: np.ndarray,
                max_iterations: int = 100) -> MuscleEquilibrium:
    """The elastic-tendon equilibrium at zero speed (f_V = 1) for musculotendon lengths ``mt_length`` (..., M) and
    ``activation`` (broadcast to it; clamped to [minimum_activation, 1] as OpenSim does): the fibre length at which
    (a f_AL + f_PE) cos(pennation) = f_T, what OpenSim's ``computeInitialFiberEquilibrium`` finds.

    The unknown is the fibre length along the tendon, bracketed by the minimum fibre length (where the fibre wins
    unless the tendon is stretched enough) and the length that leaves the tendon slack (where the fibre's force,
    never zero, wins).  Newton steps start from OpenSim's guess (tendon 1 % above slack) and fall back to bisection
    when they leave the bracket, for all frames and muscles at once."""
    lmt = np.asarray(mt_length, float)
    a = np.clip(np.broadcast_to(activation, lmt.shape), params.minimum_activation, 1.0)
    low = np.broadcast_to(params.minimum_fiber_length_along_tendon, lmt.shape).copy()
    high = np.maximum(lmt - params.tendon_slack_length, low)
    error_low, _ = _balance(params, low, lmt, a)
    at_minimum = error_low >= 0.0       # the tendon cannot pull the fibre off its minimum length
    along = np.clip(lmt - 1.01 * params.tendon_slack_length, low, high)
    error, slope = _balance(params, along, lmt, a)
    done = at_minimum | (np.abs(error) <= EQUILIBRIUM_TOLERANCE)
    for _ in range(max_iterations):
        if done.all():
            break
        # the balance rises with the fibre length along the tendon: keep the root between low and high
        low = np.where(~done & (error < 0), along, low)
        high = np.where(~done & (error > 0), along, high)
        newton = along - error / np.where(slope > 0, slope, 1.0)
        inside = (slope > 0) & (newton >= low) & (newton <= high)
        step = np.where(inside, newton, 0.5 * (low + high))
        # a step below round-off ends the search where the force balance cannot get closer to zero
        stalled = np.abs(step - along) <= 4 * np.finfo(float).eps * np.abs(along)
        along = np.where(done, along, step)
        error, slope = _balance(params, along, lmt, a)
        done |= (np.abs(error) <= EQUILIBRIUM_TOLERANCE) | stalled
    along = np.where(at_minimum, params.minimum_fiber_length_along_tendon, along)
    h = np.where(params.pennation_angle_at_optimal > _STRAIGHT, params.parallelogram_height, 0.0)
    lce = np.where(at_minimum, params.minimum_fiber_length, np.hypot(h, along))
    norm = lce / params.optimal_fiber_length
    fiso = params.max_isometric_force
    strain = (lmt - along) / params.tendon_slack_length - 1.0
    return MuscleEquilibrium(
        fiber_length=lce, pennation_angle=pennation_angle(params, lce),
        tendon_force=fiso * tendon_force_length(params, strain),
        active_fiber_force=np.where(at_minimum, 0.0, fiso * a * active_force_length(params, norm)),
        passive_fiber_force=fiso * passive_force_length(params, norm),
        at_minimum=at_minimum, converged=at_minimum | (np.abs(error) <= EQUILIBRIUM_TOLERANCE))
