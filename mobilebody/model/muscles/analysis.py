"""A muscle analysis of one motion: muscle geometry, inverse dynamics, static optimisation and joint reactions.

The steps of OpenSim's StaticOptimization and JointReaction analyses, in one vectorised pass over the frames:
the chord-chain paths give lengths, speeds and moment arms (eqs. 21–23); Thelen's rigid-tendon force per unit
activation turns moment arms into each muscle's column of the actuator matrix; inverse dynamics by virtual work
gives the generalised forces the actuators must produce; the batched QP finds the activations; and the muscle
tensions, with the external loads, give the joint reactions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...io.osim import OsimModel
from .dynamics import CoordinateKinematics, ExternalLoads, body_inertia, body_motion, inverse_dynamics
from .optimisation import ActuatorSet, StaticOptimisation, actuator_set, ideal_actuator_columns, solve_activations
from .paths import MuscleGeometry, MusclePaths, muscle_geometry, muscle_paths
from .reactions import JointReactions, joint_reactions
from .skeleton import skeleton
from .thelen import rigid_tendon_active_force, thelen_parameters

__all__ = ["MuscleAnalysis", "muscle_analysis", "StaticOptimisationFailed"]


class StaticOptimisationFailed(ValueError):
    """No activations inside their bounds produce the inverse-dynamics forces at some frames."""


@dataclass(frozen=True)
class MuscleAnalysis:
    """Everything one motion gives: ``geometry`` (lengths, speeds, moment arms), the inverse-dynamics
    ``generalized_forces`` (T, C), ``force_per_activation`` (T, M) of the muscles, the static optimisation and the
    joint reactions."""

    time: np.ndarray
    geometry: MuscleGeometry
    generalized_forces: np.ndarray
    force_per_activation: np.ndarray
    optimisation: StaticOptimisation
    reactions: JointReactions


def actuator_matrix(model: OsimModel, paths: MusclePaths, kinematics: CoordinateKinematics,
                    actuators: ActuatorSet, loads: ExternalLoads | None = None):
    """The body motion, muscle geometry, muscle force per activation (T, M), the actuator matrix A (T, C, N) and
    the inverse-dynamics forces τ (T, C) of the static-optimisation problem A a = τ."""
    _, centres, _ = body_inertia(model, paths.skeleton.bodies)
    motion = body_motion(paths.skeleton, centres, kinematics.q, kinematics.u, kinematics.udot)
    geometry = muscle_geometry(paths, kinematics.q, kinematics.u)
    per_activation = rigid_tendon_active_force(thelen_parameters(model.muscles), geometry.lengths, geometry.speeds)
    A = np.concatenate([np.einsum("tmc,tm->tcm", geometry.moment_arms, per_activation),
                        ideal_actuator_columns(actuators, paths.skeleton.coordinates, motion)], axis=2)
    return motion, geometry, per_activation, A, inverse_dynamics(model, motion, loads)


def muscle_analysis(model: OsimModel, kinematics: CoordinateKinematics, loads: ExternalLoads | None = None,
                    joints: tuple[str, ...] | None = None, paths: MusclePaths | None = None) -> MuscleAnalysis:
    """Static optimisation (min Σ a², OpenSim's activation exponent 2, rigid tendon) and joint reactions of
    ``joints`` (default: all but the root's) for a motion; locked coordinates carry no equation, as in OpenSim.
    Frames where the muscles and actuators cannot produce the forces raise :class:`StaticOptimisationFailed`
    naming them and the coordinate left most unbalanced."""
    paths = muscle_paths(model, skeleton(model)) if paths is None else paths
    actuators = actuator_set(model)
    motion, geometry, per_activation, A, tau = actuator_matrix(model, paths, kinematics, actuators, loads)
    free = np.array([not c.locked for c in model.coordinates])
    a, residual, converged, iterations = solve_activations(A[:, free], tau[:, free], actuators.lower,
                                                           actuators.upper)
    if not converged.all():
        bad = np.flatnonzero(~converged)
        worst = np.unravel_index(np.argmax(np.abs(residual[bad])), residual[bad].shape)
        coordinate = str(np.array(model.coordinate_names)[free][worst[1]])
        raise StaticOptimisationFailed(
            f"{model.source}: static optimisation found no activations within their bounds at {bad.size} of "
            f"{a.shape[0]} frames (first at {kinematics.time[bad[0]]:.3f} s); {coordinate!r} lacks "
            f"{abs(residual[bad][worst]):.1f} N·m (or N) at {kinematics.time[bad[worst[0]]]:.3f} s — add reserve "
            f"actuators (a CoordinateActuator force set) or check the motion and loads")
    gains = np.concatenate([per_activation, np.broadcast_to([x.optimal_force for x in actuators.ideal],
                                                            (a.shape[0], len(actuators.ideal)))], axis=1)
    forces = a * gains
    full_residual = np.zeros_like(tau)
    full_residual[:, free] = residual
    so = StaticOptimisation(kinematics.time, actuators.names, a, forces, full_residual, converged, iterations)
    reactions = joint_reactions(model, paths, motion, kinematics.q, kinematics.time, forces[:, :actuators.muscles],
                                actuators, a[:, actuators.muscles:], loads, joints)
    return MuscleAnalysis(kinematics.time, geometry, tau, per_activation, so, reactions)
