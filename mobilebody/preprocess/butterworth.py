"""The classic alternative for comparison: zero-lag Butterworth low-pass, Winter's residual analysis, and
central differences.

The filter is a 2nd-order Butterworth run forward and backward (``filtfilt``), i.e. a 4th-order zero-lag filter;
its design cut-off is raised by ``1 / (√2 − 1)^(1/4)`` so that the two passes together are −3 dB at the requested
cut-off (Winter, *Biomechanics and Motor Control of Human Movement*, §3.4.4.3).

:func:`butterworth_smooth` filters every series at the residual analysis' candidate cut-offs a stack of cut-offs
at a time (:func:`_bank_residual_squares`), then each series at its own cut-off (:func:`_zero_lag_each`), with
``scipy.signal.filtfilt``'s recursion (odd extension, steady-state initial conditions, direct form II transposed)
blocked into :data:`_BLOCK` samples: both passes over a block are one matrix product for all series and filters
(:class:`_BlockOperators`).  The results are filtfilt's to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.interpolate
import scipy.signal

__all__ = ["lowpass", "residual_cutoff", "central_differences", "butterworth_smooth", "Differentiated"]

_PASSES = 2
_CORRECTION = 1.0 / (np.sqrt(2.0) - 1.0) ** (1.0 / (2 * _PASSES))   # for a 2nd-order filter run twice
#: filtfilt's odd extension (samples) of a 2nd-order filter, ``3 * max(len(a), len(b))``
_PAD = 9
#: samples per block of the blocked recursion (:class:`_BlockOperators`)
_BLOCK = 24
#: candidate cut-offs filtered per stack in the residual analysis, and the samples (series × frames) filtered
#: together: a stack's states and products take about 10 × _STACK / _BLOCK times the samples' memory (≤ ~100 MB).
#: A long trial still takes at least _BANK_SERIES series a bank: the blocks' state recursion is a Python loop per
#: bank as long as the trial, so fewer series a bank would make the time grow faster than the length
_STACK = 16
_BANK_SAMPLES = 1 << 20
_BANK_SERIES = 64


def _design(cutoff, rate: float) -> np.ndarray:
    """Design frequency (Hz) of the 2nd-order filter for the zero-lag cut-off ``cutoff`` (Hz)."""
    return np.minimum(np.asarray(cutoff, dtype=float) * _CORRECTION, 0.499 * rate)


def lowpass(x: np.ndarray, rate: float, cutoff: float) -> np.ndarray:
    """Zero-lag 4th-order Butterworth low-pass along axis 0 (no NaN allowed); ``cutoff`` in Hz."""
    x = np.asarray(x, dtype=float)
    design = min(cutoff * _CORRECTION, 0.499 * rate)
    b, a = scipy.signal.butter(2, design, btype="low", fs=rate)
    return scipy.signal.filtfilt(b, a, x, axis=0, padtype="odd", padlen=min(3 * max(len(a), len(b)), x.shape[0] - 1))


def _butterworth_coefficients(design: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """``b``, ``a`` (F, 3) of 2nd-order Butterworth low-pass filters at the design frequencies (Hz): the steps of
    ``scipy.signal.butter`` (analog prototype poles ``−exp(±iπ/4)``, pre-warped bilinear transform, both zeros at
    z = −1) vectorised, equal to its coefficients to the last bit."""
    fs = 2.0                                                 # butter works on the normalised frequency
    warped = 2 * fs * np.tan(np.pi * (2 * np.asarray(design, dtype=float) / rate) / fs)
    analog = warped[:, None] * -np.exp(1j * np.pi * np.array([-1.0, 1.0]) / 4)
    poles = (2 * fs + analog) / (2 * fs - analog)
    gain = warped ** 2 * np.real(1.0 / np.prod(2 * fs - analog, axis=1))
    b = gain[:, None] * np.array([1.0, 2.0, 1.0])
    p0, p1 = poles[:, 0], poles[:, 1]
    a1 = np.real(-p1 + -p0)
    a2 = p0.real * p1.real - p0.imag * p1.imag
    return b, np.column_stack([np.ones_like(a1), a1, a2])


class _BlockOperators(NamedTuple):
    """A stack of 2nd-order filters (F of them) blocked into K samples.

    scipy's ``lfilter`` runs ``y = b0 x + s₀``, ``s ← A s + B x`` (direct form II transposed; ``A = [[−a1, 1],
    [−a2, 0]]``, ``B = (b1 − a1 b0, b2 − a2 b0)``, ``y = C s + b0 x`` with ``C = (1, 0)``).  Over a block of K samples
    ``x`` entered with state ``s``: ``y = H x + G s`` (H the lower-triangular Toeplitz matrix of the impulse
    response, ``G_k = C A^k``) and the state after it ``P x + Q s`` (``P_m = A^(K−1−m) B``, ``Q = A^K``).  The
    backward pass runs the same filter on the reversed block (J reverses), entered with its state ``s̃``, so the
    zero-lag output is ``z = JHJ (H x + G s) + JG s̃`` and its state after the block ``PJ (H x + G s) + Q s̃``.
    """

    zero_lag: np.ndarray            #: (F, K, K + 4): z from [x, s, s̃]
    forward_input: np.ndarray       #: (F, 2, K): P
    backward_input: np.ndarray      #: (F, 2, K): PJH
    backward_from_forward: np.ndarray  #: (F, 2, 2): PJG
    transition: np.ndarray          #: (F, 2, 2): Q = A^K


def _state_matrices(b: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A`` (F, 2, 2) and ``B`` (F, 2) of lfilter's direct form II transposed (see :class:`_BlockOperators`)."""
    A = np.zeros((len(b), 2, 2))
    A[:, 0, 0], A[:, 0, 1], A[:, 1, 0] = -a[:, 1], 1.0, -a[:, 2]
    return A, np.column_stack([b[:, 1] - a[:, 1] * b[:, 0], b[:, 2] - a[:, 2] * b[:, 0]])


