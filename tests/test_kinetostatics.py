"""Kinetostatic transmission elements and the 24-DOF model: against Exudyn, power balance, finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from mobilebody.model.kinetostatics import Chain, FrameState, Prismatic, Revolute, RigidLink, Wrench
from mobilebody.model.lowerbody import ExudynLowerBody, kinetostatic_inverse_dynamics, standard_lower_body

X, Y, Z = np.eye(3)


def _random_states(T, seed, n=24, spread=0.6):
    rng = np.random.default_rng(seed)
    return rng.uniform(-spread, spread, (T, n)), rng.normal(size=(T, n)), rng.normal(size=(T, n))


@pytest.mark.exudyn
def test_equals_exudyn_mass_matrix_and_rhs():
    """Q = M(q) q̈ + h(q, q̇) − Q_ext: one forward/backward kinetostatic pass against Exudyn's KinematicTree."""
    body = standard_lower_body(80.0, 1.8)
    q, qd, qdd = _random_states(20, 1)
    q[:, 2] += 1.0
    rng = np.random.default_rng(2)
    loads = {i: Wrench(rng.normal(scale=300, size=(20, 3)), rng.normal(scale=30, size=(20, 3))) for i in (0, 1)}
    exudyn_model = ExudynLowerBody(body)
    for foot_loads in (None, loads):
        ours = kinetostatic_inverse_dynamics(body, q, qd, qdd, foot_loads)
        theirs = exudyn_model.inverse_dynamics(q, qd, qdd, foot_loads)
        np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-9 * np.abs(theirs).max())


def test_inverse_dynamics_equals_the_chains_element_passes():
    """The fast inverse dynamics (each frame's own components, both legs at once) against the chains' element
    passes (Chain.motion / Chain.force over FrameState), unbatched; angles beyond ±π/2 and ±π included."""
    from mobilebody.model.lowerbody import leg_coordinates

    body = standard_lower_body(65.0, 1.65)
    q, qd, qdd = _random_states(40, 7, spread=3.5)
    rng = np.random.default_rng(8)
    loads = {1: Wrench(rng.normal(scale=300, size=(40, 3)), rng.normal(scale=30, size=(40, 3)))}
    pelvis_chain = body.pelvis_chain()
    pelvis_states = pelvis_chain.motion(FrameState.at_rest(40), q[:, :6], qd[:, :6], qdd[:, :6])
    expected, hip = np.zeros((40, 24)), Wrench.zero(40)
    for leg in (0, 1):
        chain, cols = body.leg_chain(leg), leg_coordinates(leg)
        states = chain.motion(pelvis_states[-1], q[:, cols], qd[:, cols], qdd[:, cols])
        tip = Wrench(-loads[leg].f, -loads[leg].tau) if leg in loads else Wrench.zero(40)
        W, expected[:, cols] = chain.force(states, tip)
        hip = hip + Wrench(W.f, W.tau + np.cross(states[0].r - pelvis_states[-1].r, W.f))
    _, expected[:, :6] = pelvis_chain.force(pelvis_states, hip)
    ours = kinetostatic_inverse_dynamics(body, q, qd, qdd, loads)
    np.testing.assert_allclose(ours, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())


def test_virtual_power_of_massless_chains():
    T = 50
    rng = np.random.default_rng(3)
    chain = Chain((RigidLink(np.array([0.1, 0.2, -0.3])), Revolute(Y), Prismatic(X), Revolute(X), Revolute(Z),
                   RigidLink(np.array([0.0, 0.05, -0.4])), Revolute(Y)))
    q, qd, qdd = _random_states(T, 4, n=chain.n_coordinates)
    base = FrameState(np.broadcast_to(np.eye(3), (T, 3, 3)).copy(), rng.normal(size=(T, 3)), rng.normal(size=(T, 3)),
                      rng.normal(size=(T, 3)), rng.normal(size=(T, 3)), rng.normal(size=(T, 3)))
    states = chain.motion(base, q, qd, qdd)
    tip = Wrench(rng.normal(size=(T, 3)), rng.normal(size=(T, 3)))
    W_base, Q = chain.force(states, tip)
    np.testing.assert_allclose(W_base.power(base) + np.einsum("ti,ti->t", Q, qd), tip.power(states[-1]),
                               rtol=1e-12, atol=1e-12)


