"""Robust fits of geometric primitives to bone-surface points (paper §4, Fig. 13b: the femoral head sphere).

Points are (N, 3) in metres. Every fit starts from a closed-form algebraic solution, refines the geometric
(orthogonal-distance) error by Gauss–Newton, and down-weights outliers (segmentation leaks, osteophytes, the
neck) by iteratively reweighted least squares with Tukey's biweight on a MAD scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MobileBodyError

__all__ = ["SphereFit", "fit_sphere", "CylinderFit", "fit_cylinder"]


@dataclass(frozen=True)
class SphereFit:
    centre: np.ndarray              # (3,) m
    radius: float                   # m
    rms: float                      # RMS orthogonal distance of the inliers, m
    inliers: np.ndarray             # (N,) bool
    centre_std: np.ndarray          # (3,) m, from the Gauss–Newton covariance
    radius_std: float


def _algebraic_sphere(points: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, float]:
    """|p|² = 2 c·p + (r² − |c|²), linear in (c, r² − |c|²), weighted."""
    A = np.column_stack([2.0 * points, np.ones(len(points))]) * weights[:, None]
    b = (points ** 2).sum(axis=1) * weights
    solution = np.linalg.lstsq(A, b, rcond=None)[0]
    centre = solution[:3]
    return centre, float(np.sqrt(max(solution[3] + centre @ centre, 0.0)))


def fit_sphere(points: np.ndarray, robust: bool = True, iterations: int = 30, tukey: float = 4.685) -> SphereFit:
    """Sphere through surface ``points`` (N ≥ 4, not coplanar): centre, radius, inliers and uncertainties."""
    points = np.asarray(points, dtype=float)
    points = points[np.isfinite(points).all(axis=1)]
    if points.shape[0] < 4:
        raise MobileBodyError(f"sphere fit needs at least 4 surface points, got {points.shape[0]}")
    if np.linalg.matrix_rank(points - points.mean(axis=0), tol=1e-9) < 3:
        raise MobileBodyError("sphere fit: the surface points are coplanar (or collinear)")
    weights = np.ones(len(points))
    centre, radius = _algebraic_sphere(points, weights)
    for _ in range(iterations):
        d = points - centre
        distance = np.linalg.norm(d, axis=1)
        residual = distance - radius
        if robust:
            scale = 1.4826 * np.median(np.abs(residual - np.median(residual))) + 1e-12
            u = residual / (tukey * scale)
            weights = np.where(np.abs(u) < 1.0, (1.0 - u ** 2) ** 2, 0.0)
        # Gauss–Newton on the orthogonal distances: ∂(|p − c| − r)/∂c = −(p − c)/|p − c|, ∂/∂r = −1
        J = np.column_stack([-d / distance[:, None], -np.ones(len(points))])
        w = np.sqrt(weights)
        step = np.linalg.lstsq(J * w[:, None], -residual * w, rcond=None)[0]
        centre, radius = centre + step[:3], radius + step[3]
        if np.abs(step).max() < 1e-12:
            break
    d = points - centre
    distance = np.linalg.norm(d, axis=1)
    residual = distance - radius
    inliers = weights > 0
    if inliers.sum() < 4 or not np.isfinite(residual).all():
        raise MobileBodyError(f"sphere fit: no consistent sphere through the {len(points)} points "
                              f"({int(inliers.sum())} inliers)")
    J = np.column_stack([-d / distance[:, None], -np.ones(len(points))])[inliers]
    dof = max(int(inliers.sum()) - 4, 1)
    covariance = np.linalg.pinv(J.T @ J) * (residual[inliers] @ residual[inliers]) / dof
    std = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    return SphereFit(centre, float(radius), float(np.sqrt(np.mean(residual[inliers] ** 2))), inliers, std[:3],
                     float(std[3]))


@dataclass(frozen=True)
class CylinderFit:
    axis: np.ndarray                # (3,) unit direction (sign as the initial guess)
    point: np.ndarray               # (3,) the axis point nearest the points' centroid, m
    radius: float                   # m
    rms: float                      # RMS orthogonal distance of the inliers, m
    inliers: np.ndarray             # (N,) bool


def _perpendicular_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.eye(3)[np.argmin(np.abs(axis))]
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(axis, u)


def fit_cylinder(points: np.ndarray, axis_guess: np.ndarray | None = None, robust: bool = True) -> CylinderFit:
    """Cylinder through surface ``points`` (a knee-condyle or talar-trochlea surface: a circular arc swept along
    the axis): axis, point and radius minimising the orthogonal distances, robustly (Cauchy loss on a MAD scale
    after a plain first pass). Without ``axis_guess`` each principal direction of the points is tried and the
    best fit kept."""
    from scipy.optimize import least_squares

    points = np.asarray(points, dtype=float)
    points = points[np.isfinite(points).all(axis=1)]
    if points.shape[0] < 6:
        raise MobileBodyError(f"cylinder fit needs at least 6 surface points, got {points.shape[0]}")
    centroid = points.mean(axis=0)
    if axis_guess is None:
        fits = [fit_cylinder(points, direction, robust) for direction in
                np.linalg.svd(points - centroid, full_matrices=False)[2]]
        return min(fits, key=lambda f: f.rms if f.inliers.mean() > 0.5 else np.inf)
    axis0 = np.asarray(axis_guess, dtype=float) / np.linalg.norm(axis_guess)
    u, v = _perpendicular_basis(axis0)
    # start: a circle fitted (algebraically) to the points projected on the plane normal to the guess
    planar = np.column_stack([(points - centroid) @ u, (points - centroid) @ v])
    A = np.column_stack([2 * planar, np.ones(len(planar))])
    sol = np.linalg.lstsq(A, (planar ** 2).sum(axis=1), rcond=None)[0]
    start = np.array([0.0, 0.0, sol[0], sol[1], np.sqrt(max(sol[2] + sol[:2] @ sol[:2], 1e-12))])

    def unpack(x):
        axis = axis0 + x[0] * u + x[1] * v
        axis = axis / np.linalg.norm(axis)
        return axis, centroid + x[2] * u + x[3] * v, x[4]

    def residual(x):
        axis, point, radius = unpack(x)
        d = points - point
        radial = d - np.outer(d @ axis, axis)
        return np.linalg.norm(radial, axis=1) - radius

    fit = least_squares(residual, start)
    inliers = np.ones(len(points), bool)
    if robust:
        r = fit.fun
        scale = 1.4826 * np.median(np.abs(r - np.median(r))) + 1e-12
        fit = least_squares(residual, fit.x, loss="cauchy", f_scale=2.0 * scale)
        inliers = np.abs(fit.fun) < 3.0 * 1.4826 * np.median(np.abs(fit.fun)) + 1e-12
    axis, point, radius = unpack(fit.x)
    point = point + ((centroid - point) @ axis) * axis
    return CylinderFit(axis, point, float(radius), float(np.sqrt(np.mean(fit.fun[inliers] ** 2))), inliers)