def _block_operators(b: np.ndarray, a: np.ndarray, K: int) -> _BlockOperators:
    """The blocked form of the filters ``b``, ``a`` (F, 3) over K samples (see :class:`_BlockOperators`)."""
    A, B = _state_matrices(b, a)
    powers = np.empty((len(b), K + 1, 2, 2))
    powers[:, 0] = np.eye(2)
    for k in range(K):
        powers[:, k + 1] = powers[:, k] @ A
    G = powers[:, :K, 0, :]                                               # C A^k
    impulse = np.concatenate([b[:, :1], np.einsum("fkc,fc->fk", G[:, :K - 1], B)], axis=1)   # h[0] = b0
    lag = np.arange(K)[:, None] - np.arange(K)[None, :]
    H = np.where(lag >= 0, impulse[:, np.maximum(lag, 0)], 0.0)
    P = np.einsum("fmcd,fd->fcm", powers[:, K - 1::-1], B)                # A^(K−1−m) B
    backward = H[:, ::-1, ::-1]                                          # JHJ
    PJ = P[:, :, ::-1]
    zero_lag = np.concatenate([backward @ H, backward @ G, G[:, ::-1]], axis=2)
    return _BlockOperators(zero_lag, P, PJ @ H, PJ @ G, powers[:, K])


def _step(x, s0, s1, b, a):
    """One sample of lfilter's recursion (direct form II transposed): output and the new state."""
    y = b[0] * x + s0
    return y, b[1] * x - a[1] * y + s1, b[2] * x - a[2] * y


