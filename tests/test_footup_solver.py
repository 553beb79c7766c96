"""The MobileBody closure fit's own solver (issue 30): Gauss–Newton on the analytic twist derivative, the femur
length projected out, against the ``scipy.optimize.least_squares`` fit it replaced (kept here as the reference);
the axis geometry it shares with :func:`knee_ankle_axis`.  Timings live in ``bench/bench_footup.py``."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import least_squares

from mobilebody.kinematics.conventions import MIRROR
from mobilebody.kinematics.footup import (
    _axis_and_derivative,
    _axis_geometry,
    _close_leg,
    _cross,
    _twist_basis,
    _twisted_axis,
    knee_ankle_axis,
)
from mobilebody.kinematics.frames import unit
from mobilebody.synthetic import generate

# --- the reference: the implementation before issue 30, verbatim but for names ---


def reference_knee_ankle_axis(knee_marker, ankle_marker, heel, toe, d_knee, d_ankle, side, twist=0.0):
    mirror = MIRROR[side]
    chord = knee_marker - ankle_marker
    d = np.linalg.norm(chord, axis=-1)
    u_tibma = chord / d[:, None]
    u_foot = unit(toe - heel)
    normal = np.cross(u_tibma, u_foot)
    sine = np.linalg.norm(normal, axis=-1)
    singular = ~(sine > 0.1)
    n = mirror * normal / np.where(singular, np.nan, sine)[:, None]
    if twist:
        n = np.cos(twist) * n + np.sin(twist) * np.cross(u_tibma, n)
    sin_alpha = np.clip((d_knee - d_ankle) / d, -1.0, 1.0)
    e2 = np.cross(u_foot, n)
    projection = np.einsum("ti,ti->t", e2, u_tibma)
    e2 = e2 * np.where(projection < 0, -1.0, 1.0)[:, None]
    sin_beta = np.clip(sin_alpha / np.abs(projection), -1.0, 1.0)
    u = np.sqrt(1 - sin_beta ** 2)[:, None] * n + sin_beta[:, None] * e2
    return u, knee_marker - d_knee * u, ankle_marker - d_ankle * u, singular


def reference_close_leg(markers, hip, d_knee, d_ankle, side, twist, length, fixed_length):
    def residual(q):
        u, knee, _, _ = reference_knee_ankle_axis(*markers, d_knee, d_ankle, side, q[1])
        r = hip - knee
        return np.concatenate([np.linalg.norm(r, axis=1) - (length if fixed_length else q[0]),
                               np.einsum("ti,ti->t", r, u)])

    turn = np.radians(40.0)
    lower, upper = [0.2, -turn], [0.7, turn]
    if fixed_length:
        lower[0], upper[0] = length - 1e-9, length + 1e-9
    start = np.clip([length, twist], np.add(lower, 1e-12), np.subtract(upper, 1e-12))
    fit = least_squares(residual, start, bounds=(lower, upper), x_scale=np.array([0.01, 0.1]))
    return float(fit.x[0]), float(fit.x[1])


# --- the data: synthetic legs, the true hip centres as the closure's target ---


def leg(seed, side):
    """(markers KNE, ANK, HEE, TOE, hip, d_knee, d_ankle) on the frames with an axis, as the fit hands them over."""
    session = generate(seed, strides=4)
    walk, subject, i = session.walk, session.subject, "LR".index(side)
    markers = [walk.marker(side + name) for name in ("KNE", "ANK", "HEE", "TOE")]
    d_knee = subject.knee_width[i] / 2 + subject.marker_radius
    d_ankle = subject.ankle_width[i] / 2 + subject.marker_radius
    hip = session.truth[side + "HJC"]
    _, knee, _, singular = knee_ankle_axis(*markers, d_knee, d_ankle, side)
    good = ~singular & np.isfinite(knee).all(axis=1) & np.isfinite(hip).all(axis=1)
    return tuple(m[good] for m in markers), hip[good], d_knee, d_ankle


def test_cross_is_numpys_to_the_last_bit():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(500, 3)), rng.normal(size=(500, 3))
    np.testing.assert_array_equal(_cross(a, b), np.cross(a, b))
    np.testing.assert_array_equal(_cross(a, b[0]), np.cross(a, b[0]))


@pytest.mark.parametrize("twist", [0.0, 0.25, -0.6])
def test_knee_ankle_axis_is_the_reference_to_the_last_bit(twist):
    markers, _, d_knee, d_ankle = leg(0, "L")
    for ours, theirs in zip(knee_ankle_axis(*markers, d_knee, d_ankle, "L", twist),
                            reference_knee_ankle_axis(*markers, d_knee, d_ankle, "L", twist)):
        np.testing.assert_array_equal(ours, theirs)


@pytest.mark.parametrize("side", ["L", "R"])
def test_axis_derivative_in_the_twist(side):
    markers, _, d_knee, d_ankle = leg(3, side)
    geometry = _axis_geometry(*markers, d_knee, d_ankle, side)
    basis = _twist_basis(geometry)
    for twist in (0.0, 0.3, -0.5):
        u, du = _axis_and_derivative(basis, twist)
        np.testing.assert_allclose(u.T, _twisted_axis(geometry, twist), rtol=0, atol=1e-14)
        h = 1e-6
        central = (_twisted_axis(geometry, twist + h) - _twisted_axis(geometry, twist - h)) / (2 * h)
        np.testing.assert_allclose(du.T, central, rtol=0, atol=1e-8)


@pytest.mark.parametrize("seed, side", [(0, "L"), (0, "R"), (3, "L"), (5, "R")])
@pytest.mark.parametrize("fixed_length", [False, True])
def test_closure_equals_the_least_squares_reference(seed, side, fixed_length):
    """Same femur length and twist as scipy's trust-region fit, to far below what a joint angle shows (1e-6 rad
    is 6e-5 deg), from the fit's first start (no twist) and from a twisted one."""
    markers, hip, d_knee, d_ankle = leg(seed, side)
    for start in (0.0, np.radians(-25.0)):
        ours = _close_leg(markers, hip, d_knee, d_ankle, side, start, 0.42, fixed_length)
        theirs = reference_close_leg(markers, hip, d_knee, d_ankle, side, start, 0.42, fixed_length)
        assert abs(ours[1] - theirs[1]) < 1e-6, (ours, theirs)
        assert abs(ours[0] - theirs[0]) < (2e-9 if fixed_length else 1e-7), (ours, theirs)


def test_closure_is_a_stationary_point_of_the_sum_of_squares():
    markers, hip, d_knee, d_ankle = leg(0, "R")
    length, twist = _close_leg(markers, hip, d_knee, d_ankle, "R", 0.0, 0.42, False)

    def cost(length, twist):
        u, knee, _, _ = knee_ankle_axis(*markers, d_knee, d_ankle, "R", twist)
        r = hip - knee
        return np.sum((np.linalg.norm(r, axis=1) - length) ** 2) + np.sum(np.einsum("ti,ti->t", r, u) ** 2)

    best = cost(length, twist)
    for d_length, d_twist in ((1e-4, 0), (-1e-4, 0), (0, 1e-4), (0, -1e-4)):
        assert cost(length + d_length, twist + d_twist) > best


def test_the_model_does_not_import_scipy_optimize():
    code = "import sys, mobilebody.kinematics.footup; print('scipy.optimize' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"
