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
