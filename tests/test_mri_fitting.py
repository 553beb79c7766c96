"""Robust primitive fits against known geometry."""

from __future__ import annotations

import numpy as np
import pytest

from mobilebody.errors import MobileBodyError
from mobilebody.mri import fit_sphere


def _cap(rng, centre, radius, n, noise, cap=0.6):
    """Points on a spherical cap (the visible part of a femoral head) with Gaussian noise."""
    v = rng.normal(size=(4 * n, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    v = v[v[:, 2] > -cap][:n]
    return centre + radius * v + rng.normal(scale=noise, size=v.shape)


def test_sphere_on_a_noisy_cap_with_outliers():
    rng = np.random.default_rng(0)
    centre, radius = np.array([0.10, -0.05, 0.90]), 0.024
    points = _cap(rng, centre, radius, 800, 0.3e-3)
    outliers = centre + rng.uniform(-0.05, 0.05, size=(120, 3))         # 13 % segmentation leaks
    fit = fit_sphere(np.vstack([points, outliers]))
    assert np.linalg.norm(fit.centre - centre) < 0.1e-3 and abs(fit.radius - radius) < 0.1e-3
    assert fit.rms == pytest.approx(0.3e-3, rel=0.15)
    assert fit.inliers[:800].mean() > 0.97 and fit.inliers[800:].mean() < 0.3
    # the reported uncertainty is the right size: errors over repeated draws within ~3 std
    assert np.all(np.abs(fit.centre - centre) < 4 * fit.centre_std + 2e-5)
    plain = fit_sphere(np.vstack([points, outliers]), robust=False)
    assert np.linalg.norm(plain.centre - centre) > 3 * np.linalg.norm(fit.centre - centre)


def test_sphere_exact_and_bad_input():
    rng = np.random.default_rng(1)
    centre, radius = np.array([0.0, 0.2, 0.5]), 0.03
    fit = fit_sphere(_cap(rng, centre, radius, 50, 0.0))
    np.testing.assert_allclose(fit.centre, centre, atol=1e-12)
    assert fit.radius == pytest.approx(radius, abs=1e-12)
    with pytest.raises(MobileBodyError, match="at least 4"):
        fit_sphere(np.zeros((3, 3)))
    flat = np.column_stack([rng.normal(size=(20, 2)), np.zeros(20)])
    with pytest.raises(MobileBodyError, match="coplanar"):
        fit_sphere(flat)


def _arc(rng, axis, point, radius, n, noise, span=np.radians(200), length=0.05):
    from mobilebody.mri.fitting import _perpendicular_basis

    u, v = _perpendicular_basis(axis)
    angle = rng.uniform(0, span, n)
    along = rng.uniform(-length / 2, length / 2, n)
    surface = point + np.outer(along, axis) + radius * (np.outer(np.cos(angle), u) + np.outer(np.sin(angle), v))
    return surface + rng.normal(scale=noise, size=surface.shape)


def test_cylinder_on_a_noisy_arc_with_outliers():
    from mobilebody.mri import fit_cylinder

    rng = np.random.default_rng(2)
    axis = np.array([0.95, 0.2, 0.1])
    axis /= np.linalg.norm(axis)
    point = np.array([0.02, 0.4, 0.5])
    points = _arc(rng, axis, point, 0.022, 1000, 0.3e-3)
    outliers = point + rng.uniform(-0.04, 0.04, size=(100, 3))
    fit = fit_cylinder(np.vstack([points, outliers]), axis_guess=axis + np.array([0.0, 0.15, -0.1]))
    angle = np.degrees(np.arccos(min(abs(fit.axis @ axis), 1.0)))
    assert angle < 0.5 and abs(fit.radius - 0.022) < 0.2e-3
    offset = fit.point - point
    assert np.linalg.norm(offset - (offset @ axis) * axis) < 0.4e-3        # through the truth; measured 0.2 mm
    assert fit.inliers[:1000].mean() > 0.95 and fit.inliers[1000:].mean() < 0.4
    exact = fit_cylinder(_arc(rng, axis, point, 0.03, 60, 0.0), robust=False)
    assert abs(abs(exact.axis @ axis) - 1.0) < 1e-10 and exact.radius == pytest.approx(0.03, abs=1e-9)
    with pytest.raises(MobileBodyError, match="at least 6"):
        fit_cylinder(np.zeros((5, 3)))
