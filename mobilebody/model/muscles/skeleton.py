"""The bodies of an OpenSim model placed in ground from its coordinates, vectorised over frames.

A joint's child frame M moves in its parent frame F by the joint's transform axes (OpenSim's CustomJoint):
three rotations about their axes, body-fixed in order (R_FM = R₁ R₂ R₃), then a translation along the three
translation axes of F; each axis's angle or distance is its function of its coordinate.  The child body B sits
in M by its fixed offset, the parent frame F in the parent body by its own.  Poses are rotations (T, B, 3, 3)
from body to ground and origins (T, B, 3) in ground; coordinates are (T, C) in the model's order, radians and
metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...io.osim import OsimFrame, OsimModel
from ..kinetostatics import axis_rotation

__all__ = ["Skeleton", "BodyPoses", "skeleton"]

GROUND = "ground"


def _orientation(frame: OsimFrame) -> np.ndarray:
    """The frame's rotation into its body (OpenSim's X-Y-Z body-fixed ``orientation``)."""
    x, y, z = frame.orientation
    return (axis_rotation(np.array([1.0, 0, 0]), x) @ axis_rotation(np.array([0, 1.0, 0]), y)
            @ axis_rotation(np.array([0, 0, 1.0]), z))


@dataclass(frozen=True)
class BodyPoses:
    """Body frames in ground: ``rotation`` (T, B, 3, 3) body → ground, ``origin`` (T, B, 3); body 0 is ground."""

    bodies: tuple[str, ...]
    rotation: np.ndarray
    origin: np.ndarray

    def index(self, body: str) -> int:
        return self.bodies.index(body)

    def points(self, body_index: np.ndarray, local: np.ndarray) -> np.ndarray:
        """Ground positions (T, P, 3) of points ``local`` ((P, 3) or (T, P, 3), body frames) on ``body_index``."""
        T = self.rotation.shape[0]
        local = np.broadcast_to(local, (T,) + np.shape(local)[-2:])
        out = np.empty(local.shape)
        # one batched product per body rather than a rotation gathered for every point
        for body in np.unique(body_index):
            on = np.flatnonzero(body_index == body)
            out[:, on] = local[:, on] @ np.swapaxes(self.rotation[:, body], 1, 2) + self.origin[:, body, None]
        return out


@dataclass(frozen=True)
class _JointStep:
    parent: int
    child: int
    R_PF: np.ndarray
    t_PF: np.ndarray
    R_MB: np.ndarray  # child body in M
    t_BM_in_M: np.ndarray  # −R_BMᵀ t_BM: the child body's origin in M
    rotations: tuple  # ((axis, coordinate index or -1, function), ) * n
    translations: tuple


@dataclass(frozen=True)
class Skeleton:
    """An OpenSim model's joint tree compiled for :meth:`poses`: joints in parent-before-child order."""

    bodies: tuple[str, ...]
    coordinates: tuple[str, ...]
    steps: tuple[_JointStep, ...]

    def poses(self, q: np.ndarray) -> BodyPoses:
        """Every body's pose in ground for coordinates ``q`` (T, C)."""
        q = np.atleast_2d(np.asarray(q, float))
        T = q.shape[0]
        rotation = np.empty((T, len(self.bodies), 3, 3))
        origin = np.empty((T, len(self.bodies), 3))
        rotation[:, 0] = np.eye(3)
        origin[:, 0] = 0.0
        for step in self.steps:
            R_FM = np.broadcast_to(np.eye(3), (T, 3, 3))
            for axis, coordinate, function in step.rotations:
                R_FM = R_FM @ axis_rotation(axis, function(q[:, coordinate] if coordinate >= 0 else np.zeros(T)))
            p_FM = np.zeros((T, 3))
            for axis, coordinate, function in step.translations:
                p_FM = p_FM + function(q[:, coordinate] if coordinate >= 0 else np.zeros(T))[:, None] * axis
            R_GP, o_GP = rotation[:, step.parent], origin[:, step.parent]
            R_GF = R_GP @ step.R_PF
            rotation[:, step.child] = R_GF @ R_FM @ step.R_MB
            origin[:, step.child] = (o_GP + R_GP @ step.t_PF
                                     + np.einsum("tij,tj->ti", R_GF, p_FM + R_FM @ step.t_BM_in_M))
        return BodyPoses(self.bodies, rotation, origin)

    def jacobians(self, q: np.ndarray) -> tuple[BodyPoses, np.ndarray, np.ndarray]:
        """Poses and, analytically, each body's origin and angular Jacobians ∂o/∂q, ∂θ/∂q (T, B, 3, C): the velocity
        of a point x fixed in body b is Σ_c (∂o_b/∂q_c + ∂θ_b/∂q_c × (x − o_b)) q̇_c.  A joint turns its child about
        the origin of its M frame (with angular velocity Σ_k R₁…R_{k−1} a_k f_k'(q) in F) and slides that origin
        along its translation axes (Σ_k f_k'(q) a_k)."""
        q = np.atleast_2d(np.asarray(q, float))
        T, C = q.shape
        B = len(self.bodies)
        rotation = np.empty((T, B, 3, 3))
        origin = np.empty((T, B, 3))
        rotation[:, 0], origin[:, 0] = np.eye(3), 0.0
        J_origin = np.zeros((T, B, 3, C))
        J_angle = np.zeros((T, B, 3, C))
        zeros = np.zeros(T)
        for step in self.steps:
            R_GP, o_GP = rotation[:, step.parent], origin[:, step.parent]
            R_GF = R_GP @ step.R_PF
            R_FM = np.broadcast_to(np.eye(3), (T, 3, 3))
            w_F = np.zeros((T, 3, C))                                  # M's angular velocity in F per q̇_c
            for axis, coordinate, function in step.rotations:
                x = q[:, coordinate] if coordinate >= 0 else zeros
                if coordinate >= 0:
                    w_F[:, :, coordinate] += (R_FM @ axis) * function.derivative(x)[:, None]
                R_FM = R_FM @ axis_rotation(axis, function(x))
            p_FM = np.zeros((T, 3))
            v_F = np.zeros((T, 3, C))
            for axis, coordinate, function in step.translations:
                x = q[:, coordinate] if coordinate >= 0 else zeros
                p_FM = p_FM + function(x)[:, None] * axis
                if coordinate >= 0:
                    v_F[:, :, coordinate] += function.derivative(x)[:, None] * axis
            o_M = o_GP + R_GP @ step.t_PF + np.einsum("tij,tj->ti", R_GF, p_FM)
            rotation[:, step.child] = R_GF @ R_FM @ step.R_MB
            origin[:, step.child] = o_M + (R_GF @ R_FM) @ step.t_BM_in_M
            o_child = origin[:, step.child]
            w = R_GF @ w_F                                                 # (T, 3, C) in ground
            J_angle[:, step.child] = J_angle[:, step.parent] + w
            J_origin[:, step.child] = (J_origin[:, step.parent]
                                       + np.cross(J_angle[:, step.parent], (o_child - o_GP)[..., None], axis=1)
                                       + np.cross(w, (o_child - o_M)[..., None], axis=1) + R_GF @ v_F)
        return BodyPoses(self.bodies, rotation, origin), J_origin, J_angle


