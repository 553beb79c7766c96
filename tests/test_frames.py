"""Frame geometry helpers: identities on random rotations, chord function geometry, unwrapping."""

from __future__ import annotations

import numpy as np
import pytest

from mobilebody.kinematics.frames import (cardan_yxz, cardan_yxz_between, chord, relative, rot_x, rot_y, rot_z,
                                          unwrap_angles)


def test_cardan_round_trip_and_shortcut():
    rng = np.random.default_rng(0)
    y, x, z = rng.uniform(-3, 3, 500), rng.uniform(-1.5, 1.5, 500), rng.uniform(-3, 3, 500)
    R = rot_y(y) @ rot_x(x) @ rot_z(z)
    np.testing.assert_allclose(cardan_yxz(R), np.stack([y, x, z], -1), atol=1e-12)
    A = rot_z(rng.uniform(-3, 3, 500)) @ rot_x(rng.uniform(-3, 3, 500))
    np.testing.assert_allclose(cardan_yxz_between(A, R), cardan_yxz(relative(A, R)), atol=1e-12)


def test_chord_geometry():
    rng = np.random.default_rng(1)
    marker, top, stick = rng.normal(size=(3, 200, 3))
    top = marker + 4 * (top - marker)
    offset = 0.3
    for beta in (0.0, 0.2):
        J = chord(marker, top, stick, offset, beta)
        np.testing.assert_allclose(np.linalg.norm(J - marker, axis=1), offset, rtol=1e-12)
        np.testing.assert_allclose(np.einsum("ti,ti->t", J - marker, J - top), 0.0, atol=1e-12)   # right angle
    plane = np.cross(top - marker, stick - marker)
    np.testing.assert_allclose(np.einsum("ti,ti->t", chord(marker, top, stick, offset) - marker, plane), 0.0,
                               atol=1e-12)                                                        # in the plane


def test_unwrap_with_gaps():
    t = np.linspace(0, 4 * np.pi, 400)
    wrapped = np.angle(np.exp(1j * t))[:, None] * np.ones((1, 3))
    np.testing.assert_allclose(unwrap_angles(wrapped), t[:, None] * np.ones((1, 3)) - 0, atol=1e-9)
    wrapped[100:110, 1] = np.nan
    out = unwrap_angles(wrapped)
    np.testing.assert_allclose(out[~np.isnan(out[:, 1]), 1], t[~np.isnan(wrapped[:, 1])], atol=1e-9)


def test_angle_about_is_the_signed_turn_about_an_axis():
    """A vector turned by a known angle about an axis (Rodrigues, scipy) is that angle away, with the right-hand
    sign; components along the axis and the vectors' lengths do not matter; frames broadcast."""
    from scipy.spatial.transform import Rotation

    from mobilebody.kinematics.frames import angle_about

    rng = np.random.default_rng(7)
    axis = rng.normal(size=(50, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(-3.0, 3.0, 50)
    a = rng.normal(size=(50, 3))
    b = Rotation.from_rotvec(axis * angle[:, None]).apply(a) * rng.uniform(0.5, 2.0, (50, 1)) \
        + axis * rng.normal(size=(50, 1))
    np.testing.assert_allclose(angle_about(a, b, axis), angle, atol=1e-12)
    np.testing.assert_allclose(angle_about(b, a, axis), -angle, atol=1e-12)
    x, y, z = np.eye(3)
    assert float(angle_about(x, y, z)) == pytest.approx(np.pi / 2)
