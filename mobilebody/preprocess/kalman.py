"""Batched Kalman filter and Rauch–Tung–Striebel smoother for marker coordinates.

Each coordinate series is an independent linear-Gaussian state-space model with the state
``x = [p, ṗ, p̈]`` (acceleration driven by continuous white jerk), or ``[p, ṗ, p̈, p⃛]`` with ``order=4``
(continuous white snap), and the measurement ``z = p + v``, ``v ~ N(0, r)``:

    x_k = F x_{k-1} + w_k,   w_k ~ N(0, Q),   Q = q Q₁,   Q₁[i, j] = Δt^(a+b) / ((a+b+1) a! b!)
    z_k = H x_k + v_k,       H = [1, 0, 0]

with ``a = n-1-i``, ``b = n-1-j``: the exact sampling of the continuous-time process (filterpy's
``Q_continuous_white_noise(dim, Δt, spectral_density=q / Δt)``), so ``q`` is the variance of the highest state's
increment per sample.  The sampled continuous process is time-reversible, which makes the smoother's derivatives
zero-phase; the piecewise-constant noise model (filterpy's ``Q_discrete_white_noise``) is not, and its smoothed
accelerations lag by half a sample (5° at 2.7 Hz and 100 Hz: 8 % of a gait harmonic's acceleration).  All series are filtered together: the loops
run over samples only, each step acting on arrays of shape ``(B, n, n)`` for ``B`` series (markers × coordinates,
or markers × coordinates × candidate noise levels during tuning).  Missing samples (NaN) get no update, so gaps
are bridged by prediction with growing variance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["transition_matrix", "process_noise", "rts_smooth", "KalmanResult"]


def transition_matrix(dt: float, order: int = 3) -> np.ndarray:
    """``F`` of the constant-acceleration (order 3) or constant-jerk (order 4) model, shape (order, order)."""
    if order not in (3, 4):
        raise ValueError(f"Expected `order` 3 or 4, got {order}")
    F = np.eye(order)
    for i in range(order):
        for j in range(i + 1, order):
            F[i, j] = dt ** (j - i) / np.prod(np.arange(1, j - i + 1))
    return F


def process_noise(dt: float, order: int = 3) -> np.ndarray:
    """``Q₁`` of continuous white noise on the highest state, scaled so that its own increment per sample has
    variance 1 (filterpy's ``Q_continuous_white_noise(order, dt, spectral_density=1 / dt)``)."""
    if order not in (3, 4):
        raise ValueError(f"Expected `order` 3 or 4, got {order}")
    power = order - 1 - np.arange(order)                                   # a = n-1-i
    factorial = np.array([float(np.prod(np.arange(1, k + 1))) for k in power])
    total = power[:, None] + power[None, :]
    return dt ** total / ((total + 1) * factorial[:, None] * factorial[None, :])


@dataclass(frozen=True)
class KalmanResult:
    """Smoothed states and their standard deviations for ``B`` series of ``T`` samples.

    Attributes
    ----------
    state : ndarray, shape (B, T, n)
        Smoothed ``[p, ṗ, p̈(, p⃛)]``.
    std : ndarray, shape (B, T, n)
        Standard deviations (square roots of the diagonal of the smoothed covariance).
    loglik : ndarray, shape (B,)
        Innovation log-likelihood of the measurements, ``Σ_k -½ (log 2π S_k + y_k² / S_k)`` over valid samples.
    filtered : ndarray, shape (B, T, n)
        Forward-pass (filtered) states.
    """

    state: np.ndarray
    std: np.ndarray
    loglik: np.ndarray
    filtered: np.ndarray


def _initial_state(z: np.ndarray, valid: np.ndarray, R: np.ndarray, n: int, x0, P0):
    """The filter's start ``(x (B, n), P (B, n, n))``: the given ones, else the first valid measurement with zero
    derivatives and ``diag(r, (1 m/s)², (10 m/s²)², (1000 m/s³)²)`` (diffuse derivatives)."""
    B = z.shape[0]
    if x0 is None:
        first = np.where(valid.any(axis=1), np.argmax(valid, axis=1), 0)
        x0 = np.zeros((B, n))
        x0[:, 0] = np.where(valid.any(axis=1), z[np.arange(B), first], 0.0)
    if P0 is None:
        P0 = np.diag([1.0, 1.0, 100.0, 1e6][:n])
        P0 = np.broadcast_to(P0, (B, n, n)).copy()
        P0[:, 0, 0] = R
    return np.array(x0, dtype=float).reshape(B, n), np.broadcast_to(np.asarray(P0, float), (B, n, n)).copy()


def rts_smooth(z: np.ndarray, dt: float, q: np.ndarray | float, r: np.ndarray | float, *, order: int = 3,
               x0: np.ndarray | None = None, P0: np.ndarray | None = None, smooth: bool = True) -> KalmanResult:
    """Kalman filter + RTS smoother of ``B`` independent series (Rauch, Tung & Striebel 1965).

    Parameters
    ----------
    z : ndarray, shape (B, T)
        Measurements (m); NaN where missing.
    dt : float, s
    q : float or ndarray, shape (B,)
        Process-noise variance of the highest state's increment per step (filterpy ``var``).
    r : float or ndarray, shape (B,)
        Measurement-noise variance (m²).
    x0 : ndarray, shape (B, n), optional
        Initial state at sample 0; default: the first valid measurement, zero derivatives.
    P0 : ndarray, shape (B, n, n) or (n, n), optional
        Initial covariance; default ``diag(r, (1 m/s)², (10 m/s²)², (1000 m/s³)²)`` (diffuse derivatives).
    smooth : bool
        Run the backward pass (False: filtered states only, for likelihood evaluation).
    """
    z = np.asarray(z, dtype=float)
    if z.ndim != 2:
        raise ValueError(f"Expected `z` to have shape (B, T), got {z.shape}")
    B, T = z.shape
    n = order
    F = transition_matrix(dt, order)
    Q = np.broadcast_to(np.asarray(q, float), (B,))[:, None, None] * process_noise(dt, order)[None]
    R = np.broadcast_to(np.asarray(r, float), (B,)).copy()
    valid = np.isfinite(z)
    x, P = _initial_state(z, valid, R, n, x0, P0)

    xs_prior = np.empty((T, B, n))
    Ps_prior = np.empty((T, B, n, n))
    xs = np.empty((T, B, n))
    Ps = np.empty((T, B, n, n))
    loglik = np.zeros(B)
    Ft = F.T
    for k in range(T):
        if k > 0:  # predict: x⁻ = F x,  P⁻ = F P Fᵀ + Q
            x = x @ Ft
            P = F @ P @ Ft + Q
        xs_prior[k], Ps_prior[k] = x, P
        zk = z[:, k]
        ok = valid[:, k]
        # update with H = [1, 0, ...]: y = z - x₀,  S = P₀₀ + r,  K = P[:, 0] / S, and the Joseph form
        # P ← (I - K H) P (I - K H)ᵀ + K r Kᵀ = P - K P₀ᵀ - P₀ Kᵀ + (P₀₀ + r) K Kᵀ  (P₀ = first column of P)
        S = P[:, 0, 0] + R
        y = np.where(ok, zk - x[:, 0], 0.0)
        K = P[:, :, 0] / S[:, None]
        K[~ok] = 0.0
        x = x + K * y[:, None]
        P0col = P[:, :, 0]
        KP = K[:, :, None] * P0col[:, None, :]
        P = P - KP - np.swapaxes(KP, 1, 2) + S[:, None, None] * K[:, :, None] * K[:, None, :]
        P = 0.5 * (P + np.swapaxes(P, 1, 2))   # F's triple eigenvalue 1 would let antisymmetric rounding grow
        loglik -= np.where(ok, 0.5 * (np.log(2 * np.pi * S) + y * y / S), 0.0)
        xs[k], Ps[k] = x, P

    filtered = np.transpose(xs, (1, 0, 2))
    if not smooth:
        std = np.sqrt(np.maximum(np.diagonal(Ps, axis1=2, axis2=3), 0.0))
        return KalmanResult(filtered, np.transpose(std, (1, 0, 2)), loglik, filtered)

    xs_s = xs.copy()
    Ps_s = Ps.copy()
    for k in range(T - 2, -1, -1):
        # C = P_k Fᵀ (P⁻_{k+1})⁻¹;  x̂_k = x_k + C (x̂_{k+1} - x⁻_{k+1});  P̂_k = P_k + C (P̂_{k+1} - P⁻_{k+1}) Cᵀ
        C = Ps[k] @ Ft @ np.linalg.inv(Ps_prior[k + 1])
        xs_s[k] = xs[k] + np.einsum("bij,bj->bi", C, xs_s[k + 1] - xs_prior[k + 1])
        Ps_s[k] = Ps[k] + C @ (Ps_s[k + 1] - Ps_prior[k + 1]) @ C.transpose(0, 2, 1)
    std = np.sqrt(np.maximum(np.diagonal(Ps_s, axis1=2, axis2=3), 0.0))
    return KalmanResult(np.transpose(xs_s, (1, 0, 2)), np.transpose(std, (1, 0, 2)), loglik, filtered)