def skeleton(model: OsimModel) -> Skeleton:
    """Compile ``model``'s joints; a body reached by no joint, or by two, is an error naming it."""
    bodies = (GROUND,) + tuple(b.name for b in model.bodies)
    coordinates = model.coordinate_names
    placed = {GROUND}
    pending = list(model.joints)
    steps = []
    while pending:
        ready = [j for j in pending if j.parent in placed]
        if not ready:
            raise ValueError(f"{model.source}: joints {[j.name for j in pending]} do not connect to ground")
        for joint in ready:
            if joint.child in placed:
                raise ValueError(f"{model.source}: body {joint.child!r} is the child of two joints (a closed loop)")
            R_BM = _orientation(joint.child_frame)
            axes = [(a.axis, coordinates.index(a.coordinate) if a.coordinate else -1, a.function) for a in joint.axes]
            steps.append(_JointStep(bodies.index(joint.parent), bodies.index(joint.child),
                                    _orientation(joint.parent_frame), joint.parent_frame.translation,
                                    R_BM.T, -R_BM.T @ joint.child_frame.translation,
                                    tuple(a for a, t in zip(axes, joint.axes) if t.rotation),
                                    tuple(a for a, t in zip(axes, joint.axes) if not t.rotation)))
            placed.add(joint.child)
            pending.remove(joint)
    missing = [b for b in bodies if b not in placed]
    if missing:
        raise ValueError(f"{model.source}: bodies {missing} are attached by no joint")
    return Skeleton(bodies, coordinates, tuple(steps))
