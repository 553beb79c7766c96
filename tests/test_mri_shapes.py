"""Superquadric, ellipse and axis fits (mobilebody.mri.shapes) against known analytic shapes with seeded noise."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mobilebody.errors import MobileBodyError
from mobilebody.mri.fitting import _perpendicular_basis, fit_sphere
from mobilebody.mri.shapes import (
    fit_ellipse,
    fit_ellipse_3d,
    fit_superquadric,
    principal_axis,
    shaft_axis,
    superquadric_distance,
    superquadric_surface,
)

MM = 1e-3


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two lines (sign ignored), degrees."""
    return float(np.degrees(np.arccos(min(abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b), 1.0))))


def _signed_power(base, exponent):
    return np.sign(base) * np.abs(base) ** exponent


def _ellipsoid(rng, centre, rotation, axes, n, noise):
    """Points on an ellipsoid: random directions scaled onto the surface x²/a² + y²/b² + z²/c² = 1."""
    d = rng.normal(size=(n, 3))
    local = d / np.sqrt(((d / axes) ** 2).sum(axis=1))[:, None]
    return centre + local @ rotation.T + rng.normal(scale=noise, size=local.shape)


def _superquadric_points(rng, centre, rotation, axes, eps1, eps2, n, noise):
    """Points of the signed-power parametrisation at uniform (η, ω) – dense at the edges of box-like shapes."""
    eta, omega = rng.uniform(-np.pi / 2, np.pi / 2, n), rng.uniform(-np.pi, np.pi, n)
    ce = _signed_power(np.cos(eta), eps1)
    local = np.column_stack([axes[0] * ce * _signed_power(np.cos(omega), eps2),
                             axes[1] * ce * _signed_power(np.sin(omega), eps2),
                             axes[2] * _signed_power(np.sin(eta), eps1)])
    return centre + local @ rotation.T + rng.normal(scale=noise, size=local.shape)


