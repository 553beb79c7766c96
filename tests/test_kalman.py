"""Batched Kalman/RTS smoother against filterpy (the reference) and against known truth."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter

from mobilebody.preprocess.kalman import process_noise, rts_smooth, transition_matrix


def _filterpy_smooth(z, dt, q, r, order, x0, P0):
    kf = KalmanFilter(dim_x=order, dim_z=1)
    kf.F = transition_matrix(dt, order)
    kf.H = np.eye(1, order)
    kf.Q = Q_continuous_white_noise(dim=order, dt=dt, spectral_density=q / dt)
    kf.R = np.array([[r]])
    kf.x = x0.reshape(order, 1).copy()
    kf.P = P0.copy()
    zs = [None if not np.isfinite(v) else np.array([[v]]) for v in z]
    # filterpy predicts before each update; our sample 0 is updated without a prediction (update_first)
    means, covs, _, _ = kf.batch_filter(zs, update_first=True)
    xs, Ps, _, _ = kf.rts_smoother(means, covs)
    return means[:, :, 0], xs[:, :, 0], np.sqrt(np.diagonal(Ps, axis1=1, axis2=2))


@pytest.mark.parametrize("order", [3, 4])
def test_matrices_equal_filterpy(order):
    dt = 0.01
    np.testing.assert_allclose(process_noise(dt, order) * 2.5, Q_continuous_white_noise(order, dt, 2.5 / dt),
                               rtol=1e-12, atol=0)
    F = transition_matrix(dt, order)
    np.testing.assert_allclose(F[0, 2], dt ** 2 / 2, rtol=1e-15)


@pytest.mark.parametrize("order", [3, 4])
def test_agrees_with_filterpy_including_gaps(order):
    rng = np.random.default_rng(11)
    B, T, dt = 5, 240, 1 / 100
    t = np.arange(T) * dt
    truth = 0.3 * np.sin(2 * np.pi * 1.1 * t)[None] + rng.normal(size=(B, 1)) * 0.1
    z = truth + rng.normal(scale=7e-4, size=(B, T))
    z[1, 50:70] = np.nan
    z[3, 100:101] = np.nan
    z[4, 200:] = np.nan
    q = np.array([1.0, 10.0, 100.0, 1e3, 30.0]) * (10.0 if order == 4 else 1.0)   # order 4: q of the snap increment, gait-like range
    r = np.array([5e-7, 1e-6, 2e-7, 5e-7, 1e-6])
    x0 = np.zeros((B, order))
    x0[:, 0] = z[:, 0]
    P0 = np.diag([1e-4, 1.0, 100.0, 1e4][:order])
    ours = rts_smooth(z, dt, q, r, order=order, x0=x0, P0=P0)
    for b in range(B):
        filtered, smoothed, std = _filterpy_smooth(z[b], dt, q[b], r[b], order, x0[b], P0)
        # compared where MobileBody reports values: up to the last valid sample (no extrapolation after it)
        span = slice(0, np.flatnonzero(np.isfinite(z[b]))[-1] + 1)
        filtered, smoothed, std = filtered[span], smoothed[span], std[span]
        for j in range(order):
            # 1e-9 of each state's range, in its own unit (m, m/s, m/s², m/s³) for the default model.  The
            # covariances of the jerk option have condition numbers ~1e10, so the last digits of its
            # derivatives and standard deviations depend on the order of floating-point operations: 1e-7, 1e-6.
            jerk_model = order == 4
            state_tol = 1e-7 if jerk_model and j > 0 else 1e-9
            std_tol = 1e-6 if jerk_model else 1e-9
            np.testing.assert_allclose(ours.filtered[b, span, j], filtered[:, j], rtol=state_tol,
                                       atol=state_tol * np.abs(filtered[:, j]).max())
            np.testing.assert_allclose(ours.state[b, span, j], smoothed[:, j], rtol=state_tol,
                                       atol=state_tol * np.abs(smoothed[:, j]).max())
            np.testing.assert_allclose(ours.std[b, span, j], std[:, j], rtol=std_tol, atol=std_tol * std[:, j].max())


def test_likelihood_chosen_noise_bridges_a_gap():
    """Known truth: the innovation likelihood picks the process noise, and the 0.2 s gap is bridged closely."""
    dt = 0.01
    t = np.arange(300) * dt
    truth = 0.2 * np.sin(2 * np.pi * t) + 0.05 * t ** 2
    true_velocity = 0.2 * 2 * np.pi * np.cos(2 * np.pi * t) + 0.1 * t
    rng = np.random.default_rng(2)
    z = truth + rng.normal(scale=5e-4, size=t.size)
    z[120:140] = np.nan                                   # 0.2 s gap
    candidates = np.array([0.01, 0.1, 1.0, 10.0, 100.0])
    trial = rts_smooth(np.repeat(z[None], candidates.size, 0), dt, q=candidates, r=(5e-4) ** 2, smooth=False)
    q = candidates[np.argmax(trial.loglik)]
    result = rts_smooth(z[None], dt, q=q, r=(5e-4) ** 2)
    position, sigma = result.state[0, :, 0], result.std[0, :, 0]
    assert sigma[130] > 3 * sigma[100]                    # uncertainty peaks inside the gap
    error = np.abs(position[120:140] - truth[120:140])
    assert error.max() < 3 * sigma[120:140].max()
    assert error.max() < 1e-3                             # m, over a 0.2 s bridge
    velocity_rms = np.sqrt(np.mean((result.state[0, 20:-20, 1] - true_velocity[20:-20]) ** 2))
    assert velocity_rms < 0.01                            # m/s, against a signal of 0.9 m/s RMS


def test_loglik_peaks_near_true_noise():
    """The innovation likelihood is highest near the measurement noise the data were made with."""
    rng = np.random.default_rng(5)
    dt = 0.01
    t = np.arange(1000) * dt
    z = 0.1 * np.sin(2 * np.pi * 0.8 * t) + rng.normal(scale=1e-3, size=t.size)
    candidates = np.array([0.25, 0.5, 1.0, 2.0, 4.0]) * 1e-3
    result = rts_smooth(np.repeat(z[None], 5, 0), dt, q=5.0, r=candidates ** 2, smooth=False)
    assert candidates[np.argmax(result.loglik)] == pytest.approx(1e-3)
