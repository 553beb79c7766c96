"""Self-tuning Kalman/RTS smoothing of marker trajectories with velocities, accelerations and uncertainties.

Model (per coordinate; see :mod:`mobilebody.preprocess.kalman`): state ``[p, ṗ, p̈]`` driven by continuous
white jerk (``order=4`` adds the jerk state, driven by white snap), measurement ``z = p + v``.  ``q`` is the
variance of the highest state's increment per sample (filterpy's ``Q_continuous_white_noise`` with spectral
density ``q / Δt``) and ``r = σ²`` the measurement variance.  The smoother is the Rauch–Tung–Striebel smoother of
this model, exactly (it equals :func:`~mobilebody.preprocess.kalman.rts_smooth`, which equals filterpy, to 1e-9);
the continuous model makes its derivatives zero-phase.

Tuning without reference data (issue 29).  The ratio ``λ = q / r`` sets the bandwidth: in steady state the
smoother is the Wiener filter ``H = 1 / (1 + (ω / ω₀)^(2n))`` with ``ω₀ = (λ / Δt²)^(1/2n)``.  By default
(``bandwidth="acceleration"``) λ minimises Stein's unbiased estimate of the smoothed acceleration's squared
error, computed on the Hann-tapered periodogram of the data with the noise level ``r`` taken from the top of the
band (:func:`_tune_acceleration`), each marker's risk pooled with the trial's; the stated standard deviations are
the same estimate's, spread in time by the residuals (:func:`_expected_errors`).  On three gait harmonics its
acceleration error is 6 % against 9 % for the best Butterworth cut-off chosen with the truth, and 21 % for the
maximum-likelihood bandwidth, which remains as ``bandwidth="likelihood"``: Whittle's frequency-domain likelihood
with ``r`` in closed form, ``r = mean(I / (λ A + B))``.  With a fixed ``σ`` (e.g. 0.7 mm, typical of optical
markers) ``q = λ σ²``.

Speed.  The covariance recursion does not depend on the data.  It equals its steady state (a discrete Riccati
solution) except for a transient after the start of each segment and around each gap; only those transient
samples are computed step by step (all markers together) and stored sparsely.  In the data passes the same
transient samples are stepped; between them the filter and the smoother are linear time-invariant and run as
first-order recursions of their modes in compiled code (``scipy.signal.lfilter`` for the real modes,
``sosfilt`` for the complex ones), so time and memory are linear in the trial's length.

Gaps up to ``max_gap`` seconds are bridged by prediction (the variance grows through the gap); longer gaps
split the trajectory into independent segments and stay NaN, as do the samples before the first and after the
last valid sample (no extrapolation).  They are listed in :attr:`Smoothed.unbridged_gaps`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import partial

import numpy as np
import scipy.linalg
import scipy.signal
import scipy.special

from ..errors import MobileBodyError
from ..threads import run_all
from .columns import checked_points, passed_through
from .kalman import process_noise as _unit_process_noise
from .kalman import transition_matrix

#: the fewest frames the smoothers tune themselves on (a trial's noise and bandwidth need a few dozen samples)
MIN_FRAMES = 16

__all__ = ["smooth", "smooth_trial", "describe_gaps", "Smoothed", "GapReport", "DEFAULT_MEASUREMENT_NOISE",
           "PREFILTERED_SLOPE", "IMPACT_WINDOW"]

#: Default measurement noise (standard deviation per coordinate) of optical markers, m.
DEFAULT_MEASUREMENT_NOISE = 0.7e-3

_CONVERGED = 1e-12      # relative deviation from the steady state below which a covariance is stationary

#: seconds before and after an impact (a foot strike) where the smoother's bandwidth may rise, and the length
#: of the raised-cosine ramps outside them: the strike's deceleration and the soft tissue's wobble after it
IMPACT_WINDOW = (0.02, 0.15)
IMPACT_RAMP = 0.02
_IMPACT_FACTORS = 2.0 ** (np.arange(1, 5) / 4)      # bandwidths tried there, × the trial's: 1.19 … 2
#: weight of the pooled windowed risk against a series' own: a series' windows hold few samples, so its own risk
#: curve is noisy and alone it would widen the bandwidth of smooth data by chance
_IMPACT_POOLING = 10.0


@dataclass(frozen=True)
class GapReport:
    """A run of missing samples of one marker (or coordinate): ``length`` samples from sample ``first``."""

    marker: int
    first: int
    length: int


@dataclass(frozen=True)
class Smoothed:
    """Result of :func:`smooth`; arrays have the shape of the input ``(T, ...)``, SI units.

    The arrays are views of the smoother's own storage (time last in memory), so one field kept alive keeps all
    the states (``np.array(field)`` to keep it alone); the standard deviations are read-only where a marker's
    coordinates share one (``tune="marker"``), which is stored once.

    Attributes
    ----------
    position, velocity, acceleration : ndarray
        Smoothed estimates (m, m/s, m/s² for marker data); NaN where not estimated.
    position_std, velocity_std, acceleration_std : ndarray
        Their standard deviations.  Tuned (the default): the expected error estimated from the data's spectrum
        and spread in time by the residuals, so that ±1σ covers about two thirds of the errors; with given
        noise levels: the model's smoothed covariance.
    jerk, jerk_std : ndarray or None
        With ``order=4`` only.
    process_noise : ndarray, shape (M,)
        ``q`` of each marker (variance of the highest state's increment per sample).
    measurement_noise : ndarray, shape (M,)
        ``σ`` of each marker (m), given or estimated.
    cutoff : ndarray, shape (M,), Hz
        Equivalent low-pass cut-off ``ω₀ / 2π`` of the chosen bandwidth (for comparison with Butterworth).
    loglik : ndarray, shape (M,)
        Steady-state innovation log-likelihood at the chosen noise levels (``bandwidth="likelihood"``; else NaN).
    noise_slope : float
        Exponent β of the noise spectrum ``∝ ω^β`` over the upper half band, pooled over the markers (0: white;
        the bundled Vicon and Qualisys walks: -0.8 to -2.4; below ``PREFILTERED_SLOPE`` = -4 the data went
        through a low-pass already, and the smoother then removes next to nothing).  NaN with
        ``bandwidth="likelihood"``.
    bridged_gaps, unbridged_gaps : tuple of GapReport
        Interior gaps filled by the smoother, and gaps longer than ``max_gap`` left NaN.
    rate : float, Hz
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    position_std: np.ndarray
    velocity_std: np.ndarray
    acceleration_std: np.ndarray
    jerk: np.ndarray | None
    jerk_std: np.ndarray | None
    process_noise: np.ndarray
    measurement_noise: np.ndarray
    cutoff: np.ndarray
    loglik: np.ndarray
    noise_slope: float
    bridged_gaps: tuple[GapReport, ...]
    unbridged_gaps: tuple[GapReport, ...]
    rate: float


# ----------------------------------------------------------------------------------------------- structure
#: work on series shorter than this (samples; steady stretches: on average) runs in the calling thread: handing
#: a task to a thread costs more than such a series' filtering (a 3,000-frame trial is slower on two threads)
PARALLEL_SAMPLES = 8_000


def _zeroed(values: np.ndarray, keep: np.ndarray, order: str) -> np.ndarray:
    """``np.where(keep, values, 0.0)`` as a copy in memory ``order`` zeroed in place, several times faster than
    ``np.where`` with the mask ``keep`` broadcast over the coordinates."""
    out = np.array(values, order=order)
    out[~np.broadcast_to(keep, out.shape)] = 0.0
    return out


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Starts and ends (exclusive) of the runs of True in each row of a (G, T) mask, as flat arrays + row."""
    padded = np.pad(mask.astype(np.int8), ((0, 0), (1, 1)))
    d = np.diff(padded, axis=1)
    # one scan for all changes (few), then split by sign: row-major order, so each row's runs are in time order
    change = np.flatnonzero(d)
    rows, where = np.divmod(change, d.shape[1])
    rise = d.ravel()[change] == 1
    return rows[rise], where[rise], where[~rise]


@dataclass
class _Layout:
    """Segments (bridged stretches) of each marker and the masks derived from them."""

    in_segment: np.ndarray     # (G, T) samples between the first and last valid sample of a segment
    seg_start: np.ndarray      # (G, T) first sample of a segment
    seg_end: np.ndarray        # (G, T) last sample of a segment
    bridged: tuple[GapReport, ...]
    unbridged: tuple[GapReport, ...]


def _layout(valid: np.ndarray, max_gap_samples: int) -> _Layout:
    G, T = valid.shape
    rows, starts, ends = _runs(valid)
    in_segment = np.zeros((G, T), bool)
    seg_start = np.zeros((G, T), bool)
    seg_end = np.zeros((G, T), bool)
    bridged, unbridged = [], []
    for g in range(G):   # loop over markers, on their few runs; never over samples
        mine = rows == g
        s, e = starts[mine], ends[mine]
        if s.size == 0:
            unbridged.append(GapReport(g, 0, T))
            continue
        gaps = s[1:] - e[:-1]
        split = gaps > max_gap_samples
        seg_first = np.concatenate([[s[0]], s[1:][split]])
        seg_last = np.concatenate([e[:-1][split], [e[-1]]])
        for a, b in zip(seg_first, seg_last):
            in_segment[g, a:b] = True
            seg_start[g, a] = True
            seg_end[g, b - 1] = True
        for a, length, long in zip(e[:-1], gaps, split):
            (unbridged if long else bridged).append(GapReport(g, int(a), int(length)))
        if s[0] > 0:
            unbridged.append(GapReport(g, 0, int(s[0])))
        if e[-1] < T:
            unbridged.append(GapReport(g, int(e[-1]), int(T - e[-1])))
    order_key = lambda r: (r.marker, r.first)  # noqa: E731
    return _Layout(in_segment, seg_start, seg_end, tuple(sorted(bridged, key=order_key)),
                   tuple(sorted(unbridged, key=order_key)))


# --------------------------------------------------------------------------------------------- steady state
@dataclass
class _Steady:
    prior: np.ndarray       # (G, n, n)  P⁻∞
    post: np.ndarray        # (G, n, n)  P∞
    gain: np.ndarray        # (G, n)     K∞
    smoother: np.ndarray    # (G, n, n)  C∞
    smoothed: np.ndarray    # (G, n, n)  P̂∞
    scale_post: np.ndarray  # (G, n, n)  1 / (σᵢ σⱼ) of P∞, for relative deviations
    scale_prior: np.ndarray
    scale_smoothed: np.ndarray
    kind: np.ndarray        # (G,) index of the marker's distinct λ: markers of one kind share their gains


def _steady_prior(lam: float, F: np.ndarray, GG: np.ndarray) -> np.ndarray:
    """Steady-state prior covariance for ``q = λ``, ``r = 1`` (discrete algebraic Riccati equation)."""
    n = F.shape[0]
    return scipy.linalg.solve_discrete_are(F.T, np.eye(n)[:, :1], lam * GG, np.eye(1))


def _lyapunov(A: np.ndarray, W: np.ndarray, doublings: int = 40) -> np.ndarray:
    """Solution of ``X = A X Aᵀ + W`` (stable ``A``) by doubling: ``X = Σ_k A^k W (Aᵀ)^k``, batched.

    Used instead of a direct solve, which is ill-conditioned for the jerk model.
    """
    X = W.copy()
    power = A.copy()
    for _ in range(doublings):
        X = X + power @ X @ np.swapaxes(power, 1, 2)
        power = power @ power
        if np.abs(power).max() < 1e-18:
            break
    return 0.5 * (X + np.swapaxes(X, 1, 2))


def _inverse_scale(P: np.ndarray) -> np.ndarray:
    sd = np.sqrt(np.abs(np.diagonal(P, axis1=1, axis2=2)))
    return 1.0 / (sd[:, :, None] * sd[:, None, :])


def _steady_states(q: np.ndarray, r: np.ndarray, F: np.ndarray, GG: np.ndarray, polish: int = 60) -> _Steady:
    """Steady-state covariances and gains of each marker.

    They depend on ``λ = q / r`` only, up to the factor ``r``: one Riccati and one Lyapunov solution per distinct
    λ, each polished by fixed-point iterations of the very recursions the smoother runs, so that transients are
    recognised as settled when they reach it to 1e-12.
    """
    lam_all = q / r
    lam, index = np.unique(lam_all, return_inverse=True)
    U = lam.size
    prior = np.stack([_steady_prior(value, F, GG) for value in lam])           # (U, n, n), r = 1
    ones = np.ones(U)
    Q = lam[:, None, None] * GG[None]
    for _ in range(polish):
        S = prior[:, 0, 0] + ones
        post = _joseph(prior, prior[:, :, 0] / S[:, None], S)
        prior = F @ post @ F.T + Q
        prior = 0.5 * (prior + np.swapaxes(prior, 1, 2))
    S = prior[:, 0, 0] + ones
    gain = prior[:, :, 0] / S[:, None]
    post = _joseph(prior, gain, S)
    smoother = post @ F.T @ np.linalg.inv(prior)
    smoothed = _lyapunov(smoother, post - smoother @ prior @ np.swapaxes(smoother, 1, 2))
    for _ in range(polish):
        smoothed = post + smoother @ (smoothed - prior) @ np.swapaxes(smoother, 1, 2)
        smoothed = 0.5 * (smoothed + np.swapaxes(smoothed, 1, 2))
    rr = r[:, None, None]
    out = _Steady(prior[index] * rr, post[index] * rr, gain[index], smoother[index], smoothed[index] * rr,
                  None, None, None, index)
    out.scale_post = _inverse_scale(out.post)
    out.scale_prior = _inverse_scale(out.prior)
    out.scale_smoothed = _inverse_scale(out.smoothed)
    return out


def _joseph(prior: np.ndarray, gain: np.ndarray, S: np.ndarray) -> np.ndarray:
    """``(I - K H) P⁻ (I - K H)ᵀ + K r Kᵀ`` with ``H = [1, 0, …]`` (``S = P⁻₀₀ + r``)."""
    KP = gain[:, :, None] * prior[:, None, :, 0]
    P = prior - KP - np.swapaxes(KP, 1, 2) + S[:, None, None] * gain[:, :, None] * gain[:, None, :]
    # symmetrise: F has a triple eigenvalue 1, so an antisymmetric rounding error would grow without bound
    return 0.5 * (P + np.swapaxes(P, 1, 2))


def _deviation(P: np.ndarray, reference: np.ndarray, inverse_scale: np.ndarray) -> np.ndarray:
    """Largest deviation of ``P`` from ``reference``, relative to the reference's standard deviations, per marker."""
    return (np.abs(P - reference) * inverse_scale).max(axis=(1, 2))


# --------------------------------------------------------------------------------------------------- tuning
def _lambda_grid(dt: float, order: int, rate: float, per_decade: int = 8) -> np.ndarray:
    """λ = q / r for equivalent cut-offs from 0.02 Hz to 0.45·rate, ``per_decade`` values per decade of λ."""
    lo = np.log10((2 * np.pi * 0.02) ** (2 * order) * dt ** 2)
    hi = np.log10((2 * np.pi * 0.45 * rate) ** (2 * order) * dt ** 2)
    return 10.0 ** (np.arange(np.floor(lo * per_decade), np.ceil(hi * per_decade) + 1) / per_decade)


def _model_spectra(F: np.ndarray, GG: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Spectral densities of the n-th difference of the signal (per unit q) and of the noise (per unit r).

    ``p = H (I - F z⁻¹)⁻¹ z⁻¹ w`` with ``w ~ N(0, q Q₁)``, and ``det(I - F z⁻¹) = (1 - z⁻¹)ⁿ``, so
    ``S_Δⁿz(ω) = q |1 - e^{-iω}|^{2n} H M Q₁ Mᴴ Hᵀ + r |1 - e^{-iω}|^{2n}``, ``M = (I - F e^{-iω})⁻¹``.
    """
    n = F.shape[0]
    shift = np.exp(-1j * omega)
    row = np.linalg.inv(np.eye(n)[None] - F[None] * shift[:, None, None])[:, 0, :]      # H M, (J, n)
    signal = np.abs(1 - shift) ** (2 * n) * np.einsum("ji,ik,jk->j", row, GG, row.conj()).real
    noise = (2.0 - 2.0 * np.cos(omega)) ** n
    return signal, noise


#: series up to this length are transformed whole; longer ones over the longest length with prime factors up to 19
_EXACT_TRANSFORM = 1 << 14


def _transform_length(N: int) -> int:
    """``N``, or above ``_EXACT_TRANSFORM`` the largest length ≤ N whose prime factors are at most 19: the FFT of a
    length with a large prime factor takes 10-20 × longer (Bluestein's algorithm; 0.6 s of a 100k-frame trial's
    2.8 s), and the samples left out are under 0.5 % of the series there (0.06 % on average)."""
    if N <= _EXACT_TRANSFORM:
        return N
    for length in range(N, 0, -1):   # such lengths lie a few dozen apart at these sizes
        rest = length
        for prime in (2, 3, 5, 7, 11, 13, 17, 19):
            while rest % prime == 0:
                rest //= prime
        if rest == 1:
            return length
    return N


def _periodogram(z: np.ndarray, valid: np.ndarray, difference: int, taper: bool = False, block: int = 8
                 ) -> tuple[np.ndarray, np.ndarray, int]:
    """Periodogram of the ``difference``-th difference of each series, summed over each marker's coordinates.

    Gaps are filled linearly and the ends held constant, so the filled samples add (almost) nothing to the
    differenced signal.  With ``taper`` the differenced series is Hann-windowed: the rectangular window's side
    lobes (power falling as 1/Δω²) carry the rising noise spectrum of a differenced series into the low
    frequencies and the gait harmonics into the transition band, by 10× and more at 4-9 Hz.  Returns
    (omega (J,), summed periodogram (G, J), coordinates per marker).  A long series is transformed over its
    first :func:`_transform_length` differences.
    """
    G, C, T = z.shape
    N = _transform_length(T - difference)
    power = N
    if taper:
        window = np.hanning(N + 2)[1:-1]
        power = float((window ** 2).sum())
    t = np.arange(T)
    spectrum = np.empty((G, (N - 1) // 2))
    def block_spectrum(first: int) -> None:
        part = slice(first, first + block)
        # in the input's memory order, as np.where gives it: the mean below then sums in the same order
        filled = _zeroed(z[part], valid[part, None, :], "K")
        for g in np.flatnonzero(~valid[part].all(axis=1)):   # per marker with gaps, on its coordinates
            ok = valid[first + g]
            for c in range(C):
                # only the missing samples: interpolation at a valid one returns its value exactly
                filled[g, c, ~ok] = np.interp(t[~ok], t[ok], z[first + g, c, ok]) if ok.any() else 0.0
        y = np.diff(filled, n=difference, axis=-1)[..., :N]
        if taper:
            y = (y - y.mean(axis=-1, keepdims=True)) * window
        Y = np.fft.rfft(y, axis=-1)[..., 1:(N - 1) // 2 + 1]
        spectrum[part] = (np.abs(Y) ** 2 / power).sum(axis=1)

    # a block of markers at a time (the filled copy and transform stay small), the blocks side by side
    run_all((partial(block_spectrum, first) for first in range(0, G, block)), parallel=T >= PARALLEL_SAMPLES)
    omega = 2 * np.pi * np.arange(1, spectrum.shape[-1] + 1) / N
    return omega, spectrum, C


#: steepest fall of the noise spectrum (power per frequency doubling, as an exponent of ω) that is extrapolated
#: below the band it is measured in; steeper falls are a low-pass the data already went through, not noise
_NOISE_SLOPE_LIMIT = -2.0
#: a noise spectrum falling faster than ω^-4 over the upper half band is a low-pass filter's, not noise
PREFILTERED_SLOPE = -4.0


@dataclass(frozen=True)
class _PositionSpectrum:
    """Hann-tapered periodogram of each marker's positions, from its second differences divided by their gain
    ``(2 - 2 cos ω)²``, summed over its C coordinates: ``P`` (G, J) at ``omega`` (J,), rad/sample; the
    shape ``noise_shape`` (J,) of the noise spectrum, 1 at the Nyquist frequency; and the model's spectra
    ``model_signal``, ``model_noise`` (:func:`_model_spectra`) at the same frequencies, for the Wiener gain.

    Optical markers' noise is not white: the camera systems' reconstruction passes less of it at the top of the
    band (on the bundled Vicon and Qualisys walks it falls as ω^-1 to ω^-2 over the upper half band).  Taken as
    white at its level at the top, it would be underestimated in the cut-off band and passed as signal
    (53 Hz cut-offs at 240 Hz).  So its shape is a power law ``(ω / π)^β`` fitted, pooled over the trial's
    markers, on the upper half band and extrapolated down (``_NOISE_SLOPE_LIMIT`` ≤ β ≤ 0).
    """

    omega: np.ndarray
    P: np.ndarray
    C: int
    noise_shape: np.ndarray
    noise_slope: float      # the fitted β before the limits (NaN when there is too little to fit)
    model_signal: np.ndarray
    model_noise: np.ndarray

    @classmethod
    def of(cls, z: np.ndarray, valid: np.ndarray, F: np.ndarray, GG: np.ndarray) -> _PositionSpectrum:
        omega, spectrum, C = _periodogram(z, valid, 2, taper=True)
        P = spectrum / (2.0 - 2.0 * np.cos(omega)) ** 2
        upper = omega > 0.5 * np.pi
        level = np.median(P[:, upper], axis=1)
        live = level > 0
        fitted = np.nan
        if live.any() and upper.sum() >= 8:
            pooled = np.median(P[live][:, upper] / level[live, None], axis=0)
            x, y = np.log(omega[upper] / np.pi), np.log(np.maximum(pooled, np.finfo(float).tiny))
            fitted = float(np.polyfit(x, y, 1)[0])
        slope = float(np.clip(fitted, _NOISE_SLOPE_LIMIT, 0.0)) if np.isfinite(fitted) else 0.0
        return cls(omega, P, C, (omega / np.pi) ** slope, fitted, *_model_spectra(F, GG, omega))


def _tune(z: np.ndarray, valid: np.ndarray, dt: float, rate: float, order: int, F: np.ndarray, GG: np.ndarray,
          sigma: np.ndarray | None, q_fixed: np.ndarray | None = None):
    """Noise levels of each marker by maximum likelihood (Whittle's frequency-domain form).

    For a stationary Gaussian series the innovation log-likelihood equals, up to end effects, Whittle's
    ``-Σ_j [log S(ω_j) + I(ω_j) / S(ω_j)]`` over the periodogram ``I`` of the differenced data; with
    ``S = r (λ A + B)`` the maximising ``r`` is ``mean(I / (λ A + B))`` in closed form, so (λ, r) reduces to a
    one-dimensional search over λ, evaluated for all markers at once on a grid of 8 values per decade.

    Returns λ (G,), r (G,) and the maximised log-likelihood (G,).
    """
    G = z.shape[0]
    omega, spectrum, C = _periodogram(z, valid, order)
    count = valid.sum(axis=1)
    usable = count > 4 * order
    A, B = _model_spectra(F, GG, omega)
    J = omega.size
    if q_fixed is not None:       # q given, r searched: S = q A + r B
        r_grid = q_fixed[None, :] / _lambda_grid(dt, order, rate)[:, None]               # (L, G)
        ll = np.empty_like(r_grid)
        for g in range(G):        # a marker's (L, J) at a time: all markers' would be L × the periodogram's size
            S = q_fixed[g] * A[None, :] + r_grid[:, g, None] * B[None, :]
            ll[:, g] = -C * np.log(S).sum(axis=-1) - (spectrum[g] / S).sum(axis=-1)
        best = np.argmax(ll, axis=0)
        r = r_grid[best, np.arange(G)]
        return q_fixed / r, r, np.where(usable, ll[best, np.arange(G)], np.nan)
    grid = _lambda_grid(dt, order, rate)
    shape = grid[:, None] * A[None, :] + B[None, :]                                      # (L, J)
    weighted = (1.0 / shape) @ spectrum.T                                                # (L, G)
    log_shape = np.log(shape).sum(axis=1)[:, None]                                       # (L, 1)
    if sigma is None:
        r_grid = np.maximum(weighted / (C * J), np.finfo(float).tiny)   # a still or empty marker has I = 0
        ll = -C * log_shape - C * J * np.log(r_grid) - C * J
    else:
        r_grid = np.broadcast_to((sigma ** 2)[None, :], weighted.shape)
        ll = -C * log_shape - C * J * np.log(r_grid) - weighted / r_grid
    best = np.argmax(ll, axis=0)
    lam, r = _guarded(grid[best], r_grid[best, np.arange(G)], z, usable, sigma is None, order, dt)
    return lam, r, np.where(usable, ll[best, np.arange(G)], np.nan)


def _guarded(lam: np.ndarray, r: np.ndarray, z: np.ndarray, usable: np.ndarray,
             estimated: bool, order: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """λ and r made safe: an estimated σ floored at 1e-7 of the marker's range (noise-free data would give
    r -> 0 and a singular filter), and markers with too few samples given the median of the others."""
    if estimated:
        flat = z.reshape(z.shape[0], -1)          # NaN where missing: fmax/fmin skip it
        with np.errstate(invalid="ignore"):
            span = np.fmax.reduce(flat, axis=1) - np.fmin.reduce(flat, axis=1)
        span = np.where(np.isfinite(span) & (span > 0), span, 1.0)
        r = np.maximum(r, (1e-7 * span) ** 2)
    if (~usable).any():
        fallback = np.median(lam[usable]) if usable.any() else (2 * np.pi * 6.0) ** (2 * order) * dt ** 2
        lam = np.where(usable, lam, fallback)
        if estimated:
            r = np.where(usable, r, np.median(r[usable]) if usable.any() else DEFAULT_MEASUREMENT_NOISE ** 2)
    return lam, r


def _noise_floor(spectrum: _PositionSpectrum) -> np.ndarray:
    """Noise level ``r`` per coordinate at the Nyquist frequency (the noise spectrum is ``r × noise_shape``),
    from the top 40 % of the band (above 0.3 × the sampling rate), where marker data hold only noise but for
    impacts: the median of the periodogram over the shape, which is r times a Gamma(C) variable, over that
    Gamma's median (robust to the broadband bursts of heel strikes)."""
    top = spectrum.omega > 0.6 * np.pi
    flat = spectrum.P[:, top] / spectrum.noise_shape[top]
    return np.median(flat, axis=1) / scipy.special.gammaincinv(spectrum.C, 0.5)


def _tune_acceleration(z: np.ndarray, valid: np.ndarray, spectrum: _PositionSpectrum, dt: float, rate: float,
                       order: int, sigma: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """λ of each marker that minimises an unbiased estimate of the smoothed acceleration's squared error.

    In steady state the smoother is the Wiener filter ``H(ω) = λA / (λA + B)`` of its model (``A``, ``B`` of
    :func:`_model_spectra`), and the acceleration is ``(2 sin(ω/2) / Δt)²`` times the position.  With the
    Hann-tapered periodogram ``P`` of the data (second differences, divided by their gain; summed over the C
    coordinates) and ``E[P] = |X|² + C r``, the expected error ``Σ w [(1 - H)² |X|² + H² C r]`` is estimated,
    up to a constant, by ``Σ w [(H² - 2H) P + 2H C r]``, ``w = (2 sin(ω/2))⁴`` (Stein's unbiased risk estimate
    aimed at the second derivative).  The likelihood's bandwidth, by contrast, passes too much noise on the
    line spectra of walking (21 % against 9 % acceleration error on three gait harmonics).

    One marker's estimate is noisy (its minimum scatters upwards), so each marker minimises its own risk
    excess plus that of the trial's average marker: markers with little acceleration take the trial's pooled
    bandwidth, and a marker whose own evidence is strong (a foot marker's impacts) overrides it.
    """
    omega, P, C = spectrum.omega, spectrum.P, spectrum.C
    floor = _noise_floor(spectrum)
    # a given σ below the data's own noise floor would pass that noise as signal: the risk uses the larger
    r = floor if sigma is None else np.maximum(sigma ** 2, floor)
    A, B = spectrum.model_signal, spectrum.model_noise
    grid = _lambda_grid(dt, order, rate, per_decade=16)
    w = (2.0 * np.sin(omega / 2)) ** 4
    usable = valid.sum(axis=1) > 4 * order
    g = spectrum.noise_shape
    risk = np.empty((grid.size, P.shape[0]))                                                  # (L, G)
    for first in range(0, grid.size, 8):   # eight bandwidths at a time: the (8, J) gains stay small
        lam = grid[first:first + 8, None]
        H = lam * A[None, :] / (lam * A[None, :] + B[None, :])                                 # (8, J)
        risk[first:first + 8] = (w * (H * H - 2 * H)) @ P.T + (2 * H * w * g).sum(axis=1)[:, None] * (C * r)[None, :]
    excess = risk - risk.min(axis=0)
    pooled = risk[:, usable].sum(axis=1) if usable.any() else risk.sum(axis=1)
    lam = grid[np.argmin(excess + (pooled - pooled.min())[:, None] / max(int(usable.sum()), 1), axis=0)]
    # the filter's white measurement noise is the noise's level at the cut-off, where it trades noise for signal
    at_cutoff = np.interp(np.minimum((lam / dt ** 2) ** (1.0 / (2 * order)) * dt, np.pi), omega, g)
    return _guarded(lam, r * at_cutoff if sigma is None else sigma ** 2, z, usable, sigma is None, order, dt)


# ------------------------------------------------------------------------------------------------ smoothing
def _diffuse_prior(r: np.ndarray, n: int, dt: float) -> np.ndarray:
    """Prior at the first sample of a segment: the measurement variance on p, wide on the derivatives.

    Standard deviations 3 m/s, 100 m/s², 10⁴ m/s³: loose for any marker on a walking or running body, and not
    wider, which would only worsen the conditioning of the first smoother gains.
    """
    P0 = np.zeros((r.size, n, n))
    P0[:, 0, 0] = r
    for i, sd in zip(range(1, n), (3.0, 100.0, 1e4)):
        P0[:, i, i] = sd ** 2
    return P0


def _keep_disjoint(marker: np.ndarray, start: np.ndarray, length: np.ndarray, backward: bool) -> np.ndarray:
    """Episodes to keep: per marker, in time order, an episode that starts inside the previous kept one is
    already part of it (that one ran through it with the true measurement pattern) and is dropped."""
    keep = np.zeros(marker.size, bool)
    order = np.lexsort((-start if backward else start, marker))
    last_marker, bound = -1, 0
    for c in order:   # loop over episodes (a few per marker), not over samples
        if marker[c] != last_marker:
            last_marker, bound = marker[c], (np.iinfo(np.int64).max if backward else -1)
        fresh = start[c] < bound if backward else start[c] > bound
        if fresh:
            keep[c] = True
            bound = start[c] - length[c] + 1 if backward else start[c] + length[c] - 1
    return keep


@dataclass(frozen=True)
class _Transients:
    """Covariance quantities where they differ from the steady state, stored sparsely: ``index`` (G, T) points
    into the flat arrays (-1 where the marker is at its steady state)."""

    index: np.ndarray                  # (G, T)
    gain: np.ndarray                   # (M, n) Kalman gains K (forward), or (M, n, n) smoother gains C (backward)
    prior: np.ndarray | None = None    # (M, n, n)  P⁻ (forward)
    post: np.ndarray | None = None     # (M, n, n)  P (forward)


def _kept_steps(history: list[tuple[np.ndarray, ...]], empty: tuple[np.ndarray, ...],
                keep: np.ndarray) -> tuple[np.ndarray, ...]:
    """The steps ``(episodes, array, …)`` of an episode recursion, ``empty`` shaped like one step, flattened in
    one go and reduced to the episodes ``keep``: each entry's episode, step number and arrays."""
    steps = [empty] + history
    tau = np.repeat(np.arange(-1, len(history)), [step[0].size for step in steps])
    idx, *arrays = (np.concatenate(column) for column in zip(*steps))
    chosen = keep[idx]
    return (idx[chosen], tau[chosen], *(values[chosen] for values in arrays))


def _transients(pieces: list[tuple[np.ndarray, ...]], shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """The (G, T) index and the flat arrays of the episodes kept, from ``(k, g, array, …)`` pieces per step."""
    # int32: an index per sample of every series (a long trial's largest arrays after the states)
    index = np.full(shape, -1, np.int32)
    k, g, *arrays = (np.concatenate(parts) for parts in zip(*pieces))
    index[g, k] = np.arange(k.size)
    return (index, *arrays)


def _forward_covariances(layout: _Layout, valid: np.ndarray, steady: _Steady, F: np.ndarray, Q: np.ndarray,
                         r: np.ndarray, P0: np.ndarray) -> _Transients:
    """Exact prior/posterior covariances and gains where they are not at the steady state.

    Every marker's covariance is at its steady state except in a transient *episode* after the start of a
    segment or the start of a gap, until it is back at the steady state to 1e-12.  An episode depends only on
    its marker's parameters and measurement pattern, so all episodes of all markers run together, aligned on
    their own start: the Riccati recursion takes as many steps as the longest episode, not as the trial.
    """
    G, T = valid.shape
    n = F.shape[0]
    measured = valid & layout.in_segment
    gap = layout.in_segment & ~valid
    gap_start = gap & ~np.pad(gap, ((0, 0), (1, 0)))[:, :-1]
    marker, start = np.nonzero(layout.seg_start | gap_start)
    is_segment_start = layout.seg_start[marker, start]
    current = steady.post[marker].copy()
    running = np.ones(marker.size, bool)
    length = np.zeros(marker.size, np.int64)
    history: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    tau = 0
    while running.any():
        idx = np.flatnonzero(running)
        k, g = start[idx] + tau, marker[idx]
        inside = (k < T) & layout.in_segment[g, np.minimum(k, T - 1)]
        if not inside.all():
            running[idx[~inside]] = False
            idx, k, g = idx[inside], k[inside], g[inside]
        if idx.size == 0:
            break
        P_prior = F @ current[idx] @ F.T + Q[g]
        P_prior = 0.5 * (P_prior + np.swapaxes(P_prior, 1, 2))
        if tau == 0:
            fresh = is_segment_start[idx]
            P_prior[fresh] = P0[g[fresh]]
        S = P_prior[:, 0, 0] + r[g]
        K = P_prior[:, :, 0] / S[:, None]
        ok = measured[g, k]
        K[~ok] = 0.0
        P = _joseph(P_prior, K, S)
        current[idx] = P
        history.append((idx, P_prior, P, K))
        length[idx] = tau + 1
        settled = ok & (_deviation(P, steady.post[g], steady.scale_post[g]) < _CONVERGED) \
            & (_deviation(P_prior, steady.prior[g], steady.scale_prior[g]) < _CONVERGED)
        running[idx[settled]] = False
        tau += 1
    keep = _keep_disjoint(marker, start, length, backward=False)
    empty = (np.zeros(0, np.int64), np.zeros((0, n, n)), np.zeros((0, n, n)), np.zeros((0, n)))
    c, tau, P_prior, P, K = _kept_steps(history, empty, keep)
    index, gain, prior, post = _transients([(start[c] + tau, marker[c], K, P_prior, P)], (G, T))
    return _Transients(index, gain, prior, post)


def _backward_covariances(layout: _Layout, steady: _Steady, forward: _Transients,
                          F: np.ndarray) -> tuple[_Transients, np.ndarray]:
    """Smoother gains ``C_k = P_k Fᵀ (P⁻_{k+1})⁻¹`` where they are not at the steady state, and the diagonals
    (T, G, n) of the smoothed covariances ``P̂_k = P_k + C_k (P̂_{k+1} − P⁻_{k+1}) C_kᵀ``, by episodes as in
    :func:`_forward_covariances`.

    Backward episodes start at each segment end (``P̂ = P``, ``C = 0``) and at the last sample of each forward
    transient, and run backward in time until the smoothed covariance is steady again to 1e-12.
    """
    G, T = layout.in_segment.shape
    n = F.shape[0]
    smoothed = np.broadcast_to(np.diagonal(steady.smoothed, axis1=1, axis2=2), (T, G, n)).copy()
    exact = forward.index >= 0
    forward_exact = exact | np.pad(exact, ((0, 0), (0, 1)))[:, 1:]          # the sample or the next one exact
    last_exact = forward_exact & ~np.pad(forward_exact, ((0, 0), (0, 1)))[:, 1:]
    marker, start = np.nonzero(layout.seg_end | last_exact)
    at_end = layout.seg_end[marker, start]
    current = steady.smoothed[marker].copy()
    # the forward quantities of each sample in one table, transients first, then each marker's steady state: one
    # gather per quantity and step, and all inverses in one batched call
    row = np.where(exact, forward.index, forward.post.shape[0] + np.arange(G)[:, None])
    post = np.concatenate([forward.post, steady.post])
    prior = np.concatenate([forward.prior, steady.prior])
    inverse_prior = np.linalg.inv(prior)
    running = np.ones(marker.size, bool)
    length = np.zeros(marker.size, np.int64)
    history = []
    tau = 0
    while running.any():
        idx = np.flatnonzero(running)
        k, g = start[idx] - tau, marker[idx]
        inside = (k >= 0) & layout.in_segment[g, np.maximum(k, 0)]
        if not inside.all():
            running[idx[~inside]] = False
            idx, k, g = idx[inside], k[inside], g[inside]
        if idx.size == 0:
            break
        step = k + 1 < T
        if tau == 0:
            step &= ~at_end[idx]
        P_new = post[row[g, k]]
        following = row[g, np.minimum(k + 1, T - 1)]
        prior_next, inverse_next = prior[following], inverse_prior[following]
        # C = 0 where no step is taken (the segment ends), and then P̂ = P exactly: P + 0 is P
        C = (P_new @ F.T @ inverse_next) * step[:, None, None]
        P_new += C @ (current[idx] - prior_next) @ np.swapaxes(C, 1, 2)
        current[idx] = P_new
        history.append((idx, C, P_new))
        length[idx] = tau + 1
        settled = step & ~forward_exact[g, k] \
            & (_deviation(P_new, steady.smoothed[g], steady.scale_smoothed[g]) < _CONVERGED)
        running[idx[settled]] = False
        tau += 1
    keep = _keep_disjoint(marker, start, length, backward=True)
    c, tau, C, P_new = _kept_steps(history, (np.zeros(0, np.int64), np.zeros((0, n, n)), np.zeros((0, n, n))), keep)
    k, g = start[c] - tau, marker[c]
    smoothed[k, g] = np.diagonal(P_new, axis1=1, axis2=2)
    index, gain = _transients([(k, g, C)], (G, T))
    return _Transients(index, gain), smoothed


# ---------------------------------------------------------------------------------------------- data passes
@dataclass(frozen=True)
class _Modes:
    """Eigen-decomposition ``M = V diag(λ) V⁻¹`` of one kind's steady recursion matrix in real arithmetic: one
    mode of each complex-conjugate pair kept, its coordinate split into real and imaginary parts (the real part
    of the pair's sum is the state), then the real modes, whose imaginary parts never reach the state."""

    pairs: np.ndarray          # (p,) complex eigenvalues with a positive imaginary part
    reals: np.ndarray          # (s,) real eigenvalues
    inverse: np.ndarray        # (2p + s, n): Re and Im of the pairs' rows of V⁻¹, then the real modes' rows
    vectors: np.ndarray        # (n, 2p + s): 2 Re and -2 Im of the pairs' columns of V, then the real modes'


def _modes(M: np.ndarray) -> list[_Modes]:
    """:class:`_Modes` of each of the (U, n, n) matrices ``M``, one per kind of marker (:attr:`_Steady.kind`)."""
    lam, V = np.linalg.eig(M)
    V_inverse = np.linalg.inv(V)
    out = []
    for g in range(M.shape[0]):   # loop over kinds (their number of complex pairs differs), not samples
        pair, real = lam[g].imag > 0, lam[g].imag == 0
        inverse = np.concatenate([V_inverse[g][pair].real, V_inverse[g][pair].imag, V_inverse[g][real].real])
        vectors = np.concatenate([2.0 * V[g][:, pair].real, -2.0 * V[g][:, pair].imag, V[g][:, real].real], axis=1)
        out.append(_Modes(lam[g][pair], lam[g][real].real, inverse, vectors))
    return out


def _recursion(modes: _Modes, inputs: np.ndarray, initial: np.ndarray) -> np.ndarray:
    """States (n, C, L) of ``y_k = M y_{k-1} + u_k`` from ``y_{-1} = initial`` (n, C), with the inputs already in
    modal coordinates, ``inputs`` (2p + s, C, L) as in :attr:`_Modes.inverse`: one first-order recursion per
    mode, in compiled code.  A real mode runs in real arithmetic (``lfilter``, half the work of a complex one);
    a complex one runs as a first-order section of ``sosfilt``, which is faster than ``lfilter`` on complex data."""
    k, C, L = inputs.shape
    p = modes.pairs.size
    start = modes.inverse @ initial                                                    # (2p + s, C)
    states = np.empty(inputs.shape)
    for i, lam in enumerate(modes.pairs):   # loop over the modes, not over samples
        zi = np.zeros((1, C, 2), complex)
        zi[0, :, 0] = lam * (start[i] + 1j * start[p + i])
        mode_input = np.empty((C, L), complex)
        mode_input.real, mode_input.imag = inputs[i], inputs[p + i]
        y = scipy.signal.sosfilt([[1.0, 0.0, 0.0, 1.0, -lam, 0.0]], mode_input, zi=zi)[0]
        states[i], states[p + i] = y.real, y.imag
    for i, lam in enumerate(modes.reals, start=2 * p):
        states[i] = scipy.signal.lfilter([1.0], [1.0, -lam], inputs[i], axis=-1, zi=(lam * start[i])[:, None])[0]
    return (modes.vectors @ states.reshape(k, C * L)).reshape(-1, C, L)


def _episode_steps(length: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Runs of ``length`` steps taken together: the runs longest first (``order``), so the runs still going at
    step τ are the first ``active[τ]``; each run's steps flattened step by step (``run``, ``tau``), the entries of
    step τ at ``offset[τ]:offset[τ + 1]``."""
    order = np.argsort(-length, kind="stable")
    steps = int(length.max(initial=0))
    active = (length[order][None, :] > np.arange(steps)[:, None]).sum(axis=1)
    offset = np.concatenate([[0], np.cumsum(active)])
    tau = np.repeat(np.arange(steps), active)
    run = np.arange(tau.size) - np.repeat(offset[:-1], active)
    return order, active, offset, (run, tau)


def _step_forward(X: np.ndarray, slot: np.ndarray, z: np.ndarray, measured: np.ndarray, marker: np.ndarray,
                  first: np.ndarray, length: np.ndarray, layout: _Layout, forward: _Transients, F: np.ndarray) -> None:
    """Filter the transient samples ``first … first + length`` of ``marker`` step by step, all runs together:
    ``x⁻ = F x`` (``[z, 0, …]`` at a segment start), ``x = x⁻ + K (z - x⁻₀)`` with the transient gains (``K = 0``
    where ``measured`` (G, T) is False, and z is read as 0 there).  A run never spans two segments, so a segment
    start can only be a run's first sample.  The data and gains of all steps are gathered first and the states
    written back once: a step then works on contiguous slices."""
    order, active, offset, (run, tau) = _episode_steps(length)
    g, k = marker[order][run], first[order][run] + tau                              # (S,) every step
    observed = np.where(measured[g, k, None], z[g, :, k], 0.0)                      # (S, C)
    gain = forward.gain[forward.index[g, k]][:, :, None]                            # (S, n, 1)
    start = slice(0, active[0]) if active.size else slice(0, 0)
    x = X[:, slot[g[start]], :, np.maximum(k[start] - 1, 0)]                       # (m, n, C)
    fresh = layout.seg_start[g[start], k[start]]
    states = np.empty((g.size,) + x.shape[1:])
    for step, m in enumerate(active):   # loop over the steps of the longest run, not over samples
        here = slice(offset[step], offset[step + 1])
        x_prior = F @ x[:m]
        if step == 0:
            x_prior[fresh] = 0.0
            x_prior[fresh, 0] = observed[here][fresh]
        x = x_prior + gain[here] * (observed[here] - x_prior[:, 0, :])[:, None, :]
        states[here] = x
    X[:, slot[g], :, k] = states


def _step_backward(X: np.ndarray, slot: np.ndarray, marker: np.ndarray, last: np.ndarray, length: np.ndarray,
                   backward: _Transients, F: np.ndarray) -> None:
    """Smooth the transient samples ``last … last - length + 1`` of ``marker`` step by step, all runs together:
    ``x̂_k = x_k + C_k (x̂_{k+1} - F x_k)``; at a segment end ``C = 0``, so ``x̂ = x`` exactly (the states are
    finite everywhere, the following sample's too).  Gathered and written back as in :func:`_step_forward`."""
    T = X.shape[-1]
    order, active, offset, (run, tau) = _episode_steps(length)
    g, k = marker[order][run], last[order][run] - tau                              # (S,) every step
    filtered = X[:, slot[g], :, k]                                                  # (S, n, C)
    gain = backward.gain[backward.index[g, k]]                                      # (S, n, n)
    start = slice(0, active[0]) if active.size else slice(0, 0)
    following = X[:, slot[g[start]], :, np.minimum(k[start] + 1, T - 1)]           # (m, n, C)
    states = np.empty(filtered.shape)
    for step, m in enumerate(active):
        here = slice(offset[step], offset[step + 1])
        x = filtered[here]
        following = x + gain[here] @ (following[:m] - F @ x)
        states[here] = following
    X[:, slot[g], :, k] = states


def _ranked_runs(mask: np.ndarray, from_end: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Runs of True in each row of a (G, T) mask: row, start, end (exclusive) and rank within the row (counted
    from the row's last run when ``from_end``)."""
    rows, starts, ends = _runs(mask)
    first_of_row = np.searchsorted(rows, rows)
    rank = np.arange(rows.size) - first_of_row
    if from_end:
        rank = np.searchsorted(rows, rows, side="right") - 1 - np.arange(rows.size)
    return rows, starts, ends, rank


def _worth_threads(stretches: list[tuple[int, int, int]]) -> bool:
    """Whether a round's ``(marker, start, end)`` stretches are long enough to run side by side."""
    return len(stretches) > 1 and sum(b - a for _, a, b in stretches) >= PARALLEL_SAMPLES * len(stretches)


def _data_passes(z: np.ndarray, measured: np.ndarray, layout: _Layout, steady: _Steady, forward: _Transients,
                 backward: _Transients, F: np.ndarray, X: np.ndarray, slot: np.ndarray) -> None:
    """Filter and smooth the data into the states ``X`` (n, P, C, T), time last (the results are views of it: a
    copy in time-first order would double the largest array of a long trial), series ``g`` at ``X[:, slot[g]]``.

    Each marker's samples alternate between transients (stepped, all markers together) and steady stretches,
    where the filter ``x_k = (I - K H) F x_{k-1} + K z_k`` and the smoother ``x̂_k = (I - C F) x_k + C x̂_{k+1}``
    are linear time-invariant: those run as first-order recursions of their modes in compiled code
    (:func:`_recursion`).  Round ``r`` takes every marker's ``r``-th transient and the steady stretch after it
    (before it, backward), so each stretch starts from its transient's last state.  A gap's samples all lie in
    the transient that starts with it, so the steady stretches read the data as they are.
    """
    G, C, T = z.shape
    n = F.shape[0]
    first = np.unique(steady.kind, return_index=True)[1]                              # a marker of each kind
    filtered = F - steady.gain[first, :, None] * F[None, :1, :]                       # (I - K H) F
    forward_modes, backward_modes = _modes(filtered), _modes(steady.smoother[first])
    rows, starts, ends, rank = _ranked_runs(forward.index >= 0, from_end=False)
    steady_rows, steady_starts, steady_ends = _runs(layout.in_segment & (forward.index < 0))
    after = {(int(g), int(a)): int(b) for g, a, b in zip(steady_rows, steady_starts, steady_ends)}
    def forward_stretch(g: int, a: int, b: int) -> None:
        modes = forward_modes[steady.kind[g]]
        inputs = (modes.inverse @ steady.gain[g])[:, None, None] * z[g, :, a:b][None]
        X[:, slot[g], :, a:b] = _recursion(modes, inputs, X[:, slot[g], :, a - 1])

    for r in range(int(rank.max(initial=-1)) + 1):
        this = rank == r
        _step_forward(X, slot, z, measured, rows[this], starts[this], ends[this] - starts[this], layout, forward, F)
        # a round's stretches belong to different markers: independent, they run side by side when long enough
        stretches = [(int(g), int(a), after[(int(g), int(a))]) for g, a in zip(rows[this], ends[this])
                     if (int(g), int(a)) in after]
        run_all((partial(forward_stretch, *stretch) for stretch in stretches),
                parallel=_worth_threads(stretches))
    smoother_input = np.eye(n) - steady.smoother @ F                                  # (I - C F)
    rows, starts, ends, rank = _ranked_runs(backward.index >= 0, from_end=True)
    steady_rows, steady_starts, steady_ends = _runs(layout.in_segment & (backward.index < 0))
    before = {(int(g), int(b)): int(a) for g, a, b in zip(steady_rows, steady_starts, steady_ends)}
    def backward_stretch(g: int, a: int, b: int) -> None:
        modes = backward_modes[steady.kind[g]]
        states = X[:, slot[g], :, a:b].reshape(n, -1)                                 # (n, C L)
        inputs = ((modes.inverse @ smoother_input[g]) @ states).reshape(-1, C, b - a)
        X[:, slot[g], :, a:b] = _recursion(modes, inputs[:, :, ::-1], X[:, slot[g], :, b])[:, :, ::-1]

    for r in range(int(rank.max(initial=-1)) + 1):
        this = rank == r
        _step_backward(X, slot, rows[this], ends[this] - 1, ends[this] - starts[this], backward, F)
        stretches = [(int(g), before[(int(g), int(b))], int(b)) for g, b in zip(rows[this], starts[this])
                     if (int(g), int(b)) in before]
        run_all((partial(backward_stretch, *stretch) for stretch in stretches),
                parallel=_worth_threads(stretches))


def _check_options(x: np.ndarray, rate: float, order: int, tune: str, bandwidth: str) -> None:
    """Raise ValueError for too short ``x``, a non-positive ``rate``, or an option out of range."""
    if x.ndim == 0 or x.shape[0] < 2:
        raise ValueError(f"Expected `x` with at least 2 samples along axis 0, got shape {x.shape}")
    if not rate > 0:
        raise ValueError(f"Expected a positive `rate`, got {rate}")
    if order not in (3, 4):
        raise ValueError(f"Expected `order` 3 or 4, got {order}")
    if tune not in ("marker", "coordinate"):
        raise ValueError(f"Expected `tune` 'marker' or 'coordinate', got {tune!r}")
    if bandwidth not in ("acceleration", "likelihood"):
        raise ValueError(f"Expected `bandwidth` 'acceleration' or 'likelihood', got {bandwidth!r}")


def _series(x: np.ndarray, tune: str) -> np.ndarray:
    """Time-first samples (T, ...) as (G, C, T) series: markers of C = 3 coordinates that share their noise
    levels (``tune="marker"`` and a last axis of size 3), else single coordinates (C = 1)."""
    per_marker = tune == "marker" and x.ndim >= 2 and x.shape[-1] == 3
    C = 3 if per_marker else 1
    return x.reshape(x.shape[0], -1, C).transpose(1, 2, 0)


def _finite(z: np.ndarray) -> np.ndarray:
    """Samples (G, T) where all C coordinates of the series (G, C, T) are finite.  The coordinates are combined
    one by one: numpy's reduction over a short axis is several times slower."""
    finite = np.isfinite(z)
    valid = finite[:, 0].copy()
    for c in range(1, z.shape[1]):
        valid &= finite[:, c]
    return valid


def _measurement_sigma(measurement_noise: float | str, G: int) -> np.ndarray | None:
    """σ (m) of each of the ``G`` markers, or None when it is to be estimated."""
    if isinstance(measurement_noise, str):
        if measurement_noise != "estimate":
            raise ValueError(f"Expected `measurement_noise` a number or 'estimate', got {measurement_noise!r}")
        return None
    sigma = np.broadcast_to(np.asarray(measurement_noise, float), (G,)).copy()
    if not (sigma > 0).all():
        raise ValueError(f"Expected a positive `measurement_noise`, got {measurement_noise}")
    return sigma


def _noise_levels(process_noise: float | str | np.ndarray, sigma: np.ndarray | None, z: np.ndarray,
                  valid: np.ndarray, spectrum: _PositionSpectrum, dt: float, rate: float, order: int,
                  F: np.ndarray, GG: np.ndarray, bandwidth: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``q``, ``r`` and the log-likelihood (NaN when not tuned by likelihood) of each marker: whatever is not
    given is tuned, by :func:`_tune_acceleration` or, with ``bandwidth="likelihood"``, by :func:`_tune`."""
    G = z.shape[0]
    nan = np.full(G, np.nan)
    if isinstance(process_noise, str):
        if process_noise != "auto":
            raise ValueError(f"Expected `process_noise` a number or 'auto', got {process_noise!r}")
        if bandwidth == "likelihood":
            lam, r, loglik = _tune(z, valid, dt, rate, order, F, GG, sigma)
            return lam * r, r, loglik
        lam, r = _tune_acceleration(z, valid, spectrum, dt, rate, order, sigma)
        return lam * r, r, nan
    q = np.broadcast_to(np.asarray(process_noise, float), (G,)).copy()
    if not (q > 0).all():
        raise ValueError(f"Expected a positive `process_noise`, got {process_noise}")
    if sigma is None and bandwidth == "likelihood":   # q given, r estimated
        _, r, loglik = _tune(z, valid, dt, rate, order, F, GG, None, q_fixed=q)
        return q, r, loglik
    if sigma is None:
        usable = valid.sum(axis=1) > 4 * order
        _, r = _guarded(q, _noise_floor(spectrum), z, usable, True, order, dt)
        return q, r, nan
    return q, sigma ** 2, nan


def _smoothed_states(z: np.ndarray, valid: np.ndarray, layout: _Layout, q: np.ndarray, r: np.ndarray,
                     F: np.ndarray, GG: np.ndarray, dt: float, X: np.ndarray | None = None,
                     slot: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed states (n, G, C, T), or written into ``X`` (n, P, C, T) at the ``slot`` of each series, and their
    model variances (T, G, n): the covariance recursions (steady state plus transients), then the data passes
    with their gains."""
    steady = _steady_states(q, r, F, GG)
    Q = q[:, None, None] * GG[None]
    P0 = _diffuse_prior(r, F.shape[0], dt)
    forward = _forward_covariances(layout, valid, steady, F, Q, r, P0)
    backward, smoothed_variance = _backward_covariances(layout, steady, forward, F)
    if X is None:
        X, slot = np.zeros((F.shape[0],) + z.shape), np.arange(z.shape[0])
    _data_passes(z, valid & layout.in_segment, layout, steady, forward, backward, F, X, slot)
    return X, smoothed_variance


# -------------------------------------------------------------------------------------------------- impacts
def _impact_weights(impacts: np.ndarray, rate: float) -> np.ndarray:
    """Blend weights (G, T) in [0, 1] from the impact samples (G, T): 1 from ``IMPACT_WINDOW[0]`` before to
    ``IMPACT_WINDOW[1]`` after each impact, with raised-cosine ramps of ``IMPACT_RAMP`` outside."""
    before, after = IMPACT_WINDOW
    offsets = np.arange(-int(np.ceil((before + IMPACT_RAMP) * rate)), int(np.ceil((after + IMPACT_RAMP) * rate)) + 1)
    t = offsets / rate
    rising = np.clip((t + before + IMPACT_RAMP) / IMPACT_RAMP, 0.0, 1.0)
    falling = np.clip((after + IMPACT_RAMP - t) / IMPACT_RAMP, 0.0, 1.0)
    kernel = 0.5 - 0.5 * np.cos(np.pi * np.minimum(rising, falling))
    full = scipy.signal.fftconvolve(impacts.astype(float), kernel[None], axes=1)
    weights = full[:, -offsets[0]:-offsets[0] + impacts.shape[1]]
    return np.where(weights < 1e-9, 0.0, np.where(weights > 1.0 - 1e-9, 1.0, weights))   # FFT round-off


def _impact_series(impacts, shape: tuple[int, ...], tune: str) -> np.ndarray:
    """Impact samples (G, T) of the smoother's series from ``impacts`` given per sample (T,) or per sample and
    point (``shape`` without its last axis)."""
    impacts = np.asarray(impacts, bool)
    points = shape[:-1] if len(shape) >= 2 else shape
    if impacts.shape not in (shape[:1], points):
        raise ValueError(f"Expected `impacts` of shape {shape[:1]} or {points}, got {impacts.shape}")
    per_sample = impacts.reshape(impacts.shape + (1,) * (len(shape) - impacts.ndim))
    return _series(np.broadcast_to(per_sample, shape), tune).any(axis=1)


def _second_difference_kernels(lam: np.ndarray, F: np.ndarray, GG: np.ndarray, half: int) -> np.ndarray:
    """Impulse responses (…, 2 half + 1) from the data to the second difference of the steady smoother's
    position at bandwidths ``lam`` (…): ``(2 cos ω - 2) H(ω)``, ``H = λA / (λA + B)``, zero-phase."""
    size = 1 << int(np.ceil(np.log2(8 * half + 8)))
    omega = np.linspace(0.0, np.pi, size // 2 + 1)
    A, B = _model_spectra(F, GG, np.maximum(omega, 1e-12))
    H = lam[..., None] * A / (lam[..., None] * A + B)
    impulse = np.fft.irfft((2.0 * np.cos(omega) - 2.0) * H, n=size, axis=-1)
    return np.concatenate([impulse[..., -half:], impulse[..., :half + 1]], axis=-1)


def _window_risks(z: np.ndarray, valid: np.ndarray, inside: np.ndarray, spectrum: _PositionSpectrum,
                  floor: np.ndarray, lam: np.ndarray, F: np.ndarray, GG: np.ndarray, dt: float,
                  budget: int = 4_000_000) -> np.ndarray:
    """Stein's unbiased estimate of the acceleration's squared error over the ``inside`` samples (G, T) of each
    series (G, C, T) with noise levels ``floor`` (G,), smoothed at bandwidths ``lam`` (K, G), up to a constant:
    ``Σ (Δ²p̂ - Δ²z)² + 2 N C E[Δ²v · Δ²(S v)]`` with the steady smoother ``S`` and the noise spectrum (the
    time-domain form of :func:`_tune_acceleration`'s risk).  ``Δ²p̂`` is the steady smoother's, by its impulse
    response, at the samples whose support is measured throughout (every ``stride``-th, to keep ``budget``
    products)."""
    G, C, T = z.shape
    omega0 = (lam.min() / dt ** 2) ** (1.0 / (2 * F.shape[0])) * dt                          # rad/sample
    half = int(min(np.ceil(20.0 / omega0), (T - 1) // 2))
    missing = np.concatenate([np.zeros((G, 1)), np.cumsum(~valid, axis=1)], axis=1)
    k = np.arange(half, T - half)
    covered = missing[:, k + half + 1] - missing[:, k - half] == 0
    series, sample = np.nonzero(inside[:, k] & covered)
    sample = sample + half
    stride = max(1, int(np.ceil(series.size * (2 * half + 1) * C / budget)))
    series, sample = series[::stride], sample[::stride]
    taps = sample[:, None] + np.arange(-half, half + 1)[None, :]                                 # (P, L)
    data = z[series[:, None], :, taps].transpose(0, 2, 1)                                         # (P, C, L)
    observed = data[:, :, half - 1] - 2.0 * data[:, :, half] + data[:, :, half + 1]
    kernels = _second_difference_kernels(lam, F, GG, half)[:, series, ::-1]                      # (K, P, L)
    residual = np.einsum("pcl,kpl->kpc", data, kernels) - observed[None]
    squares = np.zeros(lam.shape)
    np.add.at(squares, (slice(None), series), (residual * residual).sum(axis=-1))
    counts = np.bincount(series, minlength=G) * stride
    A, B, g = spectrum.model_signal, spectrum.model_noise, spectrum.noise_shape
    H = lam[..., None] * A / (lam[..., None] * A + B)                                         # (K, G, J)
    w = (2.0 * np.sin(spectrum.omega / 2)) ** 4
    cross = (H * (w * g)).mean(axis=-1) * floor[None]                                          # (K, G)
    return squares * stride + 2.0 * counts[None] * C * cross


def _adapted_at_impacts(z: np.ndarray, valid: np.ndarray, layout: _Layout, states: np.ndarray, slot: np.ndarray,
                        q: np.ndarray, r: np.ndarray, F: np.ndarray, GG: np.ndarray, dt: float, rate: float,
                        spectrum: _PositionSpectrum, impacts: np.ndarray) -> None:
    """A wider bandwidth blended into the ``states`` (n, P, C, T; series ``g`` at ``slot[g]``) around the
    impacts (issue 29).

    For each series with impacts, the bandwidths ``_IMPACT_FACTORS`` × its own are scored inside the impact
    windows by the estimated acceleration error (:func:`_window_risks`; each series' excess risk plus
    ``_IMPACT_POOLING`` times the average's, as in :func:`_tune_acceleration`).  A series whose best is wider
    than its own is smoothed again at that bandwidth, blended in with the windows' weights.  Where the data carry
    no more detail around the impacts than elsewhere, the trial's own bandwidth wins and nothing changes.
    """
    order = F.shape[0]
    weights = _impact_weights(impacts, rate) * layout.in_segment
    bandwidths = np.concatenate([[1.0], _IMPACT_FACTORS])
    cutoff = (q / r / dt ** 2) ** (1.0 / (2 * order)) / (2 * np.pi)                          # Hz
    # a cut-off beyond a quarter of the sampling rate hardly smooths (and its covariances barely settle)
    allowed = cutoff[None] * bandwidths[:, None] <= 0.25 * rate                                 # (K, G)
    hit = np.flatnonzero((weights >= 0.5).any(axis=1) & allowed[1])
    if hit.size == 0:
        return
    factors = bandwidths ** (2 * order)
    lam = (q[hit] / r[hit])[None] * factors[:, None]                                          # (K, H)
    risk = _window_risks(z[hit], valid[hit], weights[hit] >= 0.5, spectrum, _noise_floor(spectrum)[hit], lam, F,
                         GG, dt)
    allowed = allowed[:, hit]
    pooled = risk[:, allowed.all(axis=0)].sum(axis=1)
    own = np.where(allowed, risk, np.inf)
    choice = np.argmin(own - risk.min(axis=0) + _IMPACT_POOLING * (pooled - pooled.min())[:, None] / hit.size,
                       axis=0)
    rows = hit[choice > 0]
    if rows.size == 0:
        return
    wide_layout = _Layout(layout.in_segment[rows], layout.seg_start[rows], layout.seg_end[rows], (), ())
    wide, _ = _smoothed_states(z[rows], valid[rows], wide_layout, q[rows] * factors[choice[choice > 0]],
                               r[rows], F, GG, dt)                                             # (n, R, C, T)
    w = weights[rows][None, :, None, :]
    states[:, slot[rows]] = (1.0 - w) * states[:, slot[rows]] + w * wide


def _expected_errors(spectrum: _PositionSpectrum, q: np.ndarray, r: np.ndarray, order: int,
                     dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean squared error of each smoothed state per coordinate, estimated from the data's spectrum: the noise
    passed and the signal removed, each (G, n).

    The smoother's own covariance is that of its model (white jerk at the tuned ``q``), whose derivatives are
    far rougher than a walk's harmonics: ±1σ of it covers 92-98 % of the acceleration errors, not 68 %.  The
    error of the Wiener filter ``H`` is estimated instead: the noise passed, ``Σ w H² C r``, plus the signal removed,
    ``(Σ w (1 - H)² (P - C r))⁺`` over the band up to twice the cut-off (beyond it the signal is buried in the
    noise), with ``w = (2 sin(ω/2) / Δt)^(2d)`` for the d-th derivative.
    """
    omega, P, C = spectrum.omega, spectrum.P, spectrum.C
    A, B = spectrum.model_signal, spectrum.model_noise
    lam = (q / r)[:, None]
    H = lam * A[None, :] / (lam * A[None, :] + B[None, :])                                 # (G, J)
    cutoff = (q / r / dt ** 2) ** (1.0 / (2 * order)) * dt                                  # ω₀, rad/sample
    band = omega[None, :] <= 2 * cutoff[:, None]
    N = 2 * omega.size + 1
    derivative = (2.0 * np.sin(omega / 2) / dt) ** 2
    weights = derivative[None, :] ** np.arange(order)[:, None]                             # (n, J)
    # the noise's level r × shape, with r at the Nyquist frequency: the filter's r is its level at the cut-off
    g = spectrum.noise_shape
    level = r / np.interp(np.minimum(cutoff, np.pi), omega, g)
    noise = (H * H * (C * level[:, None] * g[None, :])) @ weights.T
    removed = np.maximum((np.where(band, (1 - H) ** 2 * (P - C * level[:, None] * g[None, :]), 0.0))
                         @ weights.T, 0.0)
    return 2.0 / (N * C) * noise, 2.0 / (N * C) * removed


def _residual_profile(z: np.ndarray, positions: np.ndarray, slot: np.ndarray, measured: np.ndarray,
                      rate: float, block: int = 16) -> np.ndarray:
    """Where in time the smoother removes signal, (T, G), mean 1 over each marker's measured samples: the
    residual ``z - p̂`` summed over the coordinates, averaged over 50 ms.  Its time average is noise and
    removed signal, and the removed signal concentrates where the bandwidth falls short (heel strikes).  A block
    of markers at a time, so that the temporaries stay small."""
    G, C, T = z.shape
    half = max(1, int(round(0.025 * rate)))
    profile = np.empty((T, G))
    # blocks of nearly equal width: a one-marker block would sum its time average pairwise, the others in turn
    for part in np.array_split(np.arange(G), max(1, -(-G // block))):   # loop over blocks of markers
        rows = slice(part[0], part[-1] + 1)
        mask = measured[rows].T
        power = np.zeros(mask.shape)          # time-first in memory: the window sums gather along time
        residual = np.empty(mask.shape)
        for c in range(C):   # the coordinates term by term (see _finite)
            np.subtract(z[rows, c].T, positions[slot[rows], c].T, out=residual)
            residual *= residual
            power += residual
        power[~mask] = 0.0
        local = _window_sum(power, half)
        counts = _window_sum(mask, half)                      # integers: exact, and half the memory
        np.maximum(counts, 1, out=counts)
        local /= counts
        mean = np.where(mask, local, 0.0).sum(axis=0) / np.maximum(measured[rows].sum(axis=1), 1)
        local /= np.where(mean > 0, mean, 1.0)
        profile[:, rows] = local
    return profile


def _window_sum(values: np.ndarray, half: int) -> np.ndarray:
    """Sums over the window ``k - half … k + half`` along axis 0 (cut at the ends), by cumulative sums; counts
    (int32) for a boolean ``values``."""
    T = values.shape[0]
    total = np.empty((T + 1,) + values.shape[1:], np.int32 if values.dtype == bool else float)
    total[0] = 0.0
    np.cumsum(values, axis=0, out=total[1:])
    upper = np.minimum(np.arange(T) + half + 1, T)
    lower = np.maximum(np.arange(T) - half, 0)
    out = total[upper]
    out -= total[lower]
    return out


def _calibrated_variances(variance: np.ndarray, noise: np.ndarray, removed: np.ndarray,
                          profile: np.ndarray) -> np.ndarray:
    """Variances (T, G, n) whose time average is the expected squared error: the noise part follows the
    smoother's own ``variance`` (T, G, n) in time (its rise at the ends and across gaps), the removed signal
    follows the residuals' ``profile``.  ``variance`` is overwritten."""
    steady = np.maximum(_median_in_time(variance), np.finfo(float).tiny)                  # (G, n)
    variance *= (noise / steady)[None]
    for i in range(variance.shape[-1]):   # one state at a time: a (T, G) temporary, not (T, G, n)
        variance[:, :, i] += profile * removed[None, :, i]
    return variance


def _median_in_time(values: np.ndarray) -> np.ndarray:
    """``np.median(values, axis=0)``, exactly, without sorting most columns: a value that more than half of a
    column's samples hold is its median, and the smoothed variances hold their steady state outside the
    transients.  The middle sample is tried as that value; the other columns are sorted."""
    T = values.shape[0]
    median = values[T // 2].copy()
    other = (values == median[None]).sum(axis=0) <= T // 2
    if other.any():
        median[other] = np.median(values[:, other], axis=0)
    return median


def _assemble(states: np.ndarray, variance: np.ndarray, layout: _Layout, x: np.ndarray, slot: np.ndarray | None,
              q: np.ndarray, r: np.ndarray, loglik: np.ndarray, noise_slope: float, rate: float,
              order: int) -> Smoothed:
    """The :class:`Smoothed` result in the shape of the input ``x``, NaN outside the segments (no extrapolation),
    from the states (n, P, C, T) and their variances (T, G, n), both overwritten; series ``g`` at ``slot[g]`` of
    the P points (None: P = G, in order), the other points passed through (positions as in ``x``, the rest NaN).
    The fields are views: the states time-first by their strides, each standard deviation broadcast over a
    marker's coordinates (they share it), so a long trial's result costs four times its input, not six."""
    P, C, T = states.shape[1:]
    dt = 1.0 / rate
    cutoff = (q / r / dt ** 2) ** (1.0 / (2 * order)) / (2 * np.pi)
    per_marker = dict(process_noise=q, measurement_noise=np.sqrt(r), loglik=loglik, cutoff=cutoff)
    bridged, unbridged = layout.bridged, layout.unbridged
    outside = ~layout.in_segment                                      # (G, T)
    std = np.sqrt(np.maximum(variance, 0.0, out=variance), out=variance)          # (T, G, n)
    std[outside.T] = np.nan
    # before, between (long gaps) and after the segments: a run of samples at a time (a few per marker), each a
    # slice, rather than every sample's index
    for g, a, b in zip(*_runs(outside)):
        states[:, g if slot is None else slot[g], :, a:b] = np.nan
    if slot is not None:
        others = passed_through(slot, P)
        states[1:, others] = np.nan
        for j in others:   # a marker at a time: no copy of all their columns
            states[0, j] = x[:, j].T
        full = np.full((T, P, std.shape[-1]), np.nan)
        full[:, slot] = std
        std = full
        for name, values in per_marker.items():
            per_marker[name] = np.full(P, np.nan)
            per_marker[name][slot] = values
        bridged, unbridged = ([replace(gap, marker=int(slot[gap.marker])) for gap in gaps]
                              for gaps in (bridged, unbridged))
    fields = [states[i].transpose(2, 0, 1).reshape(x.shape) for i in range(order)]
    stds = [np.broadcast_to(std[:, :, i, None], (T, P, C)).reshape(x.shape) for i in range(order)]
    return Smoothed(position=fields[0], velocity=fields[1], acceleration=fields[2], position_std=stds[0],
                    velocity_std=stds[1], acceleration_std=stds[2], jerk=fields[3] if order == 4 else None,
                    jerk_std=stds[3] if order == 4 else None, noise_slope=noise_slope,
                    bridged_gaps=tuple(bridged), unbridged_gaps=tuple(unbridged), rate=float(rate), **per_marker)


def smooth(x, rate: float, *, measurement_noise: float | str = "estimate",
           process_noise: float | str | np.ndarray = "auto", max_gap: float = 0.2, order: int = 3,
           tune: str = "marker", bandwidth: str = "acceleration", impacts=None, points=None) -> Smoothed:
    """Kalman/RTS smoothing with derivatives and uncertainties (see the module docstring).

    Parameters
    ----------
    x : array_like, shape (T,), (T, 3), (T, N, 3) or (T, ...)
        Samples along axis 0 (m for marker data); NaN where missing.
    rate : float, Hz
    measurement_noise : "estimate" or float
        ``"estimate"`` (default): from the top of the band (or, with ``bandwidth="likelihood"``, by maximum
        likelihood jointly with the process noise); or the standard deviation ``σ`` of the measurement noise
        (m), e.g. ``DEFAULT_MEASUREMENT_NOISE`` (0.7 mm, typical of optical markers).  A given ``σ`` below the
        data's own noise floor does not lower the bandwidth choice's noise level.
    process_noise : "auto", float or array of shape (M,)
        ``q`` per marker; ``"auto"`` chooses it (see ``bandwidth``).  Given noise levels give the model's own
        covariances as the standard deviations; tuned ones give calibrated ones.
    max_gap : float, s
        Longest gap bridged; longer gaps stay NaN and split the trajectory.
    order : {3, 4}
        3: position, velocity, acceleration (white jerk); 4: adds the jerk state (white snap).
    tune : {"marker", "coordinate"}
        Share the noise levels between the three coordinates of a marker (when the last axis has size 3), or
        tune every coordinate on its own.
    bandwidth : {"acceleration", "likelihood"}
        Tuning criterion: least estimated acceleration error (default), or maximum likelihood of the white-jerk
        model.
    impacts : array_like of bool, shape (T,) or ``x.shape[:-1]``, optional
        True at the samples of impacts (foot strikes) of each point, e.g. from
        :func:`~mobilebody.preprocess.gait.strike_impacts`: around them (``IMPACT_WINDOW``) the bandwidth may
        rise where the data's estimated acceleration error says so (:func:`_adapted_at_impacts`).  Used with
        the tuned acceleration bandwidth only.
    points : sequence of int, optional
        With markers ``x`` (T, N, 3): smooth only these markers; the others are passed through (positions as
        given, velocities, accelerations and σ NaN; per-marker figures NaN), so that a trial whose model outputs
        are to be kept needs no full-size copies of the result.  Gap reports name the trial's markers.
    """
    x = np.asarray(x, dtype=float)
    _check_options(x, rate, order, tune, bandwidth)
    if points is not None and tune != "marker":
        raise ValueError(f"Expected `points` with tune='marker', got tune={tune!r}")
    slot = None if points is None else checked_points(points, x)
    chosen = x if slot is None else x[:, slot]
    z = _series(chosen, tune)                                         # (G, C, T)
    valid = _finite(z)                                                # (G, T)
    dt = 1.0 / rate
    F = transition_matrix(dt, order)
    GG = _unit_process_noise(dt, order)
    layout = _layout(valid, int(np.floor(max_gap * rate + 1e-9)))
    sigma = _measurement_sigma(measurement_noise, z.shape[0])
    spectrum = _PositionSpectrum.of(z, valid, F, GG) if bandwidth == "acceleration" else None
    q, r, loglik = _noise_levels(process_noise, sigma, z, valid, spectrum, dt, rate, order, F, GG, bandwidth)
    # all points' states in one array: the smoothed ones at their slots, the others passed through
    X = None if slot is None else np.zeros((order,) + x.shape[1:] + x.shape[:1])   # (n, N, 3, T)
    states, variance = _smoothed_states(z, valid, layout, q, r, F, GG, dt, X, slot)   # (n, P, C, T), (T, G, n)
    where = np.arange(z.shape[0]) if slot is None else slot
    tuned = bandwidth == "acceleration" and isinstance(process_noise, str)
    if impacts is not None and tuned:
        impacts = np.asarray(impacts, bool)
        if slot is not None and impacts.ndim == 2:
            impacts = impacts[:, slot]
        _adapted_at_impacts(z, valid, layout, states, where, q, r, F, GG, dt, rate, spectrum,
                            _impact_series(impacts, chosen.shape, tune))
    if tuned:
        noise, removed = _expected_errors(spectrum, q, r, order, dt)
        profile = _residual_profile(z, states[0], where, valid & layout.in_segment, rate)
        variance = _calibrated_variances(variance, noise, removed, profile)
    slope = spectrum.noise_slope if spectrum is not None else np.nan
    return _assemble(states, variance, layout, x, slot, q, r, loglik, slope, rate, order)


def smooth_trial(trial, **options) -> Smoothed:
    """:func:`smooth` applied to all length-valued points of a :class:`~mobilebody.trial.Trial` (T, N, 3)."""
    if trial.n_frames < MIN_FRAMES:
        raise MobileBodyError(f"{trial.source}: {trial.n_frames} frames: the smoother tunes itself on at least "
                              f"{MIN_FRAMES}")
    return smooth(trial.markers, trial.rate, **options)


def describe_gaps(gaps: tuple[GapReport, ...], labels, first_frame: int = 1, n_frames: int | None = None) -> list[str]:
    """One line per gap: marker label, Vicon frames and length; gaps at the ends of the trial are marked."""
    lines = []
    for g in gaps:
        where = ""
        if g.first == 0:
            where = ", before the first sample"
        elif n_frames is not None and g.first + g.length >= n_frames:
            where = ", after the last sample"
        lines.append(f"{labels[g.marker]}: frames {g.first + first_frame}-{g.first + first_frame + g.length - 1} "
                     f"({g.length} frames{where})")
    return lines