def test_velocities_and_accelerations_by_finite_differences():
    chain = Chain((Revolute(Y), RigidLink(np.array([0.0, 0.0, -0.4])), Revolute(X), Prismatic(Z),
                   RigidLink(np.array([0.1, 0.0, -0.3]))))
    dt = 1e-4
    t = np.arange(-2, 3) * dt
    coeffs = np.random.default_rng(5).normal(size=(3, chain.n_coordinates))
    q = coeffs[0] + np.outer(t, coeffs[1]) + 0.5 * np.outer(t ** 2, coeffs[2])
    qd = coeffs[1] + np.outer(t, coeffs[2])
    qdd = np.broadcast_to(coeffs[2], q.shape)
    tip = chain.motion(FrameState.at_rest(5), q, qd, qdd)[-1]
    v_fd = (tip.r[3] - tip.r[1]) / (2 * dt)
    a_fd = (tip.r[3] - 2 * tip.r[2] + tip.r[1]) / dt ** 2
    np.testing.assert_allclose(tip.v[2], v_fd, atol=1e-6)
    np.testing.assert_allclose(tip.a[2], a_fd, atol=1e-4)
    Rdot = (tip.R[3] - tip.R[1]) / (2 * dt)
    W = Rdot @ tip.R[2].T
    np.testing.assert_allclose(tip.w[2], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-6)


def test_quiet_standing_residuals():
    """Standing still with the feet carrying the weight under the centre of mass: zero free-joint residuals."""
    body = standard_lower_body(70.0, 1.7)
    T = 3
    q = np.zeros((T, 24))
    q[:, 2] = body.femur_length[0] + body.tibia_length[0] + 0.08
    zeros = np.zeros((T, 24))
    Q_free = kinetostatic_inverse_dynamics(body, q, zeros, zeros)
    weight = 70.0 * 9.81
    assert Q_free[0, 2] == pytest.approx(weight, rel=1e-12)   # no support: the pelvis joint carries the weight
    # feet carry it: the GRF (half each) at a point below the body's centre of mass (x of the CoM)
    from mobilebody.model.kinetostatics import Chain  # noqa: F401  (same model, forward pass for positions)
    com_x = (body.pelvis.mass * body.pelvis.com[0] + 2 * body.thigh[0].mass * body.hip[0][0]
             + 2 * body.shank[0].mass * body.hip[0][0] + 2 * body.foot[0].mass * (body.hip[0][0] + body.foot[0].com[0])) \
        / 70.0
    loads = {}
    for i in (0, 1):
        ankle = np.array([body.hip[i][0], body.hip[i][1], q[0, 2] + body.hip[i][2] - body.femur_length[i] - body.tibia_length[i]])
        cop = np.array([com_x, body.hip[i][1], 0.0])
        F = np.array([0.0, 0.0, weight / 2])
        loads[i] = Wrench(np.tile(F, (T, 1)), np.tile(np.cross(cop - ankle, F), (T, 1)))
    Q = kinetostatic_inverse_dynamics(body, q, zeros, zeros, loads)
    np.testing.assert_allclose(Q[:, :6], 0.0, atol=1e-9)


# ------------------------------------------------------------------------------ chords and loop closure
from mobilebody.model.kinetostatics import (ChordChain, DistanceChord, LoopClosureError,  # noqa: E402
                                            NewtonLoopSolver, solve_cos_sin)