def _cap(rng, centre, radius, n, noise, fraction):
    """A spherical cap covering ``fraction`` of the sphere's area (z > 1 − 2 fraction), as a femoral head."""
    v = rng.normal(size=(4 * n, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    v = v[v[:, 2] > 1.0 - 2.0 * fraction][:n]
    return centre + radius * v + rng.normal(scale=noise, size=v.shape)


# ------------------------------------------------------------------------------------------------------ superquadric

def test_superquadric_recovers_a_rotated_noisy_ellipsoid():
    rng = np.random.default_rng(10)
    rotation = Rotation.from_euler("xyz", [20, -35, 50], degrees=True).as_matrix()
    centre, axes = np.array([0.10, -0.20, 0.80]), np.array([30.0, 22.0, 15.0]) * MM
    fit = fit_superquadric(_ellipsoid(rng, centre, rotation, axes, 4000, 0.3 * MM))
    assert np.linalg.norm(fit.centre - centre) < 0.2 * MM                  # measured 0.01 mm
    order = np.argsort(fit.semi_axes)[::-1]                                # an ellipsoid's z axis is any of them
    assert np.abs(fit.semi_axes[order] - axes).max() < 0.3 * MM            # measured 0.01 mm
    for k in range(3):
        assert _angle_deg(fit.rotation[:, order[k]], rotation[:, k]) < 2.0  # measured 0.05°
    assert abs(fit.eps1 - 1.0) < 0.05 and abs(fit.eps2 - 1.0) < 0.05
    assert fit.rms == pytest.approx(0.3 * MM, rel=0.2)
    np.testing.assert_allclose(fit.rotation.T @ fit.rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(fit.rotation) == pytest.approx(1.0) and fit.semi_axes[0] >= fit.semi_axes[1]
    assert fit.inliers.mean() > 0.98
    assert np.all(np.abs(fit.centre - centre) < 4 * fit.centre_std + 1e-6)


def test_superquadric_recovers_box_like_exponents():
    rng = np.random.default_rng(11)
    rotation = Rotation.from_euler("zyx", [-40, 25, 70], degrees=True).as_matrix()
    centre, axes = np.array([0.05, 0.10, -0.30]), np.array([20.0, 15.0, 10.0]) * MM
    for eps1, eps2 in [(0.3, 0.3), (0.3, 0.7)]:
        fit = fit_superquadric(_superquadric_points(rng, centre, rotation, axes, eps1, eps2, 2500, 0.3 * MM))
        assert abs(fit.eps1 - eps1) < 0.1 and abs(fit.eps2 - eps2) < 0.1      # measured < 0.01
        assert np.linalg.norm(fit.centre - centre) < 0.2 * MM
        if eps1 != eps2:                                                      # then the z axis is determined
            assert _angle_deg(fit.rotation[:, 2], rotation[:, 2]) < 2.0
            np.testing.assert_allclose(fit.semi_axes, axes, atol=0.3 * MM)


def test_superquadric_on_a_femoral_head_cap_with_outliers():
    rng = np.random.default_rng(12)
    centre, radius = np.array([0.10, -0.05, 0.90]), 24.0 * MM
    cap = _cap(rng, centre, radius, 1500, 0.3 * MM, 0.65)
    leaks = centre + rng.uniform(-0.05, 0.05, size=(150, 3))                 # 10 % segmentation leaks
    fit = fit_superquadric(np.vstack([cap, leaks]))
    assert np.linalg.norm(fit.centre - centre) < 0.5 * MM                    # measured 0.03 mm
    np.testing.assert_allclose(fit.semi_axes, radius, atol=0.5 * MM)
    assert abs(fit.eps1 - 1.0) < 0.1 and abs(fit.eps2 - 1.0) < 0.1
    assert fit.inliers[:1500].mean() > 0.97 and fit.inliers[1500:].mean() < 0.1
    # a hemisphere leaves ε1 and the semi-axis along the opening free; fixed exponents (an ellipsoid) hold
    half = np.vstack([_cap(rng, centre, radius, 1500, 0.3 * MM, 0.5), leaks])
    assert np.linalg.norm(fit_superquadric(half, eps=(1.0, 1.0)).centre - centre) < 0.5 * MM


def test_superquadric_on_a_sphere_agrees_with_fit_sphere():
    rng = np.random.default_rng(13)
    centre, radius = np.array([-0.02, 0.30, 0.45]), 22.0 * MM
    points = _cap(rng, centre, radius, 2000, 0.5 * MM, 1.0)
    superquadric, sphere = fit_superquadric(points), fit_sphere(points)
    assert np.linalg.norm(superquadric.centre - sphere.centre) < 0.1 * MM     # measured 0.001 mm
    np.testing.assert_allclose(superquadric.semi_axes, sphere.radius, atol=0.3 * MM)
    # exact points: every residual vanishes
    exact = fit_superquadric(_cap(rng, centre, radius, 200, 0.0, 1.0), robust=False)
    np.testing.assert_allclose(exact.centre, centre, atol=1e-9)
    np.testing.assert_allclose(exact.semi_axes, radius, atol=1e-9)
    assert exact.rms < 1e-10


def test_superquadric_surface_lies_on_the_fit():
    rng = np.random.default_rng(14)
    rotation = Rotation.from_euler("xyz", [10, 80, -30], degrees=True).as_matrix()
    centre, axes = np.array([0.0, 0.1, 0.2]), np.array([20.0, 15.0, 10.0]) * MM
    fit = fit_superquadric(_superquadric_points(rng, centre, rotation, axes, 0.5, 1.3, 1500, 0.2 * MM))
    X, Y, Z = superquadric_surface(fit, n=25)
    assert X.shape == Y.shape == Z.shape == (25, 25)
    surface = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    assert np.abs(superquadric_distance(fit, surface)).max() < 1e-12        # F = 1 on the parametrised surface
    local = (surface - fit.centre) @ fit.rotation / fit.semi_axes
    a, b = fit.eps1, fit.eps2
    inside_outside = (np.abs(local[:, 0]) ** (2 / b) + np.abs(local[:, 1]) ** (2 / b)) ** (b / a) \
        + np.abs(local[:, 2]) ** (2 / a)
    np.testing.assert_allclose(inside_outside, 1.0, atol=1e-9)
    # the distance is signed: outside positive, inside negative
    assert superquadric_distance(fit, fit.centre + 1.5 * (surface[:5] - fit.centre)).min() > 0
    assert superquadric_distance(fit, fit.centre + 0.5 * (surface[:5] - fit.centre)).max() < 0


def test_superquadric_bad_input():
    with pytest.raises(MobileBodyError, match="at least 11"):
        fit_superquadric(np.zeros((10, 3)))
    with pytest.raises(MobileBodyError, match="at least 11"):                # non-finite rows are dropped first
        fit_superquadric(np.vstack([np.random.default_rng(0).normal(size=(8, 3)), np.full((5, 3), np.nan)]))
    flat = np.column_stack([np.random.default_rng(1).normal(size=(50, 2)), np.zeros(50)])
    with pytest.raises(MobileBodyError, match="coplanar"):
        fit_superquadric(flat)
    with pytest.raises(MobileBodyError, match=r"\(N, 3\)"):
        fit_superquadric(np.zeros((20, 2)))
    with pytest.raises(MobileBodyError, match="eps"):
        fit_superquadric(np.random.default_rng(2).normal(size=(50, 3)), eps=(0.05, 1.0))


# ------------------------------------------------------------------------------------------------------------ ellipse

def _ellipse_points(rng, centre, a, b, angle, n, noise, start=0.3, span=np.pi):
    t = rng.uniform(start, start + span, n)
    c, s = np.cos(angle), np.sin(angle)
    local = np.column_stack([a * np.cos(t), b * np.sin(t)])
    return centre + local @ np.array([[c, -s], [s, c]]).T + rng.normal(scale=noise, size=local.shape)


def test_ellipse_on_a_noisy_half_arc():
    rng = np.random.default_rng(20)
    centre, a, b, angle = np.array([0.05, -0.02]), 25.0 * MM, 18.0 * MM, np.radians(30.0)
    fit = fit_ellipse(_ellipse_points(rng, centre, a, b, angle, 2000, 0.3 * MM))
    assert np.abs(fit.semi_axes - [a, b]).max() < 0.3 * MM                   # measured 0.05 mm
    assert abs(np.degrees(fit.angle - angle)) < 1.0                           # measured 0.001°
    assert np.linalg.norm(fit.centre - centre) < 0.3 * MM
    assert fit.rms == pytest.approx(0.3 * MM, rel=0.1)
    assert np.all(np.abs(fit.semi_axes - [a, b]) < 4 * fit.semi_axes_std)
    assert np.all(np.abs(fit.centre - centre) < 4 * fit.centre_std)


def test_ellipse_exact_points_and_conventions():
    rng = np.random.default_rng(21)
    centre, a, b = np.array([0.01, 0.02]), 25.0 * MM, 18.0 * MM
    for angle in (np.radians(30.0), np.radians(170.0)):
        fit = fit_ellipse(_ellipse_points(rng, centre, a, b, angle, 30, 0.0, span=np.radians(120)))
        np.testing.assert_allclose(fit.centre, centre, atol=1e-9)
        np.testing.assert_allclose(fit.semi_axes, [a, b], atol=1e-9)
        assert fit.angle == pytest.approx(angle, abs=1e-9) and 0 <= fit.angle < np.pi
    # minor axis given first: a ≥ b always, the angle is the major axis'
    fit = fit_ellipse(_ellipse_points(rng, centre, b, a, 0.0, 40, 0.0, span=2 * np.pi))
    np.testing.assert_allclose(fit.semi_axes, [a, b], atol=1e-9)
    assert fit.angle == pytest.approx(np.pi / 2, abs=1e-9)


def test_ellipse_rejects_outliers():
    rng = np.random.default_rng(22)
    centre, a, b, angle = np.array([0.05, -0.02]), 25.0 * MM, 18.0 * MM, np.radians(30.0)
    points = _ellipse_points(rng, centre, a, b, angle, 1000, 0.3 * MM, span=2 * np.pi)
    c, s = np.cos(angle), np.sin(angle)
    candidates = centre + rng.uniform(-0.03, 0.03, size=(2000, 2))
    local = (candidates - centre) @ np.array([[c, -s], [s, c]])
    level = np.sqrt((local[:, 0] / a) ** 2 + (local[:, 1] / b) ** 2)
    outliers = candidates[np.abs(level - 1.0) > 0.15][:100]                  # ≥ 2.7 mm off the outline
    fit = fit_ellipse(np.vstack([points, outliers]))
    assert np.abs(fit.semi_axes - [a, b]).max() < 0.1 * MM                   # measured 0.03 mm
    assert abs(np.degrees(fit.angle - angle)) < 0.5
    assert fit.inliers[:1000].mean() > 0.98 and not fit.inliers[1000:].any()
    plain = fit_ellipse(np.vstack([points, outliers]), robust=False)
    assert np.abs(plain.semi_axes - [a, b]).max() > 3 * np.abs(fit.semi_axes - [a, b]).max()


def test_ellipse_3d_on_a_tilted_plane():
    rng = np.random.default_rng(23)
    normal = np.array([0.3, -0.5, 0.8])
    normal /= np.linalg.norm(normal)
    u, v = _perpendicular_basis(normal)
    major = np.cos(0.7) * u + np.sin(0.7) * v
    minor = np.cross(normal, major)
    centre, a, b, n = np.array([0.02, 0.4, 0.5]), 30.0 * MM, 20.0 * MM, 1500
    t = rng.uniform(0, 2 * np.pi, n)
    points = (centre + np.outer(a * np.cos(t), major) + np.outer(b * np.sin(t), minor)
              + rng.normal(scale=0.3 * MM, size=(n, 3)))
    fit = fit_ellipse_3d(points)
    assert _angle_deg(fit.normal, normal) < 0.2 and _angle_deg(fit.major_axis, major) < 1.0
    assert np.linalg.norm(fit.centre - centre) < 0.1 * MM
    np.testing.assert_allclose(fit.semi_axes, [a, b], atol=0.1 * MM)
    np.testing.assert_allclose(np.cross(fit.normal, fit.major_axis), fit.minor_axis, atol=1e-12)
    assert fit.plane_rms == pytest.approx(0.3 * MM, rel=0.15) and fit.rms == pytest.approx(0.3 * MM, rel=0.15)
    # a given normal fixes the plane (and the sign of the returned normal)
    given = fit_ellipse_3d(points, normal=-normal)
    assert given.normal @ normal == pytest.approx(-1.0)
    np.testing.assert_allclose(given.semi_axes, [a, b], atol=0.1 * MM)
    # a leaked point far off the plane is not an inlier and does not tilt the plane
    leaky = fit_ellipse_3d(np.vstack([points, centre + 0.02 * normal]))
    assert not leaky.inliers[-1] and _angle_deg(leaky.normal, normal) < 0.2


def test_ellipse_bad_input():
    with pytest.raises(MobileBodyError, match="at least 5"):
        fit_ellipse(np.zeros((4, 2)))
    with pytest.raises(MobileBodyError, match="at least 5"):
        fit_ellipse(np.array([[0.0, 1.0], [1.0, 0.0], [np.inf, 0.0], [0.0, np.nan], [-1.0, 0.0], [0.0, -1.0]]))
    line = np.column_stack([np.linspace(0, 1, 20), 2 * np.linspace(0, 1, 20) + 1])
    with pytest.raises(MobileBodyError, match="collinear"):
        fit_ellipse(line)
    hyperbola = np.column_stack([np.linspace(1, 3, 30), 1.0 / np.linspace(1, 3, 30)])
    hyperbola = np.vstack([hyperbola, -hyperbola])
    with pytest.raises(MobileBodyError, match="do not outline an ellipse"):
        fit_ellipse(hyperbola)                       # Fitzgibbon's fit is always an ellipse: here a huge one
    with pytest.raises(MobileBodyError, match="collinear"):
        fit_ellipse_3d(np.outer(np.linspace(0, 1, 10), [1.0, 2.0, 3.0]))
    with pytest.raises(MobileBodyError, match="normal"):
        fit_ellipse_3d(np.random.default_rng(0).normal(size=(10, 3)), normal=np.zeros(3))


# --------------------------------------------------------------------------------------------------------------- axes

def _tube(rng, axis, point, radius, n, noise, length):
    u, v = _perpendicular_basis(axis)
    angle = rng.uniform(0, 2 * np.pi, n)
    along = rng.uniform(-length / 2, length / 2, n)
    surface = point + np.outer(along, axis) + radius * (np.outer(np.cos(angle), u) + np.outer(np.sin(angle), v))
    return surface + rng.normal(scale=noise, size=surface.shape)


AXIS = np.array([0.1, 0.2, 0.97]) / np.linalg.norm([0.1, 0.2, 0.97])
POINT = np.array([0.02, 0.40, 0.50])


def test_principal_axis_of_a_noisy_cylinder_shell_with_outliers():
    rng = np.random.default_rng(30)
    shell = _tube(rng, AXIS, POINT, 12.0 * MM, 5000, 0.3 * MM, 0.25)
    outliers = POINT + rng.uniform(-0.06, 0.06, size=(500, 3))
    fit = principal_axis(np.vstack([shell, outliers]), hint=-AXIS)
    assert _angle_deg(fit.direction, AXIS) < 0.5                            # measured 0.1°
    assert fit.direction @ AXIS < 0                                          # follows the hint
    assert np.degrees(fit.direction_std) < 0.5 and _angle_deg(fit.direction, AXIS) < 4 * np.degrees(fit.direction_std)
    offset = fit.point - POINT
    assert np.linalg.norm(offset - (offset @ AXIS) * AXIS) < 0.5 * MM
    assert fit.rms == pytest.approx(12.0 * MM, rel=0.02)                     # a shell's points sit at its radius
    assert fit.inliers[:5000].mean() > 0.98 and fit.inliers[5000:].mean() < 0.1
    assert fit.extent[0] == pytest.approx(-0.125, abs=3 * MM) and fit.extent[1] == pytest.approx(0.125, abs=3 * MM)
    # a thin cloud along a line; exact points give the exact line
    exact = principal_axis(POINT + np.outer(np.linspace(-0.1, 0.2, 7), AXIS))
    assert _angle_deg(exact.direction, AXIS) < 1e-6 and exact.rms < 1e-12


def test_shaft_axis_beats_pca_on_a_tube_with_a_condyle_bulge():
    rng = np.random.default_rng(31)
    tube = _tube(rng, AXIS, POINT, 12.0 * MM, 6000, 0.3 * MM, 0.25)
    u, _ = _perpendicular_basis(AXIS)
    direction = rng.normal(size=(4000, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    bulge = (POINT - 0.14 * AXIS + 30 * MM * u + direction * np.array([35.0, 30.0, 25.0]) * MM
             + rng.normal(scale=0.3 * MM, size=direction.shape))              # condyles, offset from the shaft
    points = np.vstack([tube, bulge, POINT + rng.uniform(-0.05, 0.05, size=(200, 3))])
    pca = principal_axis(points)
    shaft = shaft_axis(points, lo=0.35, hi=0.95)
    assert _angle_deg(pca.direction, AXIS) > 1.0                            # the bulge biases PCA (measured 6.9°)
    assert _angle_deg(shaft.direction, AXIS) < 0.1                          # measured 0.01°
    offset = shaft.point - POINT
    assert np.linalg.norm(offset - (offset @ AXIS) * AXIS) < 0.1 * MM
    assert abs(shaft.mean_radius - 12.0 * MM) < 0.3 * MM and abs(shaft.min_radius - 12.0 * MM) < 0.3 * MM
    assert shaft.circle.all() and shaft.used.sum() >= 8 and shaft.centres.shape == (len(shaft.radii), 3)
    assert np.all(np.diff(shaft.positions) > 0) and shaft.rms < 0.1 * MM
    # the fractions run along the guess, whose sign sets that of the result; slice_width sets the slice count
    guided = shaft_axis(points, axis_guess=-pca.direction, lo=0.05, hi=0.65, slice_width=20 * MM)
    assert guided.direction @ AXIS < 0 and _angle_deg(guided.direction, AXIS) < 0.1
    np.testing.assert_allclose(np.diff(guided.positions), 20 * MM, atol=1 * MM)
    assert abs(guided.min_radius - 12.0 * MM) < 0.3 * MM


def test_shaft_axis_finds_the_narrowest_section():
    rng = np.random.default_rng(32)
    u, v = _perpendicular_basis(AXIS)
    n = 8000
    along = rng.uniform(-0.1, 0.1, n)
    radius = (10.0 + 3.0 * (along / 0.1) ** 2) * MM                           # a waisted neck: 10 mm at the middle
    angle = rng.uniform(0, 2 * np.pi, n)
    points = (POINT + np.outer(along, AXIS) + radius[:, None] * (np.outer(np.cos(angle), u)
              + np.outer(np.sin(angle), v)) + rng.normal(scale=0.3 * MM, size=(n, 3)))
    fit = shaft_axis(points, axis_guess=AXIS + np.array([0.05, 0.0, 0.0]), lo=0.1, hi=0.9, slice_width=5 * MM)
    assert _angle_deg(fit.direction, AXIS) < 0.2
    assert fit.min_radius == pytest.approx(10.0 * MM, abs=0.2 * MM)
    assert fit.mean_radius > fit.min_radius + 0.5 * MM


def test_axis_bad_input():
    with pytest.raises(MobileBodyError, match="at least 3"):
        principal_axis(np.zeros((2, 3)))
    with pytest.raises(MobileBodyError, match="coincide"):
        principal_axis(np.ones((10, 3)))
    tube = _tube(np.random.default_rng(0), AXIS, POINT, 12.0 * MM, 500, 0.3 * MM, 0.2)
    with pytest.raises(MobileBodyError, match="lo < hi"):
        shaft_axis(tube, lo=0.8, hi=0.2)
    with pytest.raises(MobileBodyError, match="slice_width"):
        shaft_axis(tube, slice_width=0.0)
    with pytest.raises(MobileBodyError, match="axis_guess"):
        shaft_axis(tube, axis_guess=[0.0, 0.0, np.nan])
    with pytest.raises(MobileBodyError, match="at least 20"):
        shaft_axis(tube[:19])
    with pytest.raises(MobileBodyError, match="populated slices"):
        shaft_axis(tube, lo=0.5, hi=0.5001, slice_width=1.0)
