"""Inverse dynamics of an OpenSim model's skeleton by the principle of virtual work.

The generalised force that coordinate j needs is the virtual work of every body's inertial and gravity forces,
and of the external loads, along that coordinate (Kane's form of d'Alembert's principle, the same balance as
the paper's kinetostatics, eqs. 24–27, written in the model's own coordinates):

    τ_j = Σ_b [m_b (a_b − g) · ∂c_b/∂q_j + (I_b α_b + ω_b × I_b ω_b) · ∂θ_b/∂q_j]
          − Σ_e (F_e · ∂p_e/∂q_j + M_e · ∂θ_e/∂q_j)

The Jacobians ∂c/∂q, ∂θ/∂q are the skeleton's analytic ones, and the accelerations a = J q̈ + (the second
directional derivative of the pose along q̇, by central differences of the forward kinematics), so no equations
of motion need deriving for CustomJoints with spline-coupled translations (the knee).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline

from ...errors import DataQualityWarning, InputFileError
from ...io.opensim import ExternalForce, Table
from ...io.osim import OsimModel
from .skeleton import BodyPoses, Skeleton

__all__ = ["CoordinateKinematics", "BodyMotion", "ExternalLoads", "coordinate_kinematics", "body_motion",
           "external_loads", "inverse_dynamics", "CURVATURE_STEP"]

# step along the unit direction of q̇ for second derivatives: round-off ε/h² and truncation h²/12 both ~1e-8
CURVATURE_STEP = 1e-4


@dataclass(frozen=True)
class CoordinateKinematics:
    """Coordinates (T, C), their speeds and accelerations at ``time`` (T,), SI units, model coordinate order."""

    coordinates: tuple[str, ...]
    time: np.ndarray
    q: np.ndarray
    u: np.ndarray
    udot: np.ndarray


def coordinate_kinematics(model: OsimModel, table: Table, times: np.ndarray | None = None) -> CoordinateKinematics:
    """The model's coordinates from an OpenSim ``.mot``/``.sto`` (degrees or radians as its header says), with speeds
    and accelerations as OpenSim's AnalyzeTool (static optimisation, joint reactions) builds its states when no
    low-pass cut-off is set: an interpolating quintic spline of the coordinates (OpenSim's GCVSpline of degree 5
    with no smoothing) gives the speeds at the table's frames, and a second such spline through those speeds the
    speeds and accelerations at ``times``.  (OpenSim's InverseDynamicsTool differentiates the first spline twice;
    the two agree where the motion is smooth and part on jitter.)  Coordinates the table lacks stay at their
    default, as do locked coordinates (their speeds zero)."""
    time = table.time
    if time.size < 6 or np.any(np.diff(time) <= 0):
        raise InputFileError(table.source, "coordinates need at least 6 frames at increasing times")
    names = {c.split("/")[-2] if c.endswith("/value") else c: i for i, c in enumerate(table.columns)}
    q = np.empty((time.size, len(model.coordinates)))
    for j, coordinate in enumerate(model.coordinates):
        column = names.get(coordinate.name)
        if column is None or coordinate.locked:
            q[:, j] = coordinate.default
            continue
        values = table.data[:, column]
        if not np.all(np.isfinite(values)):
            frame = int(np.flatnonzero(~np.isfinite(values))[0])
            raise InputFileError(table.source, f"coordinate {coordinate.name!r} is not a number at time "
                                               f"{time[frame]:.4f} s (row {frame + 1})")
        q[:, j] = np.radians(values) if table.in_degrees and coordinate.rotational else values
    spline = make_interp_spline(time, q, k=5)
    at = time if times is None else np.asarray(times, float)
    if at.min() < time[0] - 1e-9 or at.max() > time[-1] + 1e-9:
        raise InputFileError(table.source, f"times {at.min():.3f}–{at.max():.3f} s lie outside the table's "
                                           f"{time[0]:.3f}–{time[-1]:.3f} s")
    absent = [c.name for c in model.coordinates if c.name not in names and not c.locked]
    if absent:
        warnings.warn(f"{table.source}: no column for coordinate(s) {', '.join(absent)}; held at their defaults",
                      DataQualityWarning, stacklevel=2)
    locked = np.array([c.locked or c.name not in names for c in model.coordinates])
    # the states OpenSim's AnalyzeTool builds: q and the q spline's slope at the frames, each splined again
    speeds = make_interp_spline(time, spline(time, 1), k=5)
    u, udot = speeds(at), speeds(at, 1)
    u[:, locked] = udot[:, locked] = 0.0
    return CoordinateKinematics(model.coordinate_names, at, spline(at), u, udot)


@dataclass(frozen=True)
class BodyMotion:
    """Every body's pose, centre-of-mass motion and angular motion in ground, and their Jacobians.

    ``com`` (T, B, 3), ``com_acceleration`` (T, B, 3), ``angular_velocity`` / ``angular_acceleration`` (T, B, 3),
    ``com_jacobian`` / ``angular_jacobian`` (T, B, 3, C): ∂c/∂q and ∂θ/∂q (ω = ∂θ/∂q · q̇).  Body 0 is ground.
    """

    poses: BodyPoses
    com: np.ndarray
    com_acceleration: np.ndarray
    angular_velocity: np.ndarray
    angular_acceleration: np.ndarray
    com_jacobian: np.ndarray
    angular_jacobian: np.ndarray
    origin_jacobian: np.ndarray  # (T, B, 3, C): ∂o/∂q of each body's origin


def _vee(A: np.ndarray) -> np.ndarray:
    """The axial vector of the skew-symmetric part of A (..., 3, 3)."""
    return 0.5 * np.stack([A[..., 2, 1] - A[..., 1, 2], A[..., 0, 2] - A[..., 2, 0], A[..., 1, 0] - A[..., 0, 1]],
                          axis=-1)


def body_motion(sk: Skeleton, mass_centres: np.ndarray, q: np.ndarray, u: np.ndarray, udot: np.ndarray) -> BodyMotion:
    """Body kinematics for coordinates ``q``, speeds ``u`` = q̇ and accelerations ``udot`` (T, C); ``mass_centres``
    (B, 3) in the body frames (ground's row ignored)."""
    q, u, udot = (np.atleast_2d(np.asarray(x, float)) for x in (q, u, udot))
    T, C = q.shape
    poses, origin_jacobian, angular_jacobian = sk.jacobians(q)
    offset = np.einsum("tbij,bj->tbi", poses.rotation, mass_centres)                                # c − o
    com_jacobian = origin_jacobian + np.cross(angular_jacobian, offset[..., None], axis=2)
    # the velocity-product terms: second derivatives along the unit direction of q̇, scaled by |q̇|²
    speed = np.linalg.norm(u, axis=1)
    direction = np.divide(u, speed[:, None], out=np.zeros_like(u), where=speed[:, None] > 0)
    k = CURVATURE_STEP
    path = sk.poses(np.concatenate([q + k * direction, q - k * direction]))
    R_ahead, R_behind = path.rotation[:T], path.rotation[T:]
    c_ahead = path.origin[:T] + np.einsum("tbij,bj->tbi", R_ahead, mass_centres)
    c_behind = path.origin[T:] + np.einsum("tbij,bj->tbi", R_behind, mass_centres)
    com = poses.origin + offset
    s2 = (speed ** 2)[:, None, None]
    com_curvature = (c_ahead - 2 * com + c_behind) / k ** 2 * s2
    R_second = (R_ahead - 2 * poses.rotation + R_behind) / k ** 2
    angular_curvature = _vee(np.einsum("tbij,tbkj->tbik", R_second, poses.rotation)) * s2
    angular_velocity = np.einsum("tbic,tc->tbi", angular_jacobian, u)
    return BodyMotion(poses, com,
                      np.einsum("tbic,tc->tbi", com_jacobian, udot) + com_curvature,
                      angular_velocity,
                      np.einsum("tbic,tc->tbi", angular_jacobian, udot) + angular_curvature,
                      com_jacobian, angular_jacobian, origin_jacobian)


def point_jacobian(motion: BodyMotion, body: np.ndarray, point: np.ndarray) -> np.ndarray:
    """∂p/∂q (T, P, 3, C) of ground points ``point`` (T, P, 3) fixed (at this instant) in bodies ``body`` (P,)."""
    arm = point - motion.poses.origin[:, body]
    return motion.origin_jacobian[:, body] + np.cross(motion.angular_jacobian[:, body], arm[..., None], axis=2)


@dataclass(frozen=True)
class ExternalLoads:
    """External forces (T, E, 3, N) at ground points (T, E, 3, m) with free torques (T, E, 3, N·m) on bodies
    ``body`` (E,) (indices into the skeleton's bodies); all expressed in ground."""

    names: tuple[str, ...]
    body: np.ndarray
    force: np.ndarray
    point: np.ndarray
    torque: np.ndarray


def external_loads(table: Table, forces: Sequence[ExternalForce], sk: Skeleton, times: np.ndarray) -> ExternalLoads:
    """OpenSim ExternalForces (force, point and torque columns in ground) read from ``table`` at ``times``
    (linear interpolation between samples; outside the table's span is an error)."""
    times = np.asarray(times, float)
    if times.min() < table.time[0] - 1e-9 or times.max() > table.time[-1] + 1e-9:
        raise InputFileError(table.source, f"the loads cover {table.time[0]:.3f}–{table.time[-1]:.3f} s, not the "
                                           f"motion's {times.min():.3f}–{times.max():.3f} s")

    def columns(prefix: str, optional: bool = False) -> np.ndarray:
        names = [prefix + axis for axis in "xyz"]
        if not all(n in table.columns for n in names):
            if optional:
                return np.zeros((times.size, 3))
            raise InputFileError(table.source, f"no columns {', '.join(names)}")
        return np.column_stack([np.interp(times, table.time, table[n]) for n in names])

    bodies = []
    for f in forces:
        if f.body not in sk.bodies:
            raise InputFileError(table.source, f"external force {f.name!r} is applied to body {f.body!r}, which "
                                               f"the model lacks")
        bodies.append(sk.bodies.index(f.body))
    return ExternalLoads(tuple(f.name for f in forces), np.array(bodies, int),
                         np.stack([columns(f.force) for f in forces], axis=1),
                         np.stack([columns(f.point) for f in forces], axis=1),
                         np.stack([columns(f.torque, optional=not f.torque) for f in forces], axis=1))


def body_inertia(model: OsimModel, bodies: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Masses (B,), mass centres (B, 3) and inertias about them (B, 3, 3) in the body frames of ``bodies`` (ground,
    not a body of the model, has none)."""
    by_name = {b.name: b for b in model.bodies}
    mass = np.array([by_name[b].mass if b in by_name else 0.0 for b in bodies])
    centre = np.array([by_name[b].mass_center if b in by_name else np.zeros(3) for b in bodies], float)
    inertia = np.array([by_name[b].inertia if b in by_name else np.zeros((3, 3)) for b in bodies], float)
    return mass, centre, inertia


def inertial_wrenches(model: OsimModel, motion: BodyMotion) -> tuple[np.ndarray, np.ndarray]:
    """Each body's effective force m (a − g) (T, B, 3) and moment about its mass centre I α + ω × I ω (T, B, 3)."""
    mass, _, inertia = body_inertia(model, motion.poses.bodies)
    R = motion.poses.rotation
    I_ground = np.einsum("tbij,bjk,tblk->tbil", R, inertia, R)
    omega = motion.angular_velocity
    force = mass[None, :, None] * (motion.com_acceleration - model.gravity)
    moment = (np.einsum("tbij,tbj->tbi", I_ground, motion.angular_acceleration)
              + np.cross(omega, np.einsum("tbij,tbj->tbi", I_ground, omega)))
    return force, moment


def inverse_dynamics(model: OsimModel, motion: BodyMotion, loads: ExternalLoads | None = None) -> np.ndarray:
    """Generalised forces (T, C) that reproduce ``motion`` under gravity and ``loads`` (N·m or N per coordinate)."""
    force, moment = inertial_wrenches(model, motion)
    tau = (np.einsum("tbi,tbic->tc", force, motion.com_jacobian)
           + np.einsum("tbi,tbic->tc", moment, motion.angular_jacobian))
    if loads is not None:
        J = point_jacobian(motion, loads.body, loads.point)
        tau -= (np.einsum("tei,teic->tc", loads.force, J)
                + np.einsum("tei,teic->tc", loads.torque, motion.angular_jacobian[:, loads.body]))
    return tau