def _block_states(series: np.ndarray, inputs: np.ndarray, b: np.ndarray, a: np.ndarray,
                  operators: _BlockOperators) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """filtfilt's states of series (Fs, M, T) under the filters ``b``, ``a`` (F, 3): the forward pass's at the start
    of each block and the backward pass's at its end (both (nb, 2, F, M)), and the zero-lag output (F, M, r) of the
    last ``r = T mod K`` samples, which no block holds; ``inputs`` (4, F, nb, M) are ``P x`` and ``PJH x`` of each
    block (:class:`_BlockOperators`).

    As ``scipy.signal.filtfilt(b, a, x, padtype="odd", padlen=min(9, T − 1))``: the series extended by its odd
    reflection, each pass entered with ``lfilter_zi`` (the steady state of a step) times its first sample; the
    extensions and the remainder are run sample by sample, the blocks by their states alone."""
    T, nb = series.shape[-1], inputs.shape[2]
    pad = min(_PAD, T - 1)
    A, B = _state_matrices(b, a)
    steady = np.linalg.solve(np.eye(2) - A, B[..., None])[..., 0]          # lfilter_zi
    cb, ca = [b[:, i, None] for i in range(3)], [a[:, i, None] for i in range(3)]
    start = 2 * series[..., 0] - series[..., pad]                           # the extension's first sample
    s0, s1 = steady[:, :1] * start, steady[:, 1:] * start
    for t in range(pad, 0, -1):                                             # left extension 2 x₀ − x_t
        _, s0, s1 = _step(2 * series[..., 0] - series[..., t], s0, s1, cb, ca)
    transition = operators.transition.transpose(1, 2, 0)                    # (2, 2, F): Q per filter
    forward = np.empty((nb + 1, 2) + s0.shape)
    forward[0] = s0, s1
    for j in range(nb):
        np.add(np.einsum("abf,bfm->afm", transition, forward[j]), inputs[:2, :, j], out=forward[j + 1])
    s0, s1 = forward[nb]
    first = nb * _BLOCK                                                      # the remainder's first sample
    later = [series[..., t] for t in range(first, T)] + \
        [2 * series[..., -1] - series[..., T - 1 - t] for t in range(1, pad + 1)]   # right extension
    outputs = []
    for x in later:
        y, s0, s1 = _step(x, s0, s1, cb, ca)
        outputs.append(y)
    s0, s1 = steady[:, :1] * outputs[-1], steady[:, 1:] * outputs[-1]
    remainder = [None] * (T - first)
    for t in range(len(outputs) - 1, -1, -1):
        z, s0, s1 = _step(outputs[t], s0, s1, cb, ca)
        if t < len(remainder):
            remainder[t] = z
    forward = forward[:nb]
    drive = inputs[2:] + np.einsum("abf,jbfm->afjm", operators.backward_from_forward.transpose(1, 2, 0), forward)
    backward = np.empty_like(forward)
    if nb:
        backward[nb - 1] = s0, s1
    for j in range(nb - 1, 0, -1):
        np.add(np.einsum("abf,bfm->afm", transition, backward[j]), drive[:, :, j], out=backward[j - 1])
    remainder = np.stack(remainder, axis=-1) if remainder else np.empty(s0.shape + (0,))
    return forward, backward, remainder


class _Bank(NamedTuple):
    """Series (M, T) prepared for a bank of filters: their full blocks of K samples ``x``, time in block first, in a
    buffer (K + 4, nb, M) beside room for one filter's two states per block ``[x; s; s̃]``."""

    series: np.ndarray
    stacked: np.ndarray

    @classmethod
    def of(cls, series: np.ndarray) -> _Bank:
        M, T = series.shape
        nb = T // _BLOCK
        stacked = np.empty((_BLOCK + 4, nb, M))
        stacked[:_BLOCK] = series[:, :nb * _BLOCK].reshape(M, nb, _BLOCK).transpose(2, 1, 0)
        return cls(series, stacked)


