"""Shape fits for bone surfaces beyond spheres and cylinders (paper §4.2–4.3, Fig. 13b).

* :func:`fit_superquadric` – a superquadric (Barr; Jaklič, Leonardis & Solina 2000) through surface points, e.g.
  the femoral-head scatter plot of Fig. 13b; :func:`superquadric_surface` samples the fitted surface for plots
  and :func:`superquadric_distance` gives the signed radial distance of points from it.
* :func:`fit_ellipse` / :func:`fit_ellipse_3d` – the ellipse of a planar outline, e.g. the lengths *a* and *b* of
  the major and minor axes of the ellipse inscribed by the condyle area (§4.2).
* :func:`principal_axis` – a robust 3-D line (PCA with iterative reweighting) and :func:`shaft_axis` – the line
  through the centres of cross-sectional slices of a bone shaft (femur and tibia axes, §4.2–4.3) with the mean
  and smallest cross-section radius (the smallest diameter of the marrow array / the femoral neck).

Points are (N, 3) (or (N, 2)) in metres; rows with a non-finite coordinate are dropped first.  As in
:mod:`.fitting`, every fit starts from a closed-form or moment solution, refines a geometric error with
:func:`scipy.optimize.least_squares` and, when ``robust``, down-weights outliers (segmentation leaks) with a
Cauchy loss (or Tukey's biweight) on a MAD scale.  Bad input raises :class:`~mobilebody.errors.MobileBodyError`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MobileBodyError
from .fitting import _perpendicular_basis, fit_sphere

__all__ = [
    "AxisFit",
    "Ellipse3DFit",
    "EllipseFit",
    "ShaftAxisFit",
    "SuperquadricFit",
    "fit_ellipse",
    "fit_ellipse_3d",
    "fit_superquadric",
    "principal_axis",
    "shaft_axis",
    "superquadric_distance",
    "superquadric_surface",
]

_MAD = 1.4826                     # MAD → standard deviation of a normal distribution
_TUKEY = 4.685                    # Tukey biweight tuning constant (95 % efficiency)
EPS_BOUNDS = (0.1, 1.9)           # allowed superquadric shape exponents


# ---------------------------------------------------------------------------------------------------------- helpers

def _finite_points(points, dim: int, what: str, minimum: int) -> np.ndarray:
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != dim:
        raise MobileBodyError(f"{what} needs an (N, {dim}) array of points, got shape {points.shape}")
    points = points[np.isfinite(points).all(axis=1)]
    if points.shape[0] < minimum:
        raise MobileBodyError(f"{what} needs at least {minimum} finite points, got {points.shape[0]}")
    return points


def _rank(points: np.ndarray) -> int:
    """Dimension of the affine hull of ``points`` (singular values above 1e-9 of the largest)."""
    s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if s[0] <= 1e-300:
        return 0
    return int((s > 1e-9 * s[0]).sum())


def _mad_scale(residual: np.ndarray, floor: float) -> float:
    return max(_MAD * float(np.median(np.abs(residual - np.median(residual)))), floor)


def _tukey_weights(residual: np.ndarray, scale: float, tukey: float = _TUKEY) -> np.ndarray:
    u = residual / (tukey * scale)
    return np.where(np.abs(u) < 1.0, (1.0 - u ** 2) ** 2, 0.0)


def _covariance(J: np.ndarray, residual: np.ndarray, n_parameters: int) -> np.ndarray:
    dof = max(len(residual) - n_parameters, 1)
    return np.linalg.pinv(J.T @ J) * float(residual @ residual) / dof


# ---------------------------------------------------------------------------------------------------- superquadric

@dataclass(frozen=True)
class SuperquadricFit:
    centre: np.ndarray              # (3,) m
    rotation: np.ndarray            # (3, 3) columns = the superquadric's x, y, z axes in the input frame, det +1
    semi_axes: np.ndarray           # (3,) m, a1, a2, a3 along rotation[:, 0], [:, 1], [:, 2]; a1 ≥ a2
    eps1: float                     # shape exponent of the z (rotation[:, 2]) profile: 1 round, → 0 square
    eps2: float                     # shape exponent of the x-y cross-sections
    rms: float                      # RMS radial distance (see superquadric_distance) of the inliers, m
    inliers: np.ndarray             # (N,) bool over the finite input rows
    centre_std: np.ndarray          # (3,) m, from the Gauss–Newton covariance of the inliers
    semi_axes_std: np.ndarray       # (3,) m


def _log_inside_outside(local: np.ndarray, axes: np.ndarray, eps1: float, eps2: float) -> np.ndarray:
    """log F of the inside–outside function F = (|x/a1|^(2/ε2) + |y/a2|^(2/ε2))^(ε2/ε1) + |z/a3|^(2/ε1),
    evaluated in the log domain (exponents up to 2/0.1 = 20 overflow otherwise)."""
    log_ratio = np.log(np.maximum(np.abs(local / axes), 1e-300))
    xy = np.logaddexp(2.0 / eps2 * log_ratio[:, 0], 2.0 / eps2 * log_ratio[:, 1]) * (eps2 / eps1)
    return np.logaddexp(xy, 2.0 / eps1 * log_ratio[:, 2])


def _radial_residual(local: np.ndarray, axes: np.ndarray, eps1: float, eps2: float) -> np.ndarray:
    """|x| (1 − F^(−ε1/2)) = |x| − ρ(x̂): distance from the centre minus the surface's radius along the same ray
    (F is homogeneous of degree 2/ε1 along rays, so x F^(−ε1/2) is the surface point on the ray)."""
    log_norm = np.log(np.maximum(np.linalg.norm(local, axis=1), 1e-300))
    log_radius = log_norm - 0.5 * eps1 * _log_inside_outside(local, axes, eps1, eps2)
    return np.exp(log_norm) - np.exp(np.minimum(log_radius, 700.0))


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _rotvec_derivatives(w: np.ndarray, rotation: np.ndarray) -> list[np.ndarray]:
    """∂ exp([w]×) / ∂w_k (Gallego & Yezzi 2015): (w_k [w]× + [w × (I − R) e_k]×) R / |w|²."""
    square = float(w @ w)
    if square < 1e-16:
        return [_skew(e) for e in np.eye(3)]
    return [(w[k] * _skew(w) + _skew(np.cross(w, (np.eye(3) - rotation)[:, k]))) @ rotation / square
            for k in range(3)]


def _superquadric_residual(x: np.ndarray, data: np.ndarray, base: np.ndarray, jacobian: bool = False):
    """Radial residuals of ``data`` for the parameters x = (centre, rotation vector w, a1..a3, ε1, ε2), the
    rotation being base · exp([w]×); with ``jacobian`` also their exact derivatives (N, 11), from the
    log-domain form log ρ = log|x| − ε1/2 log F."""
    from scipy.spatial.transform import Rotation

    centre, w, axes, e1, e2 = x[:3], x[3:6], x[6:9], x[9], x[10]
    turn = Rotation.from_rotvec(w).as_matrix()
    rotation = base @ turn
    diff = data - centre
    local = diff @ rotation
    L = np.log(np.maximum(np.abs(local / axes), 1e-300))            # log |x_i / a_i|
    P = 2.0 / e2 * L[:, :2]
    A = np.logaddexp(P[:, 0], P[:, 1])
    H = e2 / e1 * A
    Z = 2.0 / e1 * L[:, 2]
    log_f = np.logaddexp(H, Z)
    norm = np.maximum(np.linalg.norm(local, axis=1), 1e-300)
    rho = np.exp(np.minimum(np.log(norm) - 0.5 * e1 * log_f, 700.0))
    residual = norm - rho
    if not jacobian:
        return residual
    share_xy, share_z = np.exp(H - log_f), np.exp(Z - log_f)
    tau = np.exp(P - A[:, None])
    dlogf_dL = np.column_stack([share_xy * tau[:, 0], share_xy * tau[:, 1], share_z]) * (2.0 / e1)
    log_abs = L + np.log(axes)                                       # log |x_i|
    dlogf_dx = np.sign(local) * np.exp(np.minimum(np.log(np.maximum(dlogf_dL, 1e-300)) - log_abs, 700.0))
    dr_dx = local / norm[:, None] - rho[:, None] * (local / norm[:, None] ** 2 - 0.5 * e1 * dlogf_dx)
    J = np.empty((len(data), 11))
    J[:, :3] = -dr_dx @ rotation.T
    rotated = diff @ base
    for k, d_turn in enumerate(_rotvec_derivatives(w, turn)):
        J[:, 3 + k] = (dr_dx * (rotated @ d_turn)).sum(axis=1)
    J[:, 6:9] = -0.5 * e1 * rho[:, None] * dlogf_dL / axes             # ∂ log F / ∂a_i = −(∂ log F / ∂L_i) / a_i
    dlogf_de1 = -(share_xy * H + share_z * Z) / e1
    J[:, 9] = rho * (0.5 * log_f + 0.5 * e1 * dlogf_de1)
    dlogf_de2 = share_xy * (A / e1 - 2.0 / (e1 * e2) * (tau[:, 0] * L[:, 0] + tau[:, 1] * L[:, 1]))
    J[:, 10] = 0.5 * e1 * rho * dlogf_de2
    return residual, J


def superquadric_distance(fit: SuperquadricFit, points: np.ndarray) -> np.ndarray:
    """Signed radial distance (m, positive outside) of ``points`` (N, 3) from the fitted surface: the residual the
    fit minimises, |p − c| (1 − F^(−ε1/2)) (Jaklič et al. 2000, after Whaite & Ferrie / Gross & Boult).  It is
    close to the orthogonal distance near a round surface and overestimates it where the surface is oblique to
    the ray from the centre (flat faces of box-like shapes)."""
    local = (np.asarray(points, dtype=float) - fit.centre) @ fit.rotation
    return _radial_residual(local, fit.semi_axes, fit.eps1, fit.eps2)


def _signed_power(base: np.ndarray, exponent: float) -> np.ndarray:
    return np.sign(base) * np.abs(base) ** exponent


def superquadric_surface(fit: SuperquadricFit, n: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X, Y, Z) grids, each (n, n) in metres, of the fitted surface for ``plot_surface``: the signed-power
    parametrisation x = a1 cos^ε1 η cos^ε2 ω, y = a2 cos^ε1 η sin^ε2 ω, z = a3 sin^ε1 η with η ∈ [−π/2, π/2],
    ω ∈ [−π, π] (closed), rotated and translated into the input frame."""
    if n < 3:
        raise MobileBodyError(f"superquadric_surface needs n ≥ 3 grid points, got {n}")
    eta, omega = np.meshgrid(np.linspace(-np.pi / 2, np.pi / 2, n), np.linspace(-np.pi, np.pi, n), indexing="ij")
    a1, a2, a3 = fit.semi_axes
    ce = _signed_power(np.cos(eta), fit.eps1)
    local = np.stack([a1 * ce * _signed_power(np.cos(omega), fit.eps2),
                      a2 * ce * _signed_power(np.sin(omega), fit.eps2),
                      a3 * _signed_power(np.sin(eta), fit.eps1)], axis=-1)
    world = local @ fit.rotation.T + fit.centre
    return world[..., 0], world[..., 1], world[..., 2]


