"""Joint reaction loads: the force and moment a joint transmits to its child body (OpenSim's JointReaction).

The child body and everything below it is cut free at the joint.  Newton–Euler for that subtree gives what the
parent applies through the joint: the subtree's inertial and gravity forces less every other load on it —
external loads, muscle tensions at their path points (each chord pulls its two end points towards each other,
eqs. 16–21: a muscle crossing the joint pulls the subtree across it) and point/torque actuators.  Muscles
inside the subtree cancel out.  The joint contact force of gait studies (knee, hip) is this reaction force.
A moving path point's sliding in its body (the quadriceps' insertion following the knee angle) does work through
its coordinate only: a generalised force, as OpenSim applies it, with no body load of its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...io.osim import OsimModel
from .dynamics import BodyMotion, ExternalLoads, inertial_wrenches
from .optimisation import ActuatorSet
from .paths import MusclePaths
from .skeleton import Skeleton

__all__ = ["JointReactions", "joint_reactions", "muscle_point_forces"]


@dataclass(frozen=True)
class JointReactions:
    """For joints ``joints``: the reaction on the child body (T, J, 3, N), its moment about the joint's point
    (T, J, 3, N·m) and that point (T, J, 3, m), all expressed in the child body's frame (OpenSim's
    ``<joint>_on_<child>_in_<child>``)."""

    time: np.ndarray
    joints: tuple[str, ...]
    children: tuple[str, ...]
    force: np.ndarray
    moment: np.ndarray
    point: np.ndarray

    @property
    def column_names(self) -> tuple[str, ...]:
        """OpenSim's column names: ``<joint>_on_<child>_in_<child>_fx`` … ``_mz``, ``_px`` … ``_pz``."""
        return tuple(f"{j}_on_{c}_in_{c}_{kind}{axis}" for j, c in zip(self.joints, self.children)
                     for kind in "fmp" for axis in "xyz")


def muscle_point_forces(paths: MusclePaths, q: np.ndarray, tension: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each body's resultant muscle force (T, B, 3) and moment about the ground origin (T, B, 3) for muscle
    tensions ``tension`` (T, M): every chord pulls its end points towards each other (−T ∂L/∂p)."""
    gradient, positions, _ = paths.length_gradients(q)
    T = positions.shape[0]
    # a tension pulls each point down its length's gradient: towards its neighbours on the path
    force_at = -tension[:, paths.muscle, None] * gradient
    B = len(paths.skeleton.bodies)
    force = np.zeros((T, B, 3))
    moment = np.zeros((T, B, 3))
    np.add.at(np.moveaxis(force, 1, 0), paths.body, np.moveaxis(force_at, 1, 0))
    np.add.at(np.moveaxis(moment, 1, 0), paths.body, np.moveaxis(np.cross(positions, force_at), 1, 0))
    return force, moment


def _subtree(sk: Skeleton, root: int) -> np.ndarray:
    inside = np.zeros(len(sk.bodies), bool)
    inside[root] = True
    for step in sk.steps:  # parents come before children
        if inside[step.parent]:
            inside[step.child] = True
    return inside


def joint_reactions(model: OsimModel, paths: MusclePaths, motion: BodyMotion, q: np.ndarray, time: np.ndarray,
                    muscle_tension: np.ndarray, actuators: ActuatorSet, controls: np.ndarray,
                    loads: ExternalLoads | None = None, joints: tuple[str, ...] | None = None) -> JointReactions:
    """Reaction loads of ``joints`` (default: every joint whose parent is not ground) for muscle tensions (T, M)
    and ideal-actuator ``controls`` (T, K) in the order of ``actuators.ideal``.  Coordinate actuators, being
    generalised forces without a unique spatial load, are left out of the reactions."""
    sk = paths.skeleton
    T, B = motion.com.shape[:2]
    f_inertial, n_inertial = inertial_wrenches(model, motion)
    # every load other than the joint reactions, as resultants about the ground origin per body
    force = f_inertial.copy()
    moment = n_inertial + np.cross(motion.com, f_inertial)
    f_muscle, m_muscle = muscle_point_forces(paths, q, muscle_tension)
    force -= f_muscle
    moment -= m_muscle
    if loads is not None:
        for e, b in enumerate(loads.body):
            force[:, b] -= loads.force[:, e]
            moment[:, b] -= np.cross(loads.point[:, e], loads.force[:, e]) + loads.torque[:, e]
    for k, a in enumerate(actuators.ideal):
        if a.kind == "CoordinateActuator":
            continue
        b = sk.bodies.index(a.body)
        R = motion.poses.rotation[:, b]
        direction = (np.broadcast_to(a.direction, (T, 3)) if a.force_is_global else R @ a.direction)
        load = (a.optimal_force * controls[:, k])[:, None] * direction / np.linalg.norm(a.direction)
        if a.kind == "PointActuator":
            point = (np.broadcast_to(a.point, (T, 3)) if a.point_is_global
                     else motion.poses.origin[:, b] + R @ a.point)
            force[:, b] -= load
            moment[:, b] -= np.cross(point, load)
        else:
            moment[:, b] -= load
    chosen = [j for j in model.joints if (joints is None and j.parent != sk.bodies[0])
              or (joints is not None and j.name in joints)]
    if joints is not None and len(chosen) != len(joints):
        missing = sorted(set(joints) - {j.name for j in chosen})
        raise ValueError(f"{model.source}: no joints {missing}")
    out_force, out_moment, out_point = (np.empty((T, len(chosen), 3)) for _ in range(3))
    for i, joint in enumerate(chosen):
        child = sk.bodies.index(joint.child)
        inside = _subtree(sk, child)
        R = motion.poses.rotation[:, child]
        point = motion.poses.origin[:, child] + R @ joint.child_frame.translation
        F = force[:, inside].sum(axis=1)
        M = moment[:, inside].sum(axis=1) - np.cross(point, F)
        out_force[:, i] = np.einsum("tji,tj->ti", R, F)
        out_moment[:, i] = np.einsum("tji,tj->ti", R, M)
        out_point[:, i] = joint.child_frame.translation
    return JointReactions(np.asarray(time, float), tuple(j.name for j in chosen), tuple(j.child for j in chosen),
                          out_force, out_moment, out_point)
