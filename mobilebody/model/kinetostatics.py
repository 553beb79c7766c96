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

from ..constants import GRAVITY
from ..errors import LoopClosureError

__all__ = ["FrameState", "Wrench", "RigidLink", "Revolute", "Prismatic", "MassElement", "Chain", "GRAVITY", "cross",
           "axis_rotation", "DistanceChord", "ChordChain", "NewtonLoopSolver", "solve_cos_sin", "LoopClosureError"]



def _principal(axis) -> int:
    """The index of a coordinate axis ``axis`` is (unit x, y or z), else −1."""
    k = np.asarray(axis, dtype=float)
    for i in range(3):
        if k[i] == 1.0 and np.count_nonzero(k) == 1:
            return i
    return -1


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis (length 3) by components: the hot paths' cross product, without ``np.cross``'s
    per-call argument handling (which dominates at the chains' array sizes)."""
    a1, a2, a3 = a[..., 0], a[..., 1], a[..., 2]
    b1, b2, b3 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a2 * b3 - a3 * b2
    out[..., 1] = a3 * b1 - a1 * b3
    out[..., 2] = a1 * b2 - a2 * b1
    return out


def axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation about a unit ``axis`` (3,) by ``angle`` (T,) (Rodrigues), (T, 3, 3)."""
    angle = np.asarray(angle, dtype=float)
    i = _principal(axis)
    if i >= 0:
        # about a coordinate axis: the five non-trivial entries written directly
        j, k = (i + 1) % 3, (i + 2) % 3
        s, c = np.sin(angle), np.cos(angle)
        R = np.zeros(angle.shape + (3, 3))
        R[..., i, i] = 1.0
        R[..., j, j] = c
        R[..., k, k] = c
        R[..., j, k] = -s
        R[..., k, j] = s
        return R
    k = np.asarray(axis, dtype=float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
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
        # an offset without a turn (the chains' usual case) keeps the frame's rotation as it is
        R = s.R if np.array_equal(self.R0, np.eye(3)) else s.R @ self.R0
        return FrameState(R, s.r + rho, s.w, s.v + cross(s.w, rho), s.dw,
                          s.a + cross(s.dw, rho) + cross(s.w, cross(s.w, rho)))

    def force(self, s_in: FrameState, s_out: FrameState, W: Wrench, q=None):
        return Wrench(W.f, W.tau + cross(s_out.r - s_in.r, W.f)), None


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
        i = _principal(self.axis)
        if i >= 0:
            # about a coordinate axis: u is a column of R, and R' turns the other two columns into each other
            j, k = (i + 1) % 3, (i + 2) % 3
            u = s.R[:, :, i]
            c, sn = np.cos(beta)[:, None], np.sin(beta)[:, None]
            Rj, Rk = s.R[:, :, j], s.R[:, :, k]
            R = np.empty_like(s.R)
            R[:, :, i] = u
            np.multiply(c, Rj, out=R[:, :, j])
            R[:, :, j] += sn * Rk
            np.multiply(c, Rk, out=R[:, :, k])
            R[:, :, k] -= sn * Rj
        else:
            u = np.einsum("tij,j->ti", s.R, np.asarray(self.axis, dtype=float))
            R = s.R @ axis_rotation(self.axis, beta)
        w = s.w + u * dbeta[:, None]
        dw = s.dw + u * ddbeta[:, None] + cross(s.w, u) * dbeta[:, None]
        return FrameState(R, s.r, w, s.v, dw, s.a)

    def force(self, s_in: FrameState, s_out: FrameState, W: Wrench, q=None):
        i = _principal(self.axis)
        u = s_in.R[:, :, i] if i >= 0 else np.einsum("tij,j->ti", s_in.R, np.asarray(self.axis, dtype=float))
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
        v = s.v + cross(s.w, rho) + u * dbeta[:, None]
        a = (s.a + cross(s.dw, rho) + cross(s.w, cross(s.w, rho)) + 2 * cross(s.w, u) * dbeta[:, None]
             + u * ddbeta[:, None])
        return FrameState(s.R, s.r + rho, s.w, v, s.dw, a)

    def force(self, s_in: FrameState, s_out: FrameState, W: Wrench, q=None):
        u = np.einsum("tij,j->ti", s_in.R, np.asarray(self.axis, dtype=float))
        return Wrench(W.f, W.tau + cross(s_out.r - s_in.r, W.f)), np.einsum("ti,ti->t", u, W.f)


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
        a_c = s.a + cross(s.dw, rho) + cross(s.w, cross(s.w, rho))
        f = self.m * (a_c - gravity)
        I = np.asarray(self.I, dtype=float)
        if np.count_nonzero(I - np.diag(np.diagonal(I))) == 0:
            # principal axes: I ω = R (I_d ∘ Rᵀ ω), without forming R I Rᵀ for every frame
            principal = np.diagonal(I)
            Iw = np.einsum("tij,tj->ti", s.R, principal * np.einsum("tji,tj->ti", s.R, s.w))
            Idw = np.einsum("tij,tj->ti", s.R, principal * np.einsum("tji,tj->ti", s.R, s.dw))
        else:
            I_lab = s.R @ I @ np.swapaxes(s.R, 1, 2)
            Iw, Idw = np.einsum("tij,tj->ti", I_lab, s.w), np.einsum("tij,tj->ti", I_lab, s.dw)
        tau = Idw + cross(s.w, Iw) + cross(rho, f)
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
    return Wrench(W.f, W.tau + cross(at.r - to.r, W.f))


# ------------------------------------------------------------------------------------------ measurement chords
def _point(s: FrameState, p: np.ndarray):
    """Lab position, velocity and acceleration of a point ``p`` fixed in the frame, and its lever ``R p``."""
    rho = np.einsum("tij,j->ti", s.R, np.asarray(p, dtype=float))
    return (s.r + rho, s.v + cross(s.w, rho), s.a + cross(s.dw, rho) + cross(s.w, cross(s.w, rho)),
            rho)


@dataclass(frozen=True)
class DistanceChord:
    """Linear distance between a point ``p0`` of frame K₀ and ``p1`` of K₁ (frame coordinates; default the
    origins), eqs. 16–19.

    Motion: ``ℓ = |d|``, ``d = r₁' − r₀'``, ``ℓ̇ = e · ḋ`` (the Jacobian ``J_φ`` of eq. 17, ``e = d/ℓ``),
    ``ℓ̈ = e · d̈ + (|ḋ|² − ℓ̇²)/ℓ`` (eq. 18).  Force: ``J_φᵀ F`` (eq. 19) — the wrenches on K₀ and K₁ (at their
    origins) whose power equals ``F ℓ̇``; a muscle or spring of tension T pulls the ends together, i.e. F = −T.
    """

    p0: np.ndarray = field(default_factory=lambda: np.zeros(3))
    p1: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def motion(self, s0: FrameState, s1: FrameState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r0, v0, a0, _ = _point(s0, self.p0)
        r1, v1, a1, _ = _point(s1, self.p1)
        d, dd, ddd = r1 - r0, v1 - v0, a1 - a0
        length = np.linalg.norm(d, axis=1)
        if not (length > 0).all():
            raise LoopClosureError(f"distance chord of zero length at frames {np.flatnonzero(~(length > 0))[:5]}")
        e = d / length[:, None]
        rate = np.einsum("ti,ti->t", e, dd)
        acceleration = np.einsum("ti,ti->t", e, ddd) + (np.einsum("ti,ti->t", dd, dd) - rate ** 2) / length
        return length, rate, acceleration

    def force(self, s0: FrameState, s1: FrameState, F: np.ndarray) -> tuple[Wrench, Wrench]:
        r0, _, _, rho0 = _point(s0, self.p0)
        r1, _, _, rho1 = _point(s1, self.p1)
        e = (r1 - r0) / np.linalg.norm(r1 - r0, axis=1)[:, None]
        f1 = e * np.asarray(F, dtype=float)[:, None]
        return Wrench(-f1, cross(rho0, -f1)), Wrench(f1, cross(rho1, f1))


@dataclass(frozen=True)
class ChordChain:
    """A polygon of linear chords through ``points`` — (frame index, point in that frame) from origin over via
    points to insertion — a muscle path with frictionless via points (eqs. 20–23).

    Motion: ``ℓ = Σ ℓᵢ`` with ``J_φ = [1, …, 1]``; force: every chord carries the same ``F`` (``Q = J_φᵀ F``), so
    the wrenches on the frames are the sums of the chords' eq. 19 wrenches.
    """

    points: tuple

    def _chords(self):
        for (i, p), (j, q) in zip(self.points[:-1], self.points[1:]):
            yield i, j, DistanceChord(np.asarray(p, float), np.asarray(q, float))

    def motion(self, states: list[FrameState]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        parts = [chord.motion(states[i], states[j]) for i, j, chord in self._chords()]
        return tuple(sum(part[k] for part in parts) for k in range(3))

    def force(self, states: list[FrameState], F: np.ndarray) -> dict[int, Wrench]:
        """Wrench on each frame index the chain touches."""
        out: dict[int, Wrench] = {}
        for i, j, chord in self._chords():
            W0, W1 = chord.force(states[i], states[j], F)
            out[i] = out[i] + W0 if i in out else W0
            out[j] = out[j] + W1 if j in out else W1
        return out


# -------------------------------------------------------------------------------------------- loop closure
def solve_cos_sin(a: np.ndarray, b: np.ndarray, c: np.ndarray, branch: int = 1) -> np.ndarray:
    """Closed-form solver of the scalar closure ``a cos β + b sin β = c`` for β (T,) — the typical equation of a
    distance or planar condition with one unknown revolute angle (paper §2.7); ``branch`` ±1 picks the solution
    ``β = atan2(b, a) ± acos(c / √(a² + b²))``."""
    a, b, c = (np.asarray(x, dtype=float) for x in (a, b, c))
    radius = np.hypot(a, b)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = c / radius
    bad = ~(np.abs(ratio) <= 1.0)
    if bad.any():
        raise LoopClosureError(f"closure a cos β + b sin β = c has no real solution at frames "
                               f"{np.flatnonzero(bad)[:5].tolist()} (|c| > √(a² + b²))")
    return np.arctan2(b, a) + branch * np.arccos(ratio)


class NewtonLoopSolver:
    """Iterative (Newton) solver for dependent coordinates ``x`` (T, m) of a closed loop, ``g(q, x) = 0`` with
    ``g`` vectorised over frames ((T, n), (T, m) → (T, m)); Jacobians by central differences.

    It behaves as a transmission element (paper §2.7): motion ``x, ẋ = B q̇, ẍ = B q̈ + Ḃ q̇`` with
    ``B = −G_x⁻¹ G_q``, and force ``Q_q + Bᵀ Q_x`` (the load on the dependent coordinates mapped to the
    independent ones).
    """

    def __init__(self, constraint, tol: float = 1e-12, max_iterations: int = 30, step: float = 1e-6,
                 max_step: np.ndarray | None = None):
        self.g, self.tol, self.max_iterations, self.h = constraint, tol, max_iterations, step
        self.max_step = None if max_step is None else np.asarray(max_step, dtype=float)   # per coordinate

    def _jacobian(self, q, x, wrt_x: bool):
        """Central differences, all 2n displaced copies of the frames in one call of ``g`` (its cost on a few
        hundred frames is mostly per call)."""
        n = x.shape[1] if wrt_x else q.shape[1]
        delta = np.zeros((2 * n, 1, n))
        delta[0::2, 0], delta[1::2, 0] = self.h * np.eye(n), -self.h * np.eye(n)
        T = len(q)
        if wrt_x:
            value = self.g(np.tile(q, (2 * n, 1)), (x + delta).reshape(2 * n * T, -1))
        else:
            value = self.g((q + delta).reshape(2 * n * T, -1), np.tile(x, (2 * n, 1)))
        value = value.reshape(n, 2, T, -1)
        return ((value[:, 0] - value[:, 1]) / (2 * self.h)).transpose(1, 2, 0)

    def solve(self, q: np.ndarray, x0: np.ndarray, strict: bool = True) -> np.ndarray:
        """All frames at once; each frame stops updating when its residual is below ``tol``.  Frames that do not
        converge raise :class:`LoopClosureError` (``strict``) or come back as NaN."""
        x = np.array(np.broadcast_to(x0, (q.shape[0], np.shape(x0)[-1])), dtype=float)
        residual = self.g(q, x)
        for _ in range(self.max_iterations):
            active = np.abs(residual).max(axis=1) > self.tol
            if not active.any():
                return x
            G = self._jacobian(q[active], x[active], True)
            try:
                step = np.linalg.solve(G, residual[active][..., None])[..., 0]
            except np.linalg.LinAlgError:        # a singular frame (e.g. a lost contact): least-norm step
                step = np.einsum("tij,tj->ti", np.linalg.pinv(G), residual[active])
            if self.max_step is not None:        # damped: no frame jumps further than max_step per iteration
                step *= np.minimum(1.0, np.min(self.max_step / np.maximum(np.abs(step), 1e-300), axis=1))[:, None]
            x[active] -= step
            residual = self.g(q, x)
        failed = np.flatnonzero(~(np.abs(residual).max(axis=1) <= self.tol))
        if failed.size and not strict:
            x[failed] = np.nan
        elif failed.size:
            raise LoopClosureError(f"loop closure did not converge in {self.max_iterations} Newton steps at frames "
                                   f"{failed[:5].tolist()} (residual {np.abs(residual[failed]).max():.2e})")
        return x

    def velocity_map(self, q: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``B = −G_x⁻¹ G_q`` (T, m, n)."""
        return -np.linalg.solve(self._jacobian(q, x, True), self._jacobian(q, x, False))

    def motion(self, q, qd, qdd, x0):
        x = self.solve(q, x0)
        B = self.velocity_map(q, x)
        xd = np.einsum("tij,tj->ti", B, qd)
        h = 1e-5      # Ḃ q̇ by a central difference along the motion
        B_plus = self.velocity_map(q + h * qd, self.solve(q + h * qd, x + h * xd))
        B_minus = self.velocity_map(q - h * qd, self.solve(q - h * qd, x - h * xd))
        xdd = np.einsum("tij,tj->ti", B, qdd) + np.einsum("tij,tj->ti", (B_plus - B_minus) / (2 * h), qd)
        return x, xd, xdd

    def force(self, q, x, Q_q, Q_x):
        return Q_q + np.einsum("tji,tj->ti", self.velocity_map(q, x), Q_x)
