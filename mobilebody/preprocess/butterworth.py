"""The classic alternative for comparison: zero-lag Butterworth low-pass, Winter's residual analysis, and
central differences.

The filter is a 2nd-order Butterworth run forward and backward (``filtfilt``), i.e. a 4th-order zero-lag filter;
its design cut-off is raised by ``1 / (√2 − 1)^(1/4)`` so that the two passes together are −3 dB at the requested
cut-off (Winter, *Biomechanics and Motor Control of Human Movement*, §3.4.4.3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.interpolate
import scipy.signal

__all__ = ["lowpass", "residual_cutoff", "central_differences", "butterworth_smooth", "Differentiated"]

_PASSES = 2
_CORRECTION = 1.0 / (np.sqrt(2.0) - 1.0) ** (1.0 / (2 * _PASSES))   # for a 2nd-order filter run twice


def lowpass(x: np.ndarray, rate: float, cutoff: float) -> np.ndarray:
    """Zero-lag 4th-order Butterworth low-pass along axis 0 (no NaN allowed); ``cutoff`` in Hz."""
    x = np.asarray(x, dtype=float)
    design = min(cutoff * _CORRECTION, 0.499 * rate)
    b, a = scipy.signal.butter(2, design, btype="low", fs=rate)
    return scipy.signal.filtfilt(b, a, x, axis=0, padtype="odd", padlen=min(3 * max(len(a), len(b)), x.shape[0] - 1))


def residual_cutoff(x: np.ndarray, rate: float, *, fmin: float = 0.5, fmax: float | None = None,
                    step: float = 0.25) -> np.ndarray:
    """Cut-off of each series (columns of ``x``, shape (T, S)) by Winter's residual analysis.

    The RMS residual ``R(fc)`` between the signal and its filtered version falls with ``fc`` and becomes a
    straight line where only noise is removed; the line is fitted on the upper half of the frequency range and
    the chosen cut-off is the lowest ``fc`` where ``R(fc)`` drops to the line's intercept (the noise RMS).
    """
    x = np.asarray(x, dtype=float).reshape(x.shape[0], -1)
    fmax = 0.4 * rate if fmax is None else fmax
    grid = np.arange(fmin, fmax + 1e-9, step)
    residual = np.array([np.sqrt(np.mean((x - lowpass(x, rate, fc)) ** 2, axis=0)) for fc in grid])   # (F, S)
    tail = grid >= 0.5 * fmax
    A = np.column_stack([np.ones(tail.sum()), grid[tail]])
    intercept = np.linalg.lstsq(A, residual[tail], rcond=None)[0][0]                                # (S,)
    below = residual <= intercept[None]
    first = np.where(below.any(axis=0), np.argmax(below, axis=0), grid.size - 1)
    cutoff = grid[first].copy()
    # linear interpolation between the grid points around the crossing
    i = np.clip(first, 1, grid.size - 1)
    s = np.arange(x.shape[1])
    r0, r1 = residual[i - 1, s], residual[i, s]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(r0 != r1, (r0 - intercept) / (r0 - r1), 1.0)
    cutoff = np.where(first > 0, grid[i - 1] + np.clip(frac, 0, 1) * step, cutoff)
    return cutoff


def central_differences(x: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity ``(x[k+1] − x[k−1]) / 2Δt`` and acceleration ``(x[k+1] − 2x[k] + x[k−1]) / Δt²`` along axis 0.

    The first and last samples (and neighbours of NaN) are NaN: central differences are undefined there.
    """
    x = np.asarray(x, dtype=float)
    velocity = np.full_like(x, np.nan)
    acceleration = np.full_like(x, np.nan)
    velocity[1:-1] = (x[2:] - x[:-2]) * (rate / 2.0)
    acceleration[1:-1] = (x[2:] - 2.0 * x[1:-1] + x[:-2]) * rate ** 2
    return velocity, acceleration


@dataclass(frozen=True)
class Differentiated:
    """Filtered positions and their central-difference derivatives (shape of the input), and the cut-offs."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    cutoff: np.ndarray


def butterworth_smooth(x, rate: float, *, cutoff: float | str = "residual", max_gap: float = 0.2) -> Differentiated:
    """Butterworth-filter and differentiate ``x`` (T, ...), with the cut-off of each series by residual analysis.

    Gaps up to ``max_gap`` seconds are filled by a cubic spline before filtering; longer gaps split the series
    (segments shorter than 16 samples are left NaN).
    """
    x = np.asarray(x, dtype=float)
    shape = x.shape
    T = shape[0]
    series = x.reshape(T, -1)
    t = np.arange(T)
    position = np.full_like(series, np.nan)
    cutoffs = np.full(series.shape[1], np.nan)
    max_gap_samples = int(np.floor(max_gap * rate + 1e-9))
    segments: dict[tuple[int, int], list[int]] = {}
    filled = series.copy()
    for s in range(series.shape[1]):   # per series, over its few gaps
        ok = np.isfinite(series[:, s])
        if ok.sum() < 16:
            continue
        idx = np.flatnonzero(ok)
        breaks = np.flatnonzero(np.diff(idx) - 1 > max_gap_samples)
        bounds = np.split(idx, breaks + 1)
        for piece in bounds:
            a, b = int(piece[0]), int(piece[-1]) + 1
            if b - a < 16:
                continue
            inside = ok[a:b]
            if not inside.all():
                spline = scipy.interpolate.CubicSpline(t[a:b][inside], series[a:b, s][inside])
                filled[a:b, s] = spline(t[a:b])
            segments.setdefault((a, b), []).append(s)
    if isinstance(cutoff, str):
        if cutoff != "residual":
            raise ValueError(f"Expected `cutoff` a frequency in Hz or 'residual', got {cutoff!r}")
        for (a, b), cols in segments.items():
            cutoffs[cols] = residual_cutoff(filled[a:b, cols], rate)
    else:
        cutoffs[:] = float(cutoff)
    for (a, b), cols in segments.items():
        for fc in np.unique(cutoffs[cols]):
            group = [c for c in cols if cutoffs[c] == fc]
            position[a:b, group] = lowpass(filled[a:b, group], rate, fc)
    velocity, acceleration = central_differences(position, rate)
    return Differentiated(position.reshape(shape), velocity.reshape(shape), acceleration.reshape(shape),
                          cutoffs.reshape(shape[1:]) if len(shape) > 1 else cutoffs)
