"""Kinetostatic transmission elements and the 24-DOF model: against Exudyn, power balance, finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from mobilebody.model.kinetostatics import Chain, FrameState, MassElement, Prismatic, Revolute, RigidLink, Wrench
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
