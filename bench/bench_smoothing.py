"""Smoothing a 60-marker × 3000-frame trial: MobileBody's batched self-tuning smoother against a per-marker loop
over filterpy's KalmanFilter + rts_smoother (the same model and noise levels), on one core.

Prints the time of ``smooth`` (tuning included), the filterpy loop's time, their ratio, and the largest
difference between the two results; then the Butterworth alternative (``butterworth_smooth``: Winter's residual
analysis, per-series cut-offs) in marker-samples per second beside one plain vectorised ``scipy.signal.filtfilt``
of the same array at one cut-off (median of 5 calls, with their range).
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.signal  # noqa: E402
from _timing import timings  # noqa: E402
from filterpy.common import Q_continuous_white_noise  # noqa: E402
from filterpy.kalman import KalmanFilter  # noqa: E402

from mobilebody.preprocess import butterworth_smooth, smooth  # noqa: E402
from mobilebody.preprocess.butterworth import _CORRECTION  # noqa: E402
from mobilebody.preprocess.kalman import transition_matrix  # noqa: E402
from mobilebody.preprocess.smoothing import _diffuse_prior  # noqa: E402


def trial(n_markers=60, T=3000, rate=100.0, seed=0):
    """Gait-like trajectories (progression + stride harmonics), 0.7 mm noise, gaps in a sixth of the markers."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / rate
    x = np.zeros((T, n_markers * 3))
    for j in range(x.shape[1]):
        x[:, j] = rng.uniform(-1.3, 1.3) * t
        stride = rng.uniform(0.8, 1.1)
        for h in range(1, 9):
            x[:, j] += 0.06 / h ** 2.5 * np.sin(2 * np.pi * h * stride * t + rng.uniform(0, 2 * np.pi))
    x = (x + rng.normal(scale=7e-4, size=x.shape)).reshape(T, n_markers, 3)
    for m in range(0, n_markers, 6):
        for start in rng.integers(100, T - 100, size=2):
            x[start:start + rng.integers(3, 20), m] = np.nan
    return x, rate


def filterpy_loop(x, rate, q, r):
    """The reference way: one KalmanFilter per coordinate, batch_filter + rts_smoother."""
    T, N, _ = x.shape
    dt = 1.0 / rate
    out = np.full_like(x, np.nan)
    for m in range(N):
        for c in range(3):
            z = x[:, m, c]
            first = int(np.flatnonzero(np.isfinite(z))[0])
            kf = KalmanFilter(dim_x=3, dim_z=1)
            kf.F = transition_matrix(dt)
            kf.H = np.eye(1, 3)
            kf.Q = Q_continuous_white_noise(dim=3, dt=dt, spectral_density=q[m] / dt)
            kf.R = np.array([[r[m]]])
            kf.x = np.array([[z[first]], [0.0], [0.0]])
            kf.P = _diffuse_prior(np.array([r[m]]), 3, dt)[0]
            zs = [None if not np.isfinite(v) else np.array([[v]]) for v in z[first:]]
            means, covs, _, _ = kf.batch_filter(zs, update_first=True)
            xs, _, _, _ = kf.rts_smoother(means, covs)
            out[first:, m, c] = xs[:, 0, 0]
    return out


def median_seconds(fn, repeat=5):
    """Median, fastest and slowest wall-clock time (s) of ``repeat`` calls of ``fn`` after a warm-up call."""
    times = timings(fn, repeat)
    return float(np.median(times)), min(times), max(times)


def butterworth_line(x, rate):
    """butterworth_smooth's marker-samples/s beside one vectorised filtfilt (6 Hz) of the same array."""
    samples = x.shape[0] * x.shape[1]
    b, a = scipy.signal.butter(2, 6.0 * _CORRECTION, fs=rate)
    flat = np.nan_to_num(x.reshape(x.shape[0], -1))
    ours = median_seconds(lambda: butterworth_smooth(x, rate))
    plain = median_seconds(lambda: scipy.signal.filtfilt(b, a, flat, axis=0))
    print(f"butterworth_smooth (residual cut-offs):     {ours[0]:8.3f} s = {samples / ours[0] / 1e6:.2f}M "
          f"marker-samples/s ({samples / ours[2] / 1e6:.2f}-{samples / ours[1] / 1e6:.2f}; median of 5)")
    print(f"one vectorised scipy.signal.filtfilt:       {plain[0]:8.3f} s = {samples / plain[0] / 1e6:.2f}M "
          f"marker-samples/s ({samples / plain[2] / 1e6:.2f}-{samples / plain[1] / 1e6:.2f}); butterworth_smooth "
          f"costs {ours[0] / plain[0]:.0f} of them")


def main():
    x, rate = trial()
    smooth(x[:300], rate)                      # warm-up (imports, caches)
    times = []
    for _ in range(5):
        start = time.perf_counter()
        result = smooth(x, rate)
        times.append(time.perf_counter() - start)
    ours = min(times)
    start = time.perf_counter()
    reference = filterpy_loop(x, rate, result.process_noise, result.measurement_noise ** 2)
    theirs = time.perf_counter() - start
    both = np.isfinite(result.position) & np.isfinite(reference)
    difference = np.abs(result.position[both] - reference[both]).max()
    print(f"trial: {x.shape[1]} markers x {x.shape[0]} frames at {rate:g} Hz, "
          f"{int(np.isnan(x[..., 0]).any(axis=0).sum())} markers with gaps")
    print(f"mobilebody smooth (self-tuning, batched):   {ours:8.3f} s  (best of 5; target <= 0.2 s)")
    print(f"filterpy KalmanFilter + rts_smoother loop:  {theirs:8.3f} s  (same q, r; no tuning)")
    print(f"speed-up: {theirs / ours:.0f}x   largest position difference: {difference:.1e} m")
    butterworth_line(x, rate)


if __name__ == "__main__":
    main()
