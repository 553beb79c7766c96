"""Static optimisation: the muscle activations that produce the inverse-dynamics generalised forces.

At every frame, minimise Σ aᵢ² over all actuators (muscles and the model's reserve/residual actuators) subject to

    Σ_i A_ji a_i = τ_j   for every coordinate j,      lower_i ≤ a_i ≤ upper_i,

where a muscle's column is its moment arms times its force per unit activation (rigid tendon, Thelen 2003:
OpenSim's ``use_muscle_physiology``) and an ideal actuator's column is its optimal force mapped onto the
coordinates.  The dual of this bound-constrained least-norm problem is smooth and concave in the multipliers λ,
with a = clip(Aᵀλ, lower, upper); a semismooth Newton method on λ solves all frames at once (a batched
23 × 23 solve per iteration) and stops in a few iterations, exactly where the active set settles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...io.osim import OsimActuator, OsimModel
from .dynamics import BodyMotion, point_jacobian
from .thelen import KIND as THELEN
from .thelen import THELEN_DEFAULTS

__all__ = ["ActuatorSet", "StaticOptimisation", "actuator_set", "ideal_actuator_columns", "solve_activations",
           "reserve_actuators", "RESERVE_OPTIMAL_FORCE",
           "STATIC_OPTIMISATION_TOLERANCE"]

# the equality residual the solver accepts, relative to each coordinate's largest actuator moment
STATIC_OPTIMISATION_TOLERANCE = 1e-9
_MAX_ITERATIONS = 200


@dataclass(frozen=True)
class ActuatorSet:
    """Every actuator static optimisation controls: the muscles first, then the ideal actuators."""

    names: tuple[str, ...]
    muscles: int  # the first ``muscles`` names are muscles
    lower: np.ndarray  # (N,) activation / control bounds
    upper: np.ndarray
    ideal: tuple[OsimActuator, ...]


def actuator_set(model: OsimModel) -> ActuatorSet:
    """The model's muscles (activation bounds from their ``min_control``/``max_control``; where absent OpenSim's
    defaults: 1 above, and below a Thelen2003Muscle's ``minimum_activation`` (0.01 by default), which OpenSim 4.6's
    static optimisation keeps it at, 0 for the others) and its CoordinateActuators, PointActuators and
    TorqueActuators."""
    lower = [m.properties.get("min_control", _default_min_control(m)) for m in model.muscles]
    upper = [m.properties.get("max_control", 1.0) for m in model.muscles]
    lower += [a.min_control for a in model.actuators]
    upper += [a.max_control for a in model.actuators]
    return ActuatorSet(model.muscle_names + tuple(a.name for a in model.actuators), len(model.muscles),
                       np.array(lower, float), np.array(upper, float), model.actuators)


def _default_min_control(muscle) -> float:
    if muscle.kind == THELEN:
        return muscle.properties.get("minimum_activation", THELEN_DEFAULTS["minimum_activation"])
    return 0.0


def ideal_actuator_columns(actuators: ActuatorSet, coordinates: tuple[str, ...], motion: BodyMotion) -> np.ndarray:
    """The generalised force (T, C, K) of each ideal actuator at unit control: its optimal force along its coordinate
    (CoordinateActuator), through its point's Jacobian (PointActuator) or its body's angular Jacobian
    (TorqueActuator, with its second body ground)."""
    bodies = motion.poses.bodies
    T, C = motion.com_jacobian.shape[0], len(coordinates)
    columns = np.zeros((T, C, len(actuators.ideal)))
    for k, a in enumerate(actuators.ideal):
        if a.kind == "CoordinateActuator":
            columns[:, coordinates.index(a.coordinate), k] = a.optimal_force
            continue
        b = bodies.index(a.body)
        R = motion.poses.rotation[:, b]
        direction = np.broadcast_to(a.direction, (T, 3)) if a.force_is_global else R @ a.direction
        direction = direction / np.linalg.norm(a.direction)
        if a.kind == "PointActuator":
            point = (np.broadcast_to(a.point, (T, 3)) if a.point_is_global
                     else motion.poses.origin[:, b] + R @ a.point)
            J = point_jacobian(motion, np.array([b]), point[:, None])[:, 0]
        else:
            J = motion.angular_jacobian[:, b]
        columns[:, :, k] = a.optimal_force * np.einsum("ti,tic->tc", direction, J)
    return columns


@dataclass(frozen=True)
class StaticOptimisation:
    """Activations / controls (T, N) and forces (T, N: N for muscles and point actuators, N·m or N for the others)
    of ``actuators``; ``residual`` (T, C) the generalised force left unproduced; ``converged`` (T,)."""

    time: np.ndarray
    actuators: tuple[str, ...]
    activations: np.ndarray
    forces: np.ndarray
    residual: np.ndarray
    converged: np.ndarray
    iterations: int


def solve_activations(A: np.ndarray, b: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                      tolerance: float = STATIC_OPTIMISATION_TOLERANCE):
    """min ½|a|² s.t. A a = b, lower ≤ a ≤ upper, for every frame: A (T, C, N), b (T, C).  Returns the activations
    (T, N), the residual b − A a (T, C), a converged mask (T,) and the iterations taken."""
    scale = np.linalg.norm(A, axis=2, keepdims=True)
    scale = np.where(scale > 0, scale, 1.0)
    A, b = A / scale, b / scale[..., 0]                       # rows of unit norm: the same problem, better posed
    T, C, N = A.shape
    eye = np.eye(C)
    # start where no bound is active: the least-norm solution
    lam = np.linalg.solve(A @ np.swapaxes(A, 1, 2) + 1e-12 * eye, b[..., None])[..., 0]

    a, free, value, residual = _dual(A, b, lam, lower, upper)
    active = np.ones(T, bool)
    iterations = 0
    for iterations in range(1, _MAX_ITERATIONS + 1):
        active = np.max(np.abs(residual), axis=1) > tolerance
        if not active.any():
            break
        idx = np.flatnonzero(active)
        Af = A[idx] * free[idx][:, None, :]
        H = Af @ np.swapaxes(A[idx], 1, 2)
        H += (1e-12 + 1e-10 * np.trace(H, axis1=1, axis2=2))[:, None, None] * eye
        step = np.linalg.solve(H, residual[idx][..., None])[..., 0]
        # backtracking on the concave dual: accept the first step that does not lower it
        t = np.ones(idx.size)
        for _ in range(40):
            trial = lam[idx] + t[:, None] * step
            a_t, free_t, value_t, residual_t = _dual(A[idx], b[idx], trial, lower, upper)
            ok = value_t >= value[idx] - 1e-12 * np.abs(value[idx])
            if ok.all():
                break
            t = np.where(ok, t, 0.5 * t)
        lam[idx], a[idx], free[idx], value[idx], residual[idx] = trial, a_t, free_t, value_t, residual_t
    return a, residual * scale[..., 0], ~active, iterations


def _dual(A: np.ndarray, b: np.ndarray, lam: np.ndarray, lower: np.ndarray, upper: np.ndarray):
    """The dual's minimiser a = clip(Aᵀλ), free set, value and gradient b − A a for rows ``A``, ``b``, ``lam``."""
    x = np.einsum("tcn,tc->tn", A, lam)
    a, free = np.clip(x, lower, upper), (x > lower) & (x < upper)
    value = 0.5 * np.sum(a * a, axis=1) - np.einsum("tc,tcn,tn->t", lam, A, a) + np.sum(lam * b, axis=1)
    return a, free, value, b - np.einsum("tcn,tn->tc", A, a)


#: optimal force of the default reserve actuators (N·m or N at unit control): weak, so that the squared-control cost
#: lets them act only where the muscles cannot (and their use shows in the output)
RESERVE_OPTIMAL_FORCE = 1.0


def reserve_actuators(model: OsimModel, optimal_force: float = RESERVE_OPTIMAL_FORCE) -> tuple[OsimActuator, ...]:
    """A CoordinateActuator on every unlocked coordinate, unbounded (OpenSim's defaults): on the root joint's
    coordinates these are the residuals, which muscles (internal forces) cannot replace; on the others weak
    reserves."""
    return tuple(OsimActuator(f"reserve_{c.name}", "CoordinateActuator", optimal_force, -np.inf, np.inf,
                              coordinate=c.name) for c in model.coordinates if not c.locked)
