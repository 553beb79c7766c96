"""Muscle paths as MOBILE chord chains (Tändl et al. 2009, §2.6, eqs. 16–23): lengths and moment arms.

A muscle's path is a chord chain through its path points (eq. 21: the length is the sum of the chord lengths
between consecutive points, each chord a distance element of eqs. 16–20).  OpenSim's three kinds of point are
kept: fixed points, conditional via points (on the path only while their coordinate lies in a range) and moving
points (their location in the body a function of coordinates, as gait2392's quadriceps insertions follow the
knee angle).  The moment arm of a muscle about a coordinate is r = −∂L/∂q (eq. 23: the chord chain's
generalised force for a unit tension), taken analytically through the whole chain — joints, moving points
and the knee's coupled translations together — over all frames and muscles at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...io.osim import OsimModel
from .skeleton import BodyPoses, Skeleton, skeleton

__all__ = ["MusclePaths", "MuscleGeometry", "muscle_paths", "muscle_geometry"]



@dataclass(frozen=True)
class MusclePaths:
    """All muscles' path points, flattened: point ``p`` belongs to muscle ``muscle[p]`` and body ``body[p]``."""

    skeleton: Skeleton
    muscles: tuple[str, ...]
    body: np.ndarray  # (P,) index into skeleton.bodies
    local: np.ndarray  # (P, 3) location in the body (moving points: unused)
    muscle: np.ndarray  # (P,) muscle index
    start: np.ndarray  # (M,) first point of each muscle
    conditional: tuple  # ((point, coordinate, low, high), )
    moving: tuple  # ((point, ((coordinate or -1, function), ) * 3), )
    spans: np.ndarray  # (M, C) bool: the muscle's length depends on the coordinate

    def points(self, poses: BodyPoses, q: np.ndarray) -> np.ndarray:
        """Ground positions (T, P, 3) of every path point."""
        local = np.broadcast_to(self.local, (q.shape[0],) + self.local.shape).copy()
        for point, functions in self.moving:
            for axis, (coordinate, function) in enumerate(functions):
                local[:, point, axis] = function(q[:, coordinate] if coordinate >= 0 else np.zeros(q.shape[0]))
        return poses.points(self.body, local)

    def active(self, q: np.ndarray) -> np.ndarray:
        """(T, P) bool: which points are on their path (conditional via points inside their range)."""
        on = np.ones((q.shape[0], len(self.body)), bool)
        for point, coordinate, low, high in self.conditional:
            on[:, point] = (q[:, coordinate] >= low) & (q[:, coordinate] <= high)
        return on

    def chords(self, q: np.ndarray, poses: BodyPoses | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The chord chain at coordinates ``q`` (T, C): point positions (T, P, 3), for each point the previous
        active point of its muscle (T, P; clipped to 0 where none) and whether a chord ends at the point (T, P)."""
        q = np.atleast_2d(np.asarray(q, float))
        positions = self.points(self.skeleton.poses(q) if poses is None else poses, q)
        on = self.active(q)
        index = np.arange(len(self.body))
        # each active point's chord runs back to the previous active point of the same muscle
        last_on = np.maximum.accumulate(np.where(on, index, -1), axis=1)
        previous = np.concatenate([np.full((q.shape[0], 1), -1), last_on[:, :-1]], axis=1)
        chord = on & (previous >= self.start[self.muscle])
        return positions, np.maximum(previous, 0), chord

    def lengths(self, q: np.ndarray) -> np.ndarray:
        """Musculotendon lengths (T, M) for coordinates ``q`` (T, C) (eq. 21)."""
        positions, previous, chord = self.chords(q)
        behind = np.take_along_axis(positions, previous[..., None], axis=1)
        chords = np.where(chord, np.linalg.norm(positions - behind, axis=2), 0.0)
        return np.add.reduceat(chords, self.start, axis=1)

    def length_gradients(self, q: np.ndarray, poses: BodyPoses | None = None):
        """∂L/∂p (T, P, 3) of each muscle's length with respect to its points (the unit chord directions: +û at a
        chord's end, −û at its start), the positions (T, P, 3) and the lengths (T, M)."""
        positions, previous, chord = self.chords(q, poses)
        T, P = chord.shape
        along = positions - np.take_along_axis(positions, previous[..., None], axis=1)
        length = np.where(chord, np.linalg.norm(along, axis=2), 0.0)
        gradient = along / np.where(length > 0, length, 1.0)[..., None] * chord[..., None]
        ahead = gradient.copy()
        np.add.at(gradient.reshape(T * P, 3), (np.arange(T)[:, None] * P + previous).ravel(), -ahead.reshape(-1, 3))
        return gradient, positions, np.add.reduceat(length, self.start, axis=1)

    def moment_arms(self, q: np.ndarray) -> np.ndarray:
        """Moment arms −∂L/∂q (T, M, C) (eq. 23); zero for coordinates a muscle does not span."""
        return self.lengths_and_moment_arms(q)[1]

    def lengths_and_moment_arms(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lengths (T, M) and moment arms −∂L/∂q (T, M, C) together.  ∂L/∂q = Σ_p ∂L/∂p · ∂p/∂q with each point's
        Jacobian from its body's (analytic, :meth:`Skeleton.jacobians`), plus, for a moving point, its slide in the
        body (R ∂local/∂q)."""
        q = np.atleast_2d(np.asarray(q, float))
        poses, J_origin, J_angle = self.skeleton.jacobians(q)
        gradient, positions, lengths = self.length_gradients(q, poses)
        moment = np.cross(positions - poses.origin[:, self.body], gradient)
        # the points of each (muscle, body) pair are summed first, then every pair's force and moment meet their
        # body's twist in one batched product (T, M, 6B) @ (T, 6B, C)
        order, starts, pair_muscle, pair_body = self._pairs
        T, C = q.shape
        B = len(self.skeleton.bodies)
        loads = np.zeros((T, len(self.muscles), B, 6))
        loads[:, pair_muscle, pair_body, :3] = np.add.reduceat(gradient[:, order], starts, axis=1)
        loads[:, pair_muscle, pair_body, 3:] = np.add.reduceat(moment[:, order], starts, axis=1)
        twists = np.concatenate([J_origin, J_angle], axis=2).reshape(T, 6 * B, C)
        dL = loads.reshape(T, len(self.muscles), 6 * B) @ twists
        for point, functions in self.moving:
            R = poses.rotation[:, self.body[point]]
            for axis, (coordinate, function) in enumerate(functions):
                if coordinate >= 0:
                    slide = np.einsum("ti,ti->t", gradient[:, point], R[:, :, axis])
                    dL[:, self.muscle[point], coordinate] += slide * function.derivative(q[:, coordinate])
        return lengths, np.where(self.spans, -dL, 0.0)

    @property
    def _pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The points sorted by (muscle, body) pair, where each pair starts, and each pair's muscle and body."""
        key = self.muscle * len(self.skeleton.bodies) + self.body
        order = np.argsort(key, kind="stable")
        _, starts = np.unique(key[order], return_index=True)
        return order, starts, self.muscle[order][starts], self.body[order][starts]


def _subtrees(sk: Skeleton) -> dict[int, set[int]]:
    """For each coordinate, the bodies its joint moves (the child body and everything below it)."""
    children: dict[int, list[int]] = {}
    for step in sk.steps:
        children.setdefault(step.parent, []).append(step.child)

    def below(body: int) -> set[int]:
        out = {body}
        for child in children.get(body, []):
            out |= below(child)
        return out

    moved = {}
    for step in sk.steps:
        for _, coordinate, _ in step.rotations + step.translations:
            if coordinate >= 0:
                moved.setdefault(coordinate, set()).update(below(step.child))
    return moved


def muscle_paths(model: OsimModel, sk: Skeleton | None = None) -> MusclePaths:
    """Compile ``model``'s muscle paths (on ``sk``, compiled from the model if not given)."""
    sk = skeleton(model) if sk is None else sk
    coordinates = sk.coordinates
    body, local, muscle, start, conditional, moving = [], [], [], [], [], []
    spans = np.zeros((len(model.muscles), len(coordinates)), bool)
    moved = _subtrees(sk)
    for m, osim_muscle in enumerate(model.muscles):
        start.append(len(body))
        for point in osim_muscle.points:
            index = len(body)
            body.append(sk.bodies.index(point.body))
            local.append(point.location)
            muscle.append(m)
            if point.kind == "conditional":
                c = coordinates.index(point.coordinate)
                conditional.append((index, c, point.range[0], point.range[1]))
                spans[m, c] = True
            elif point.kind == "moving":
                functions = tuple((coordinates.index(c) if c else -1, f) for c, f in point.moving)
                moving.append((index, functions))
                spans[m, [c for c, _ in functions if c >= 0]] = True
        on = {sk.bodies.index(p.body) for p in osim_muscle.points}
        for c, bodies in moved.items():
            if on & bodies and on - bodies:
                spans[m, c] = True
    return MusclePaths(sk, model.muscle_names, np.array(body), np.array(local, float), np.array(muscle),
                       np.array(start), tuple(conditional), tuple(moving), spans)


@dataclass(frozen=True)
class MuscleGeometry:
    """Musculotendon lengths (T, M, m), lengthening speeds (T, M, m/s) and moment arms (T, M, C, m or 1)."""

    muscles: tuple[str, ...]
    coordinates: tuple[str, ...]
    lengths: np.ndarray
    speeds: np.ndarray
    moment_arms: np.ndarray
    spans: np.ndarray


def muscle_geometry(paths: MusclePaths, q: np.ndarray, qdot: np.ndarray | None = None) -> MuscleGeometry:
    """Lengths, moment arms and — given coordinate speeds ``qdot`` (T, C) — lengthening speeds
    v = ∂L/∂q · q̇ = −Σ r q̇ of every muscle at coordinates ``q`` (T, C)."""
    q = np.atleast_2d(np.asarray(q, float))
    lengths, arms = paths.lengths_and_moment_arms(q)
    speeds = (-np.einsum("tmc,tc->tm", arms, np.asarray(qdot, float)) if qdot is not None
              else np.full((q.shape[0], len(paths.muscles)), np.nan))
    return MuscleGeometry(paths.muscles, paths.skeleton.coordinates, lengths, speeds, arms, paths.spans)
