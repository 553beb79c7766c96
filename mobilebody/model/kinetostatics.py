"""MOBILE-style kinetostatic transmission elements (Tändl et al. 2009, §2), vectorised over frames.

A transmission element maps **motion forward** — the state of its input frame (R, r, ω, v, ω̇, a), plus its own
coordinate (β, β̇, β̈) — to the state of its output frame, and **forces backward** — the wrench (f, τ) acting on
the output frame to the wrench on the input frame plus the generalised force Q on its coordinate, by the
transposed Jacobian of the motion map.  Chains compose elements; inverse dynamics of a chain is one forward and
one backward pass (the residual forces of eq. 24).

Everything is in the lab frame; arrays are time first: rotations (T, 3, 3), vectors (T, 3), scalars (T,).
Wrenches are applied at the frame origin (τ about the origin).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["FrameState", "Wrench", "RigidLink", "Revolute", "Prismatic", "MassElement", "Chain", "GRAVITY",
           "axis_rotation"]

GRAVITY = np.array([0.0, 0.0, -9.81])


def axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation about a unit ``axis`` (3,) by ``angle`` (T,) (Rodrigues), (T, 3, 3)."""
    k = np.asarray(axis, dtype=float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    angle = np.asarray(angle, dtype=float)
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


@dataclass(frozen=True)
class FrameState:
    """Pose, velocity and acceleration of a frame (lab components): R (T,3,3), r, w, v, dw, a (T,3)."""

    R: np.ndarray
    r: np.ndarray
    w: np.ndarray
    v: np.ndarray
    dw: np.ndarray
    a: np.ndarray

    @classmethod
    def at_rest(cls, T: int, R=None, r=None, gravity: bool = False) -> FrameState:
        """A resting base frame; with ``gravity=True`` its acceleration is −g (gravity by base acceleration)."""
        z = np.zeros((T, 3))
        R = np.broadcast_to(np.eye(3) if R is None else R, (T, 3, 3)).copy()
        r = z.copy() if r is None else np.broadcast_to(r, (T, 3)).copy()
        a = np.broadcast_to(-GRAVITY, (T, 3)).copy() if gravity else z.copy()
        return cls(R, r, z.copy(), z.copy(), z.copy(), a)


@dataclass(frozen=True)
class Wrench:
    """Force (T, 3) and moment about the frame origin (T, 3), lab components."""

    f: np.ndarray
    tau: np.ndarray

    @classmethod
    def zero(cls, T: int) -> Wrench:
        return cls(np.zeros((T, 3)), np.zeros((T, 3)))

    def __add__(self, other: Wrench) -> Wrench:
        return Wrench(self.f + other.f, self.tau + other.tau)

    def power(self, state: FrameState) -> np.ndarray:
        """⟨W, V⟩ = f·v + τ·ω (T,)."""
        return np.einsum("ti,ti->t", self.f, state.v) + np.einsum("ti,ti->t", self.tau, state.w)


@dataclass(frozen=True)
class RigidLink:
    """A fixed offset ``d`` (and optional fixed rotation) expressed in the input frame (eqs. 4–9).

    Motion: ``R' = R R₀``, ``r' = r + R d``, ``ω' = ω``, ``v' = v + ω × (R d)``, ``ω̇' = ω̇``,
    ``a' = a + ω̇ × (R d) + ω × (ω × (R d))``.  Force: ``f = f'``, ``τ = τ' + (R d) × f'``.
    """

    d: np.ndarray
    R0: np.ndarray = field(default_factory=lambda: np.eye(3))
    n_coordinates = 0

    def motion(self, s: FrameState, q=None) -> FrameState:
        rho = np.einsum("tij,j->ti", s.R, np.asarray(self.d, dtype=float))
        return FrameState(s.R @ self.R0, s.r + rho, s.w, s.v + np.cross(s.w, rho), s.dw,
                          s.a + np.cross(s.dw, rho) + np.cross(s.w, np.cross(s.w, rho)))

    def force(self, s_in: FrameState, s_out: FrameState, W: Wrench, q=None):
        return Wrench(W.f, W.tau + np.cross(s_out.r - s_in.r, W.f)), None


@dataclass(frozen=True)
class Revolute:
    """Rotation about a unit ``axis`` fixed in the input frame by the coordinate β (eqs. 10–13).

    Motion: ``R' = R Rot(axis, β)``, ``u = R axis``, ``ω' = ω + u β̇``, ``ω̇' = ω̇ + u β̈ + ω × u β̇``, origin
    unchanged.  Force: ``Q = u · τ'`` (the transposed Jacobian); the wrench passes through.
    """

    axis: np.ndarray
    n_coordinates = 1

    def motion(self, s: FrameState, q) -> FrameState:
        beta, dbeta, ddbeta = q
        u = np.einsum("tij,j->ti", s.R, np.asarray(self.axis, dtype=float))
        R = s.R @ axis_rotation(self.axis, beta)
        w = s.w + u * dbeta[:, None]
        dw = s.dw + u * ddbeta[:, None] + np.cross(s.w, u) * dbeta[:, None]
        return FrameState(R, s.r, w, s.v, dw, s.a)

    def force(self, s_in: FrameState, s_out: FrameState, W: Wrench, q=None):
        u = np.einsum("tij,j->ti", s_in.R, np.asarray(self.axis, dtype=float))
        return W, np.einsum("ti,ti->t", u, W.tau)


@dataclass(frozen=True)
class Prismatic:
    """Translation along a unit ``axis`` fixed in the input frame by the coordinate β.

    Motion: ``u = R axis``, ``r' = r + u β``, ``v' = v + ω × (u β) + u β̇``,
    ``a' = a + ω̇ × (u β) + ω × (ω × (u β)) + 2 ω × u β̇ + u β̈``.  Force: ``Q = u · f'``; the moment is carried to
    the input origin.
    """

    axis: np.ndarray
    n_coordinates = 1

    def motion(self, s: FrameState, q) -> FrameState:
        beta, dbeta, ddbeta = q
        u = np.einsum("tij,j->ti", s.R, np.asarray(self.axis, dtype=float))
        rho = u * beta[:, None]
        v = s.v + np.cross(s.w, rho) + u * dbeta[:, None]
        a = (s.a + np.cross(s.dw, rho) + np.cross(s.w, np.cross(s.w, rho)) + 2 * np.cross(s.w, u) * dbeta[:, None]
             + u * ddbeta[:, None])
        return FrameState(s.R, s.r + rho, s.w, v, s.dw, a)

    def force(self, s_in: FrameState, s_out: FrameState, W: Wrench, q=None):
        u = np.einsum("tij,j->ti", s_in.R, np.asarray(self.axis, dtype=float))
        return Wrench(W.f, W.tau + np.cross(s_out.r - s_in.r, W.f)), np.einsum("ti,ti->t", u, W.f)


@dataclass(frozen=True)
class MassElement:
    """A rigid mass attached to the frame (eqs. 14–15): mass ``m``, centre ``c`` and inertia ``I`` (about the
    centre) in frame coordinates.  It does not move the frame; in the force pass it adds the wrench the frame must
    supply: ``f = m (a_c − g)``, ``τ = I ω̇ + ω × I ω + (R c) × f`` (lab components, about the origin), with
    ``a_c = a + ω̇ × (R c) + ω × (ω × (R c))``.
    """

    m: float
    c: np.ndarray
    I: np.ndarray
    n_coordinates = 0

    def motion(self, s: FrameState, q=None) -> FrameState:
        return s

    def dalembert(self, s: FrameState, gravity: np.ndarray = GRAVITY) -> Wrench:
        rho = np.einsum("tij,j->ti", s.R, np.asarray(self.c, dtype=float))
        a_c = s.a + np.cross(s.dw, rho) + np.cross(s.w, np.cross(s.w, rho))
        f = self.m * (a_c - gravity)
        I_lab = s.R @ np.asarray(self.I, dtype=float) @ np.swapaxes(s.R, 1, 2)
        Iw = np.einsum("tij,tj->ti", I_lab, s.w)
        tau = np.einsum("tij,tj->ti", I_lab, s.dw) + np.cross(s.w, Iw) + np.cross(rho, f)
        return Wrench(f, tau)

    def force(self, s_in: FrameState, s_out: FrameState, W: Wrench, q=None, gravity: np.ndarray = GRAVITY):
        return W + self.dalembert(s_in, gravity), None


@dataclass(frozen=True)
class Chain:
    """A serial chain of elements; coordinates are consumed in order by the elements that have one."""

    elements: tuple

    @property
    def n_coordinates(self) -> int:
        return sum(e.n_coordinates for e in self.elements)

    def motion(self, base: FrameState, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> list[FrameState]:
        """All frame states from the base to the tip (len(elements) + 1); ``q`` etc. are (T, n)."""
        states = [base]
        k = 0
        for e in self.elements:
            if e.n_coordinates:
                states.append(e.motion(states[-1], (q[:, k], qd[:, k], qdd[:, k])))
                k += 1
            else:
                states.append(e.motion(states[-1]))
        return states

    def force(self, states: list[FrameState], tip: Wrench, gravity: np.ndarray = GRAVITY,
              external: dict | None = None) -> tuple[Wrench, np.ndarray]:
        """Backward pass: the wrench the base must supply and the generalised forces Q (T, n).

        ``tip`` acts on the tip frame's origin as a *load the chain must balance* (e.g. minus an external force);
        ``external`` maps an element index to an additional such wrench at that element's output frame.
        """
        T = tip.f.shape[0]
        Q = np.zeros((T, self.n_coordinates))
        W = tip
        k = self.n_coordinates
        for index in range(len(self.elements) - 1, -1, -1):
            e = self.elements[index]
            if external and index in external:
                W = W + _shift(external[index], states[index + 1], states[index + 1])
            if isinstance(e, MassElement):
                W, _ = e.force(states[index], states[index + 1], W, gravity=gravity)
            else:
                W, g = e.force(states[index], states[index + 1], W)
                if g is not None:
                    k -= 1
                    Q[:, k] = g
        return W, Q


def _shift(W: Wrench, at: FrameState, to: FrameState) -> Wrench:
    return Wrench(W.f, W.tau + np.cross(at.r - to.r, W.f))