def _polynomial_motion(n, T=5, dt=1e-4, seed=6):
    t = (np.arange(T) - T // 2) * dt
    c = np.random.default_rng(seed).normal(size=(3, n))
    return c[0] + np.outer(t, c[1]) + 0.5 * np.outer(t ** 2, c[2]), c[1] + np.outer(t, c[2]), \
        np.broadcast_to(c[2], (T, n)).copy(), dt


def test_distance_chord_rates_by_finite_differences_and_power():
    chain = Chain((Revolute(Y), RigidLink(np.array([0.0, 0.1, -0.4])), Revolute(X), Prismatic(Z),
                   RigidLink(np.array([0.1, 0.0, -0.3])), Revolute(Z)))
    q, qd, qdd, dt = _polynomial_motion(chain.n_coordinates)
    states = chain.motion(FrameState.at_rest(5), q, qd, qdd)
    chord = DistanceChord(np.array([0.02, 0.05, -0.1]), np.array([0.03, -0.02, 0.04]))
    length, rate, acceleration = chord.motion(states[1], states[-1])
    assert rate[2] == pytest.approx((length[3] - length[1]) / (2 * dt), rel=1e-6)
    assert acceleration[2] == pytest.approx((length[3] - 2 * length[2] + length[1]) / dt ** 2, rel=1e-4)
    F = np.random.default_rng(7).normal(size=5)
    W0, W1 = chord.force(states[1], states[-1], F)
    np.testing.assert_allclose(W0.power(states[1]) + W1.power(states[-1]), F * rate, rtol=1e-12)


def test_chord_chain_sums_lengths_and_carries_one_tension():
    chain = Chain((Revolute(Y), RigidLink(np.array([0.0, 0.0, -0.4])), Revolute(Y), RigidLink(np.array([0, 0, -0.4]))))
    q, qd, qdd, _ = _polynomial_motion(2, seed=8)
    states = chain.motion(FrameState.at_rest(5), q, qd, qdd)
    via = [(0, [0.05, 0, -0.1]), (2, [0.04, 0, 0.05]), (4, [0.03, 0, 0.1])]     # origin, via point, insertion
    muscle = ChordChain(tuple(via))
    length, rate, _ = muscle.motion(states)
    parts = [DistanceChord(np.array(p), np.array(r)).motion(states[i], states[j])
             for (i, p), (j, r) in zip(via[:-1], via[1:])]
    np.testing.assert_allclose(length, parts[0][0] + parts[1][0], rtol=1e-14)
    F = np.full(5, -250.0)                                    # a 250 N muscle tension pulls the ends together
    wrenches = muscle.force(states, F)
    assert set(wrenches) == {0, 2, 4}
    power = sum(W.power(states[i]) for i, W in wrenches.items())
    np.testing.assert_allclose(power, F * rate, rtol=1e-12)


def _two_link_loop():
    """Planar two-link arm (lengths 0.4, 0.3) whose tip stays 0.25 from a fixed point: θ₂ depends on θ₁."""
    arm = Chain((Revolute(Z), RigidLink(np.array([0.4, 0, 0])), Revolute(Z), RigidLink(np.array([0.3, 0, 0]))))
    anchor = np.array([0.45, 0.35, 0.0])
    chord = DistanceChord()

    def constraint(q, x):
        T = q.shape[0]
        coords = np.concatenate([q, x], axis=1)
        tip = arm.motion(FrameState.at_rest(T), coords, np.zeros_like(coords), np.zeros_like(coords))[-1]
        return chord.motion(FrameState.at_rest(T, r=anchor), tip)[0][:, None] - 0.25

    return arm, anchor, constraint


def test_newton_loop_solver_equals_closed_form_and_finite_differences():
    arm, anchor, constraint = _two_link_loop()
    q, qd, qdd, dt = _polynomial_motion(1, seed=9)
    q = 0.3 + 0.1 * q
    qd, qdd = 0.1 * qd, 0.1 * qdd
    solver = NewtonLoopSolver(constraint)
    x, xd, xdd = solver.motion(q, qd, qdd, x0=np.array([1.0]))
    # closed form: u = anchor − elbow; |u − L₂ e(φ)|² = D²  ⇒  uₓ cos φ + u_y sin φ = (|u|² + L₂² − D²) / (2 L₂)
    elbow = 0.4 * np.stack([np.cos(q[:, 0]), np.sin(q[:, 0])], axis=-1)
    u = anchor[:2] - elbow
    phi = solve_cos_sin(u[:, 0], u[:, 1], (np.sum(u ** 2, axis=1) + 0.09 - 0.0625) / 0.6, branch=-1)
    np.testing.assert_allclose(x[:, 0], np.unwrap(phi - q[:, 0]) % (2 * np.pi), atol=1e-10)
    assert xd[2, 0] == pytest.approx((x[3, 0] - x[1, 0]) / (2 * dt), rel=1e-5)
    assert xdd[2, 0] == pytest.approx((x[3, 0] - 2 * x[2, 0] + x[1, 0]) / dt ** 2, rel=1e-2)
    # force transmission: the generalised force on θ₂ mapped to θ₁ does the same power
    Q_x = np.random.default_rng(10).normal(size=(5, 1))
    np.testing.assert_allclose(solver.force(q, x, np.zeros_like(q), Q_x)[:, 0] * qd[:, 0], Q_x[:, 0] * xd[:, 0],
                               rtol=1e-6)


def test_unreachable_loop_names_the_frames():
    with pytest.raises(LoopClosureError, match=r"frames \[1\]"):
        solve_cos_sin(np.array([1.0, 1.0]), np.array([0.0, 0.0]), np.array([0.5, 2.0]))
    _, _, constraint = _two_link_loop()
    far = np.array([[0.3], [np.pi]])       # second frame: the tip cannot come within reach of the anchor
    with pytest.raises(LoopClosureError, match=r"frames \[1\]"):
        NewtonLoopSolver(constraint, max_iterations=15).solve(far, np.array([1.0]))


def test_inverse_dynamics_in_frame_windows_equals_one_pass(monkeypatch):
    """A long trial runs in windows of frames (for the caches): the same numbers as one pass over every frame,
    with the windows' edges inside the trial and external loads on both feet."""
    import mobilebody.model.lowerbody as lowerbody

    body = standard_lower_body(70.0, 1.7)
    rng = np.random.default_rng(5)
    T = 300
    q, qd, qdd = rng.uniform(-0.5, 0.5, (T, 24)), rng.normal(size=(T, 24)), rng.normal(size=(T, 24))
    loads = {i: Wrench(rng.normal(scale=300, size=(T, 3)), rng.normal(scale=30, size=(T, 3))) for i in (0, 1)}
    whole = lowerbody._tree_inverse_dynamics(body, q, qd, qdd, loads)
    monkeypatch.setattr(lowerbody, "ID_WINDOW", 64)
    np.testing.assert_array_equal(kinetostatic_inverse_dynamics(body, q, qd, qdd, loads), whole)
    assert np.abs(whole).max() > 1.0