def _bank_residual_squares(bank: _Bank, b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Σ_t (x − z)² (F, M) of filtfilt by each filter ``b``, ``a`` (F, 3) on each series of the bank, blocked
    (:class:`_BlockOperators`): per block the residual is one matrix product of the samples and the two passes'
    states.  Equal to ``scipy.signal.filtfilt``'s to rounding (the recursions' order differs)."""
    F, K = len(b), _BLOCK
    stacked = bank.stacked
    nb, M = stacked.shape[1:]
    operators = _block_operators(b, a, K)
    weights = np.concatenate([operators.forward_input, operators.backward_input], axis=1)   # (F, 4, K)
    inputs = weights.transpose(1, 0, 2).reshape(4 * F, K) @ stacked[:K].reshape(K, nb * M)
    forward, backward, remainder = _block_states(bank.series[None], inputs.reshape(4, F, nb, M), b, a, operators)
    residual_weights = np.eye(K, K + 4) - operators.zero_lag                                # x − z from [x, s, s̃]
    columns = stacked.reshape(K + 4, nb * M)
    miss = np.empty((K, nb * M))
    squares = np.empty((F, M))
    for f in range(F):
        stacked[K:K + 2] = forward[:, :, f].transpose(1, 0, 2)
        stacked[K + 2:] = backward[:, :, f].transpose(1, 0, 2)
        np.matmul(residual_weights[f], columns, out=miss)
        squares[f] = np.einsum("kr,kr->r", miss, miss).reshape(nb, M).sum(axis=0)
    return squares + ((bank.series[:, nb * K:] - remainder) ** 2).sum(axis=-1)


def _zero_lag_each(series: np.ndarray, b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """filtfilt (F, T) of series f (F, T) by filter f (``b``, ``a`` (F, 3)), blocked (:class:`_BlockOperators`);
    equal to ``scipy.signal.filtfilt`` series by series to rounding."""
    F, T = series.shape
    K = _BLOCK
    nb = T // K
    blocks = series[:, :nb * K].reshape(F, nb, K)
    operators = _block_operators(b, a, K)
    weights = np.concatenate([operators.forward_input, operators.backward_input], axis=1)   # (F, 4, K)
    inputs = np.matmul(blocks, weights.transpose(0, 2, 1)).transpose(2, 0, 1)[..., None]     # (4, F, nb, 1)
    forward, backward, remainder = _block_states(series[:, None], inputs, b, a, operators)
    stacked = np.concatenate([blocks, forward[..., 0].transpose(2, 0, 1), backward[..., 0].transpose(2, 0, 1)],
                             axis=2)
    z = np.matmul(stacked, operators.zero_lag.transpose(0, 2, 1))                # (F, nb, K)
    return np.concatenate([z.reshape(F, nb * K), remainder[:, 0]], axis=1)


def _rms_residuals(series: np.ndarray, rate: float, cutoffs: np.ndarray) -> np.ndarray:
    """RMS residuals (F, S) between the series (S, T) and their zero-lag low-passes at the cut-offs (F,) (Hz), as
    :func:`lowpass` would give them; cut-offs whose design frequency is the same (those clipped below Nyquist)
    are filtered once, the others :data:`_STACK` at a time."""
    designs, which = np.unique(_design(cutoffs, rate), return_inverse=True)
    b, a = _butterworth_coefficients(designs, rate)
    squares = np.empty((len(designs), series.shape[0]))
    chunk = max(_BANK_SERIES, _BANK_SAMPLES // series.shape[1])
    for first in range(0, series.shape[0], chunk):                   # a long trial's series a bank at a time
        bank = _Bank.of(series[first:first + chunk])
        for rows in np.array_split(np.arange(len(designs)), -(-len(designs) // _STACK)):   # stacks of even size
            squares[rows, first:first + chunk] = _bank_residual_squares(bank, b[rows], a[rows])
    return np.sqrt(squares / series.shape[1])[which.ravel()]


def residual_cutoff(x: np.ndarray, rate: float, *, fmin: float = 0.5, fmax: float | None = None,
                    step: float = 0.25) -> np.ndarray:
    """Cut-off of each series (columns of ``x``, shape (T, S)) by Winter's residual analysis.

    The RMS residual ``R(fc)`` between the signal and its filtered version falls with ``fc`` and becomes a
    straight line where only noise is removed; the line is fitted on the upper half of the frequency range and
    the chosen cut-off is the lowest ``fc`` where ``R(fc)`` drops to the line's intercept (the noise RMS).

    The residuals of all series at a stack of candidates come from one blocked pass (:func:`_bank_residual_squares`);
    below the upper half only those up to each series' first drop to the intercept are computed, the only ones
    the choice reads.
    """
    x = np.asarray(x, dtype=float).reshape(x.shape[0], -1)
    fmax = 0.4 * rate if fmax is None else fmax
    grid = np.arange(fmin, fmax + 1e-9, step)
    tail = grid >= 0.5 * fmax
    series = np.ascontiguousarray(x.T)
    residual = np.full((grid.size, x.shape[1]), np.nan)                                          # (F, S)
    residual[tail] = _rms_residuals(series, rate, grid[tail])
    A = np.column_stack([np.ones(tail.sum()), grid[tail]])
    intercept = np.linalg.lstsq(A, residual[tail], rcond=None)[0][0]                                # (S,)
    searching = np.ones(x.shape[1], dtype=bool)
    low, first_row, stack = np.count_nonzero(~tail), 0, _STACK   # the grid below the tail, from its lowest up
    while first_row < low and searching.any():
        rows = np.arange(first_row, min(first_row + stack, low))
        residual[np.ix_(rows, searching)] = _rms_residuals(series[searching], rate, grid[rows])
        searching &= ~(residual[rows] <= intercept[None]).any(axis=0)
        first_row, stack = rows[-1] + 1, max(_STACK // 2, 1)    # the rest mostly cross soon after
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


def _segments(series: np.ndarray, rate: float, max_gap: float) -> tuple[np.ndarray, dict]:
    """The series (T, S) with gaps up to ``max_gap`` seconds filled by a cubic spline, and the segments
    ``(first, end) → series`` that longer gaps leave (segments shorter than 16 samples dropped), in the order
    the series first reach them."""
    T = series.shape[0]
    t = np.arange(T)
    max_gap_samples = int(np.floor(max_gap * rate + 1e-9))
    finite = np.isfinite(series)
    complete = finite.all(axis=0)
    segments: dict[tuple[int, int], list[int]] = {}
    filled = series.copy()
    for s in range(series.shape[1]):   # per series, over its few gaps
        if complete[s] and T >= 16:
            segments.setdefault((0, T), []).append(s)
            continue
        ok = finite[:, s]
        if ok.sum() < 16:
            continue
        idx = np.flatnonzero(ok)
        breaks = np.flatnonzero(np.diff(idx) - 1 > max_gap_samples)
        for piece in np.split(idx, breaks + 1):
            a, b = int(piece[0]), int(piece[-1]) + 1
            if b - a < 16:
                continue
            inside = ok[a:b]
            if not inside.all():
                spline = scipy.interpolate.CubicSpline(t[a:b][inside], series[a:b, s][inside])
                filled[a:b, s] = spline(t[a:b])
            segments.setdefault((a, b), []).append(s)
    return filled, segments


def butterworth_smooth(x, rate: float, *, cutoff: float | str = "residual", max_gap: float = 0.2) -> Differentiated:
    """Butterworth-filter and differentiate ``x`` (T, ...), with the cut-off of each series by residual analysis.

    Gaps up to ``max_gap`` seconds are filled by a cubic spline before filtering; longer gaps split the series
    (segments shorter than 16 samples are left NaN).  Each segment's series are filtered together, each at its
    own cut-off (:func:`_zero_lag_each`; equal to :func:`lowpass` series by series to rounding).
    """
    if isinstance(cutoff, str) and cutoff != "residual":
        raise ValueError(f"Expected `cutoff` a frequency in Hz or 'residual', got {cutoff!r}")
    x = np.asarray(x, dtype=float)
    shape = x.shape
    series = x.reshape(shape[0], -1)
    position = np.full_like(series, np.nan)
    cutoffs = np.full(series.shape[1], np.nan if isinstance(cutoff, str) else float(cutoff))
    filled, segments = _segments(series, rate, max_gap)
    if isinstance(cutoff, str):
        for (a, b), cols in segments.items():
            cutoffs[cols] = residual_cutoff(filled[a:b, cols], rate)
    # a series split by a long gap has one cut-off, its segment reached last's (as before: one per series)
    for (a, b), cols in segments.items():
        coefficients = _butterworth_coefficients(_design(cutoffs[cols], rate), rate)
        position[a:b, cols] = _zero_lag_each(np.ascontiguousarray(filled[a:b, cols].T), *coefficients).T
    velocity, acceleration = central_differences(position, rate)
    return Differentiated(position.reshape(shape), velocity.reshape(shape), acceleration.reshape(shape),
                          cutoffs.reshape(shape[1:]) if len(shape) > 1 else cutoffs)