def _right_handed(basis: np.ndarray) -> np.ndarray:
    basis = np.array(basis, dtype=float)
    if np.linalg.det(basis) < 0:
        basis[:, 2] *= -1.0
    return basis


def _eps_from_angle(phi):
    """ε = 1 + 0.9 sin φ ∈ [0.1, 1.9]: the bounds as a smooth reparametrisation (unconstrained solver)."""
    return 1.0 + 0.9 * np.sin(phi)


@dataclass(frozen=True)
class _Unknowns:
    """The solver's view of the 11 parameters (centre, rotation vector, log semi-axes, φ1, φ2): which are free,
    and the angles φ of exponents held fixed."""

    free: np.ndarray                # (11,) bool
    fixed_phi: np.ndarray           # (2,) rad, ε = 1 + 0.9 sin φ of the fixed exponents (zeros when free)

    def physical(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Free parameters z → (centre, rotation vector, semi-axes, ε1, ε2) and d(physical)/dz (diagonal)."""
        u = np.r_[np.zeros(9), self.fixed_phi]
        u[self.free] = z
        centre, log_axes = np.clip(u[:3], -20.0, 20.0), np.clip(u[6:9], -7.0, 3.0)   # |c| ≤ 20, a ∈ [1e-3, 20]
        x = np.r_[centre, u[3:6], np.exp(log_axes), _eps_from_angle(u[9:])]
        scale = np.r_[centre == u[:3], np.ones(3), x[6:9] * (log_axes == u[6:9]), 0.9 * np.cos(u[9:])]
        return x, scale


def _superquadric_unknowns(eps: tuple[float, float] | None) -> _Unknowns:
    """All 11 parameters free, or the exponents fixed at ``eps`` (validated against :data:`EPS_BOUNDS`)."""
    free = np.ones(11, bool)
    fixed_phi = np.zeros(2)
    if eps is not None:
        fixed = np.asarray(eps, dtype=float)
        if fixed.shape != (2,) or not np.all((fixed >= EPS_BOUNDS[0]) & (fixed <= EPS_BOUNDS[1])):
            raise MobileBodyError(f"superquadric fit: eps must be two exponents in {list(EPS_BOUNDS)}, got {eps!r}")
        fixed_phi = np.arcsin(np.clip((fixed - 1.0) / 0.9, -1.0, 1.0))
        free[9:] = False
    return _Unknowns(free, fixed_phi)


def _solve_superquadric(z: np.ndarray, data: np.ndarray, base: np.ndarray, weights: np.ndarray, unknowns: _Unknowns,
                        tol: float) -> np.ndarray:
    """Levenberg–Marquardt on the weighted radial residuals, with the exact Jacobian in the free parameters."""
    from scipy.optimize import least_squares

    def fun(z):
        return weights * _superquadric_residual(unknowns.physical(z)[0], data, base)

    def jac(z):
        x, scale = unknowns.physical(z)
        return weights[:, None] * (_superquadric_residual(x, data, base, jacobian=True)[1] * scale)[:, unknowns.free]

    return least_squares(fun, z, jac=jac, method="lm", x_scale="jac", xtol=tol, ftol=tol, max_nfev=100 * len(z)).x


def _reweighted_superquadric(z: np.ndarray, data: np.ndarray, base: np.ndarray, unknowns: _Unknowns, robust: bool,
                             fixed_scale: float | None, cauchy_rounds: int, tukey: int,
                             tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Iteratively reweighted fit: ``cauchy_rounds`` of Cauchy weights on ``fixed_scale`` (or twice the MAD
    scale), then up to ``tukey`` rounds of Tukey's biweight until the inlier set is stable; plain least squares
    unless ``robust``.  Returns the free parameters and the Tukey inliers (all True without Tukey rounds)."""
    inliers = np.ones(len(data), bool)
    if not robust:
        return _solve_superquadric(z, data, base, np.ones(len(data)), unknowns, tol), inliers
    for _ in range(cauchy_rounds):
        r = _superquadric_residual(unknowns.physical(z)[0], data, base)
        scale = fixed_scale or 2.0 * _mad_scale(r, 1e-9)
        z = _solve_superquadric(z, data, base, 1.0 / np.sqrt(1.0 + (r / scale) ** 2), unknowns, tol)
    for round_ in range(tukey):
        r = _superquadric_residual(unknowns.physical(z)[0], data, base)
        weights = np.sqrt(_tukey_weights(r, _mad_scale(r, 1e-9)))
        if round_ > 0 and np.array_equal(weights > 0, inliers):
            break
        inliers = weights > 0
        z = _solve_superquadric(z, data, base, weights, unknowns, tol)
    return z, inliers


def _superquadric_start(q: np.ndarray, unknowns: _Unknowns, robust: bool,
                        max_start_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Best of the six starts (moments and sphere, z axis on each principal direction), each fitted to an even
    subsample of the normalised points ``q``: free parameters and base rotation of the smallest median |residual|."""
    evals, evecs = np.linalg.eigh(np.cov(q.T, bias=True))
    evals, evecs = evals[::-1], _right_handed(evecs[:, ::-1])
    sphere = fit_sphere(q, robust=robust)
    subset = q[::max(1, len(q) // max_start_points)]
    candidates = []
    for centre0, axes0 in [(np.zeros(3), np.sqrt(3.0 * np.maximum(evals, 1e-6))),
                           (sphere.centre, np.full(3, sphere.radius))]:
        for shift in range(3):
            order = np.roll(np.arange(3), -shift)           # cyclic: the rotation stays right-handed
            base = evecs[:, order]
            z0 = np.r_[centre0, np.zeros(3), np.log(np.clip(axes0[order], 1e-3, 20.0)), 0.0, 0.0][unknowns.free]
            z, _ = _reweighted_superquadric(z0, subset, base, unknowns, robust, 0.02, 4, 0, 1e-5)
            r = _superquadric_residual(unknowns.physical(z)[0], subset, base)
            candidates.append((float(np.median(np.abs(r))), z, base))
    _, z, base = min(candidates, key=lambda c: c[0])
    return z, base


def _superquadric_result(z: np.ndarray, q: np.ndarray, base: np.ndarray, unknowns: _Unknowns, robust: bool,
                         mean: np.ndarray, size: float) -> SuperquadricFit:
    """The fit in the input frame and units: inliers and Gauss–Newton standard errors at the solution ``z`` of the
    normalised problem, semi-axes ordered a1 ≥ a2."""
    from scipy.spatial.transform import Rotation

    free = unknowns.free
    x = unknowns.physical(z)[0]
    r, J = _superquadric_residual(x, q, base, jacobian=True)
    inliers = _tukey_weights(r, _mad_scale(r, 1e-9)) > 0 if robust else np.ones(len(q), bool)
    std = np.zeros(11)
    std[free] = np.sqrt(np.clip(np.diag(_covariance(J[inliers][:, free], r[inliers], int(free.sum()))), 0.0, None))

    rotation = base @ Rotation.from_rotvec(x[3:6]).as_matrix()
    axes, axes_std = x[6:9], std[6:9]
    if axes[1] > axes[0]:                           # x ↔ y symmetry: make a1 ≥ a2, keep det +1
        rotation = np.column_stack([rotation[:, 1], rotation[:, 0], -rotation[:, 2]])
        axes, axes_std = axes[[1, 0, 2]], axes_std[[1, 0, 2]]
    return SuperquadricFit(centre=mean + size * x[:3], rotation=rotation, semi_axes=size * axes,
                           eps1=float(x[9]), eps2=float(x[10]),
                           rms=float(size * np.sqrt(np.mean(r[inliers] ** 2))), inliers=inliers,
                           centre_std=size * std[:3], semi_axes_std=size * axes_std)


def fit_superquadric(points: np.ndarray, robust: bool = True, eps: tuple[float, float] | None = None,
                     max_start_points: int = 600, tukey_rounds: int = 5) -> SuperquadricFit:
    """Superquadric through surface ``points`` (N ≥ 11, not coplanar): centre, principal axes, semi-axes and
    shape exponents ε1, ε2 ∈ [0.1, 1.9] minimising the radial distance :func:`superquadric_distance`.

    Starts: the points' principal axes and second moments (semi-axis √(3 λ), exact for a sphere's surface) and the
    robust sphere of :func:`.fitting.fit_sphere` (same axes, ε = 1), each with the superquadric's z axis on each
    of the three principal directions – six starts, each fitted to at most ``max_start_points`` evenly spread
    points; the one with the smallest median |residual| is refined on all points.  The sphere start is what
    keeps the fit stable on a partial surface such as a femoral-head cap (the moments of a cap put the centre
    towards the cap; the sphere fit does not).  No regulariser is added: a prior pulling ε towards 1 that is
    weak enough not to bias box-like shapes did not stabilise smaller caps.  On a cap of a hemisphere or less,
    ε1 and the semi-axis along the opening trade off against the centre (an elongated, slightly squarer shape
    fits the cap as well); pass ``eps=(1, 1)`` there to fit an ellipsoid (exponents fixed).

    Minimisation: :func:`scipy.optimize.least_squares` (Levenberg–Marquardt, exact analytic Jacobian) on
    coordinates centred on the centroid and scaled by the RMS radius of the points, with log semi-axes and
    ε = 1 + 0.9 sin φ so that the problem is unconstrained.  ``robust``: iteratively reweighted least squares,
    three rounds of Cauchy weights on twice the MAD scale of the residuals (a fixed scale, 2 % of the size, for
    the starts), then Tukey's biweight until the inlier set is stable (at most ``tukey_rounds``); ``inliers``
    are the points of non-zero Tukey weight.  ``robust=False`` is plain least squares.  (MINPACK's
    Levenberg–Marquardt needs no LAPACK SVD of the N × 11 Jacobian per step, which with a threaded BLAS on a
    loaded machine was the bulk of the run time of the bounded trust-region solver.)
    """
    points = _finite_points(points, 3, "superquadric fit", 11)
    if _rank(points) < 3:
        raise MobileBodyError("superquadric fit: the surface points are coplanar (or collinear)")
    unknowns = _superquadric_unknowns(eps)
    mean = points.mean(axis=0)
    size = float(np.sqrt(((points - mean) ** 2).sum(axis=1).mean()))
    q = (points - mean) / size          # unit RMS radius: the clip bounds and the starts' 2 % scale are relative
    z, base = _superquadric_start(q, unknowns, robust, max_start_points)
    z, _ = _reweighted_superquadric(z, q, base, unknowns, robust, None, 3, tukey_rounds, 1e-10)
    return _superquadric_result(z, q, base, unknowns, robust, mean, size)


# ----------------------------------------------------------------------------------------------------------- ellipse

@dataclass(frozen=True)
class EllipseFit:
    centre: np.ndarray              # (2,) m
    semi_axes: np.ndarray           # (2,) m, (a, b) with a ≥ b
    angle: float                    # rad in [0, π): direction of the major axis from the first coordinate axis
    rms: float                      # RMS orthogonal distance of the inliers, m
    inliers: np.ndarray             # (N,) bool over the finite input rows
    centre_std: np.ndarray          # (2,) m, from the Gauss–Newton covariance of the inliers
    semi_axes_std: np.ndarray       # (2,) m


def _halir_flusser(xy: np.ndarray) -> np.ndarray:
    """Conic (A, B, C, D, E, F) of A x² + B xy + C y² + D x + E y + F = 0 by Fitzgibbon's direct least-squares
    ellipse fit (constraint 4AC − B² = 1) in the numerically stable form of Halíř & Flusser (1998)."""
    x, y = xy.T
    D1 = np.column_stack([x * x, x * y, y * y])
    D2 = np.column_stack([x, y, np.ones_like(x)])
    S1, S2, S3 = D1.T @ D1, D1.T @ D2, D2.T @ D2
    T = -np.linalg.solve(S3, S2.T)
    M = S1 + S2 @ T
    M = np.vstack([M[2] / 2.0, -M[1], M[0] / 2.0])          # C1⁻¹ M, C1 = [[0, 0, 2], [0, −1, 0], [2, 0, 0]]
    _, vectors = np.linalg.eig(M)
    vectors = np.real(vectors)
    vectors /= np.linalg.norm(vectors, axis=0)
    condition = 4.0 * vectors[0] * vectors[2] - vectors[1] ** 2
    k = int(np.argmax(condition))
    if not condition[k] > 0:
        raise MobileBodyError("ellipse fit: the points do not lie on an ellipse (no elliptic conic fits them)")
    return np.r_[vectors[:, k], T @ vectors[:, k]]


def _conic_to_ellipse(conic: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    A, B, C, D, E, F = conic
    quadratic = np.array([[A, B / 2.0], [B / 2.0, C]])
    centre = np.linalg.solve(2.0 * quadratic, [-D, -E])
    value = F + 0.5 * (D * centre[0] + E * centre[1])
    values, vectors = np.linalg.eigh(quadratic)
    squares = -value / values
    if not np.all(squares > 0):
        raise MobileBodyError("ellipse fit: the points do not lie on an ellipse (the fitted conic is degenerate)")
    semi = np.sqrt(squares)
    major = int(np.argmax(semi))
    angle = float(np.arctan2(vectors[1, major], vectors[0, major]))
    return centre, float(semi[major]), float(semi[1 - major]), angle


def _ellipse_foot(u: np.ndarray, v: np.ndarray, a: float, b: float, iterations: int = 8) -> np.ndarray:
    """Ellipse parameter t of the point (a cos t, b sin t) nearest to (u, v) (ellipse frame): safeguarded
    Newton on d/dt ½|p − e(t)|² from t₀ = atan2(a v, b u), exact for points on the ellipse."""
    t = np.arctan2(a * v, b * u)
    d = a * a - b * b
    curvature_floor = 0.1 * min(a, b) ** 2
    for _ in range(iterations):
        c, s = np.cos(t), np.sin(t)
        gradient = a * u * s - b * v * c - d * s * c
        hessian = a * u * c + b * v * s - d * (c * c - s * s)
        t = t - np.clip(gradient / np.maximum(hessian, curvature_floor), -0.5, 0.5)
    return t


def _ellipse_residual_and_jacobian(x: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed orthogonal distances (positive outside) and their derivatives w.r.t. (cx, cy, a, b, θ); at the
    foot point p − e(t) is normal to the ellipse, so the derivatives at fixed t are exact."""
    cx, cy, a, b, theta = x
    ct, st = np.cos(theta), np.sin(theta)
    dx, dy = xy[:, 0] - cx, xy[:, 1] - cy
    u, v = ct * dx + st * dy, -st * dx + ct * dy
    t = _ellipse_foot(u, v, a, b)
    c, s = np.cos(t), np.sin(t)
    nu, nv = b * c, a * s                               # outward normal in the ellipse frame
    norm = np.hypot(nu, nv)
    nu, nv = nu / norm, nv / norm
    residual = nu * (u - a * c) + nv * (v - b * s)
    J = np.column_stack([-(ct * nu - st * nv), -(st * nu + ct * nv), -nu * c, -nv * s, -(-nu * b * s + nv * a * c)])
    return residual, J


def fit_ellipse(points_2d: np.ndarray, robust: bool = True, tukey_rounds: int = 5) -> EllipseFit:
    """Ellipse through planar outline points (N ≥ 5, not collinear): centre, semi-axes a ≥ b and the major
    axis' angle minimising the orthogonal distances.

    Start: Fitzgibbon's direct least-squares ellipse (Halíř–Flusser form, on centred and scaled coordinates);
    refinement: :func:`scipy.optimize.least_squares` on (centre, a, b, angle) with the orthogonal distance from
    a few Newton steps on the ellipse parameter and its exact Jacobian – a plain pass, then (``robust``) two
    passes with a Cauchy loss on twice the MAD scale and Tukey's biweight (IRLS, at most ``tukey_rounds``, until
    the inlier set is stable); ``inliers`` are the points of non-zero Tukey weight.  Works on arcs (half an
    ellipse is plenty), but outliers lying near the unobserved part of the outline have a large leverage there.
    Fitzgibbon's fit always returns an ellipse: points on a line or a hyperbola give a huge one, which is
    reported as an error.
    """
    from scipy.optimize import least_squares

    points = _finite_points(points_2d, 2, "ellipse fit", 5)
    if _rank(points) < 2:
        raise MobileBodyError("ellipse fit: the points are collinear")
    mean = points.mean(axis=0)
    size = float(np.sqrt(((points - mean) ** 2).sum(axis=1).mean()))
    xy = (points - mean) / size
    centre, a, b, angle = _conic_to_ellipse(_halir_flusser(xy))
    x = np.r_[centre, a, b, angle]
    lower, upper = np.r_[-np.inf, -np.inf, 1e-6, 1e-6, -np.inf], np.full(5, np.inf)
    x = np.clip(x, lower + 1e-9, upper)

    def residual(x):
        return _ellipse_residual_and_jacobian(x, xy)[0]

    def jacobian(x):
        return _ellipse_residual_and_jacobian(x, xy)[1]

    tight = {"bounds": (lower, upper), "xtol": 1e-12, "ftol": 1e-12, "gtol": 1e-12, "max_nfev": 500}
    x = least_squares(residual, x, jac=jacobian, **tight).x
    floor = 1e-12
    inliers = np.ones(len(xy), bool)
    if robust:
        for _ in range(2):
            scale = _mad_scale(residual(x), floor)
            x = least_squares(residual, x, jac=jacobian, loss="cauchy", f_scale=2.0 * scale, **tight).x
        for round_ in range(tukey_rounds):
            r = residual(x)
            weights = np.sqrt(_tukey_weights(r, _mad_scale(r, floor)))
            if round_ > 0 and np.array_equal(weights > 0, inliers):
                break
            inliers = weights > 0
            x = least_squares(lambda x, w=weights: w * residual(x), x,
                              jac=lambda x, w=weights: w[:, None] * jacobian(x), **tight).x
    r, J = _ellipse_residual_and_jacobian(x, xy)
    if robust:
        inliers = _tukey_weights(r, _mad_scale(r, floor)) > 0
    std = np.sqrt(np.clip(np.diag(_covariance(J[inliers], r[inliers], 5)), 0.0, None))
    cx, cy, a, b, angle = x
    if max(a, b) > 1000.0 or not np.all(np.isfinite(x)):
        raise MobileBodyError("ellipse fit: the points do not outline an ellipse (the fitted ellipse is over 1000 "
                              "times larger than their spread: a line or hyperbola)")
    semi_std = std[2:4]
    if b > a:
        a, b, angle, semi_std = b, a, angle + np.pi / 2, semi_std[::-1]
    return EllipseFit(centre=mean + size * np.array([cx, cy]), semi_axes=size * np.array([a, b]),
                      angle=float(np.mod(angle, np.pi)), rms=float(size * np.sqrt(np.mean(r[inliers] ** 2))),
                      inliers=inliers, centre_std=size * std[:2], semi_axes_std=size * semi_std)


@dataclass(frozen=True)
class Ellipse3DFit:
    centre: np.ndarray              # (3,) m
    major_axis: np.ndarray          # (3,) unit, in the plane
    minor_axis: np.ndarray          # (3,) unit, normal × major_axis
    semi_axes: np.ndarray           # (2,) m, (a, b) with a ≥ b
    normal: np.ndarray              # (3,) unit plane normal (sign of ``normal`` if given)
    rms: float                      # RMS in-plane orthogonal distance of the inliers, m
    plane_rms: float                # RMS out-of-plane distance of the inliers, m
    inliers: np.ndarray             # (N,) bool over the finite input rows
    planar: EllipseFit              # the 2-D fit in the plane basis (u, v) = _perpendicular_basis(normal)


def _sign_canonical(vector: np.ndarray) -> np.ndarray:
    return vector if vector[np.argmax(np.abs(vector))] > 0 else -vector


def fit_ellipse_3d(points: np.ndarray, normal: np.ndarray | None = None, robust: bool = True) -> Ellipse3DFit:
    """Ellipse through 3-D outline points (N ≥ 5, not collinear) lying near a plane: the plane is the (Tukey-
    reweighted) least-squares plane of the points, or the plane normal to ``normal`` through their centroid;
    the points are projected onto it and :func:`fit_ellipse` fitted in the basis ``_perpendicular_basis``."""
    points = _finite_points(points, 3, "3-D ellipse fit", 5)
    if _rank(points) < 2:
        raise MobileBodyError("3-D ellipse fit: the points are collinear")
    weights = np.ones(len(points))
    if normal is None:
        for _ in range(30):
            origin, _, vectors = _weighted_pca(points, weights)
            n = _sign_canonical(vectors[:, 2])
            height = (points - origin) @ n
            if not robust:
                break
            new = _tukey_weights(height, _mad_scale(height, 1e-12))
            if np.array_equal(new > 0, weights > 0) and np.allclose(new, weights, atol=1e-9):
                break
            weights = new
    else:
        n = np.asarray(normal, dtype=float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0:
            raise MobileBodyError(f"3-D ellipse fit: normal must be a finite non-zero 3-vector, got {normal!r}")
        n = n / np.linalg.norm(n)
        origin = points.mean(axis=0)
    u, v = _perpendicular_basis(n)
    d = points - origin
    planar = fit_ellipse(np.column_stack([d @ u, d @ v]), robust=robust)
    height = d @ n
    inliers = planar.inliers & (weights > 0)
    major = np.cos(planar.angle) * u + np.sin(planar.angle) * v
    return Ellipse3DFit(centre=origin + planar.centre[0] * u + planar.centre[1] * v, major_axis=major,
                        minor_axis=np.cross(n, major), semi_axes=planar.semi_axes, normal=n, rms=planar.rms,
                        plane_rms=float(np.sqrt(np.mean(height[inliers] ** 2))), inliers=inliers, planar=planar)


# -------------------------------------------------------------------------------------------------------------- axes

@dataclass(frozen=True)
class AxisFit:
    direction: np.ndarray           # (3,) unit (sign: towards ``hint``, else largest component positive)
    point: np.ndarray               # (3,) the line point nearest the inliers' centroid (= that centroid), m
    rms: float                      # RMS distance of the inliers from the line, m (≈ the radius for a shell)
    inliers: np.ndarray             # (N,) bool over the finite input rows
    extent: tuple[float, float]     # (min, max) projection of the inliers on direction, relative to point, m
    direction_std: float            # rad, RMS angular error expected from the sampling (asymptotic PCA)


def _weighted_pca(points: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted centroid, eigenvalues (descending) and eigenvectors (columns) of the weighted covariance."""
    w = weights / weights.sum()
    centre = w @ points
    d = points - centre
    values, vectors = np.linalg.eigh((d * w[:, None]).T @ d)
    return centre, values[::-1], vectors[:, ::-1]


def _orient(direction: np.ndarray, hint) -> np.ndarray:
    if hint is None:
        return _sign_canonical(direction)
    return direction if direction @ np.asarray(hint, dtype=float) >= 0 else -direction


def principal_axis(points: np.ndarray, robust: bool = True, hint: np.ndarray | None = None,
                   iterations: int = 30) -> AxisFit:
    """Robust 3-D line of ``points`` (N ≥ 3, not all coincident): the first principal direction of the points,
    reweighted (Tukey's biweight on a MAD scale) by how far each point's distance from the line is from the
    median distance – so it suits both a thin cloud along a line and a shell around it (a bone shaft's
    cortical surface), and rejects points inside or outside the shell (marrow or soft-tissue leaks).

    ``direction_std`` is the asymptotic standard error of the PCA direction, √(Σₖ E[tₖ² s²] / (n (λ₁ − λₖ)²)),
    summed over the two perpendicular directions k (t: along, sₖ: across coordinates of the inliers)."""
    points = _finite_points(points, 3, "principal axis", 3)
    if _rank(points) < 1:
        raise MobileBodyError("principal axis: all points coincide")
    weights = np.ones(len(points))
    for _ in range(iterations):
        centre, values, vectors = _weighted_pca(points, weights)
        d = points - centre
        along = d @ vectors[:, 0]
        distance = np.linalg.norm(d - np.outer(along, vectors[:, 0]), axis=1)
        if not robust:
            break
        residual = distance - np.median(distance)
        new = _tukey_weights(residual, _mad_scale(residual, 1e-12 * (1.0 + np.sqrt(values[0]))))
        if new.sum() <= 0 or (np.array_equal(new > 0, weights > 0) and np.allclose(new, weights, atol=1e-9)):
            break
        weights = new
    inliers = weights > 0
    direction = _orient(vectors[:, 0], hint)
    along = d[inliers] @ vectors[:, 0]
    variance = sum(np.mean((along * (d[inliers] @ vectors[:, k])) ** 2) / (values[0] - values[k]) ** 2
                   for k in (1, 2)) / max(int(inliers.sum()), 1) if values[0] > values[1] else np.inf
    projection = d[inliers] @ direction
    return AxisFit(direction=direction, point=centre, rms=float(np.sqrt(np.mean(distance[inliers] ** 2))),
                   inliers=inliers, extent=(float(projection.min()), float(projection.max())),
                   direction_std=float(np.sqrt(variance)))


@dataclass(frozen=True)
class ShaftAxisFit:
    direction: np.ndarray           # (3,) unit (sign of ``axis_guess`` if given)
    point: np.ndarray               # (3,) the axis point at the centroid of the used slice centres, m
    rms: float                      # RMS distance of the used slice centres from the axis, m
    direction_std: float            # rad, as AxisFit.direction_std for the line through the slice centres
    centres: np.ndarray             # (K, 3) cross-section centres, m
    radii: np.ndarray               # (K,) cross-section radii, m (circle fit, or mean distance from the centroid)
    positions: np.ndarray           # (K,) slice positions along direction, relative to point, m
    circle: np.ndarray              # (K,) bool: centre from the circle fit (False: fallback to the centroid)
    used: np.ndarray                # (K,) bool: slice centre an inlier of the line fit
    mean_radius: float              # m, over the used slices
    min_radius: float               # m, over the used slices (×2: the smallest diameter of §4.2)


def _fit_circle_2d(xy: np.ndarray, robust: bool, iterations: int = 20) -> tuple[np.ndarray, float] | None:
    """Circle by the algebraic (Kåsa) fit, refined by Gauss–Newton on the orthogonal distances with Tukey
    weights (as :func:`.fitting.fit_sphere`); None where the points define no circle (too few, straight)."""
    if len(xy) < 6 or _rank(xy) < 2:
        return None
    A = np.column_stack([2.0 * xy, np.ones(len(xy))])
    solution, _, rank, _ = np.linalg.lstsq(A, (xy ** 2).sum(axis=1), rcond=None)
    centre = solution[:2]
    square = solution[2] + centre @ centre
    if rank < 3 or not square > 0:
        return None
    radius = float(np.sqrt(square))
    weights = np.ones(len(xy))
    for _ in range(iterations):
        d = xy - centre
        distance = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
        residual = distance - radius
        if robust:
            weights = _tukey_weights(residual, _mad_scale(residual, 1e-12 * radius))
        w = np.sqrt(weights)
        J = np.column_stack([-d / distance[:, None], -np.ones(len(xy))])
        step = np.linalg.lstsq(J * w[:, None], -residual * w, rcond=None)[0]
        centre, radius = centre + step[:2], radius + step[2]
        if np.abs(step).max() < 1e-12 * radius:
            break
    spread = float(np.linalg.norm(xy - xy.mean(axis=0), axis=1).max())
    if not (np.all(np.isfinite(centre)) and 0 < radius < 10.0 * spread):
        return None
    return centre, float(radius)


def shaft_axis(points: np.ndarray, axis_guess: np.ndarray | None = None, lo: float = 0.2, hi: float = 0.8,
               slice_width: float | None = None, robust: bool = True, iterations: int = 5) -> ShaftAxisFit:
    """Axis of a bone shaft: the line through the centres of cross-sectional slices of its surface points.

    The points are projected on ``axis_guess`` (default: :func:`principal_axis` of all points); the part
    between the fractions ``lo`` and ``hi`` of their extent, counted along the guess (0 at the end it points
    away from; the 0.5th–99.5th percentile range, so that a few leaked points do not stretch it), is cut into
    slices ``slice_width`` thick (default: ten slices).  Each
    slice's points are projected on the plane normal to the current axis and a circle is fitted (algebraic
    start, robust Gauss–Newton: a shaft is a tube, and a circle's centre is unbiased by an uneven or partial
    coverage of the wall); where no circle fits, the slice centroid is used.  A robust line
    (:func:`principal_axis`) through the slice centres gives the axis, and the slicing is repeated along it
    (``iterations`` at most) so that the cross-sections are perpendicular to the final axis and the radii are
    true.  Unlike PCA of the whole bone, the result is not biased by the condyles or the head.
    """
    points = _finite_points(points, 3, "shaft axis", 20)
    if _rank(points) < 3:
        raise MobileBodyError("shaft axis: the surface points are coplanar (or collinear)")
    if not 0.0 <= lo < hi <= 1.0:
        raise MobileBodyError(f"shaft axis: need 0 ≤ lo < hi ≤ 1, got lo={lo}, hi={hi}")
    if slice_width is not None and not slice_width > 0:
        raise MobileBodyError(f"shaft axis: slice_width must be positive, got {slice_width}")
    if axis_guess is None:
        guess = principal_axis(points, robust=robust).direction
    else:
        guess = np.asarray(axis_guess, dtype=float)
        if guess.shape != (3,) or not np.all(np.isfinite(guess)) or np.linalg.norm(guess) == 0:
            raise MobileBodyError(f"shaft axis: axis_guess must be a finite non-zero 3-vector, got {axis_guess!r}")
        guess = guess / np.linalg.norm(guess)
    direction, origin = guess, points.mean(axis=0)
    for _ in range(iterations):
        u, v = _perpendicular_basis(direction)
        d = points - origin
        t = d @ direction
        t_min, t_max = np.percentile(t, [0.5, 99.5])
        start, stop = t_min + lo * (t_max - t_min), t_min + hi * (t_max - t_min)
        width = (stop - start) / 10.0 if slice_width is None else float(slice_width)
        count = max(int(np.floor((stop - start) / width + 1e-9)), 1)
        start += 0.5 * ((stop - start) - count * width)           # centre the slices in the window
        index = np.floor((t - start) / width).astype(int)
        centres, radii, circle = [], [], []
        for k in range(count):
            member = index == k
            if member.sum() < 3:
                continue
            planar = np.column_stack([d[member] @ u, d[member] @ v])
            fitted = _fit_circle_2d(planar, robust)
            if fitted is None:
                centre2 = planar.mean(axis=0)
                radius = float(np.linalg.norm(planar - centre2, axis=1).mean())
            else:
                centre2, radius = fitted
            centres.append(origin + centre2[0] * u + centre2[1] * v + t[member].mean() * direction)
            radii.append(radius)
            circle.append(fitted is not None)
        if len(centres) < 2:
            raise MobileBodyError(f"shaft axis: fewer than 2 populated slices between lo={lo} and hi={hi}")
        centres = np.array(centres)
        line = principal_axis(centres, robust=robust and len(centres) >= 4, hint=guess)
        change = np.arccos(np.clip(abs(line.direction @ direction), -1.0, 1.0))
        direction, origin = line.direction, line.point
        if change < 1e-9:
            break
    radii, circle, used = np.array(radii), np.array(circle), line.inliers
    good = used & circle if (used & circle).any() else used
    return ShaftAxisFit(direction=line.direction, point=line.point, rms=line.rms, direction_std=line.direction_std,
                        centres=centres, radii=radii, positions=(centres - line.point) @ line.direction,
                        circle=circle, used=used, mean_radius=float(radii[good].mean()),
                        min_radius=float(radii[good].min()))
