"""Frame geometry helpers: identities on random rotations, chord function geometry, unwrapping."""

from __future__ import annotations

import numpy as np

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
