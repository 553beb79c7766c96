"""The classic alternative for comparison: zero-lag Butterworth low-pass, Winter's residual analysis, and
central differences.

The filter is a 2nd-order Butterworth run forward and backward (``filtfilt``), i.e. a 4th-order zero-lag filter;
its design cut-off is raised by ``1 / (√2 − 1)^(1/4)`` so that the two passes together are −3 dB at the requested
cut-off (Winter, *Biomechanics and Motor Control of Human Movement*, §3.4.4.3).

:func:`butterworth_smooth` chooses each series' cut-off without filtering it at the candidates: a candidate's
residual square sum (:func:`_bank_residual_squares`) is a Parseval sum over the series' second differences'
spectrum, computed once for all candidates (:class:`_Bank`), less edge terms in closed form that cost the same
whatever the trial's length (:func:`_edge_terms`); both equal ``scipy.signal.filtfilt``'s (odd extension,
steady-state initial conditions) to rounding.  It then filters each series at its own cut-off
(:func:`_zero_lag_each`) with filtfilt's recursion blocked into :data:`_BLOCK` samples: both passes over a block are
one matrix product for all series (:class:`_BlockOperators`).  The results are filtfilt's to rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import NamedTuple

import numpy as np
import scipy.fft
import scipy.interpolate
import scipy.signal

from .columns import checked_points, passed_through

__all__ = ["lowpass", "residual_cutoff", "central_differences", "butterworth_smooth", "Differentiated"]

_PASSES = 2
_CORRECTION = 1.0 / (np.sqrt(2.0) - 1.0) ** (1.0 / (2 * _PASSES))   # for a 2nd-order filter run twice
#: filtfilt's odd extension (samples) of a 2nd-order filter, ``3 * max(len(a), len(b))``
_PAD = 9
#: samples per block of the blocked recursion (:class:`_BlockOperators`)
_BLOCK = 24
#: candidate cut-offs below the residual analysis' tail computed at once (the first stack; later ones half of it)
_STACK = 16
#: finite samples either side of a gap that its spline is fitted to (:func:`_segments`)
_SPLINE_REACH = 40
#: samples (series × frames) handled at once where the temporaries grow with the trial's length: small enough
#: that the allocator reuses their memory instead of mapping fresh pages for each
_CHUNK = 1 << 18
#: the residual analysis drops the filters' responses below e^−_DECAY (≈ 2e−22) of their start, and pads the
#: Parseval sums' transforms beyond e^−_ALIAS (≈ 4e−31) of their squared responses' decay (the circular aliasing):
#: both below rounding even where a residual is 1e−8 of the terms it is summed from (a low cut-off, noisy series)
_DECAY = 50.0
_ALIAS = 70.0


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


def _recur(states: np.ndarray, transition: np.ndarray, drive: np.ndarray, order: range, step: int) -> None:
    """``states[j + step] = Q states[j] + drive[:, :, j]`` for j in ``order``, in place: states (n, 2, F, M), Q
    (F, 2, 2), drive (2, F, n, M)."""
    q00, q01, q10, q11 = (transition[:, r, c, None] for r, c in ((0, 0), (0, 1), (1, 0), (1, 1)))
    for j in order:
        (s0, s1), (n0, n1) = states[j], states[j + step]
        np.multiply(q00, s0, out=n0)
        n0 += q01 * s1
        n0 += drive[0, :, j]
        np.multiply(q10, s0, out=n1)
        n1 += q11 * s1
        n1 += drive[1, :, j]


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
    forward = np.empty((nb + 1, 2) + s0.shape)
    forward[0] = s0, s1
    _recur(forward, operators.transition, inputs[:2], range(nb), 1)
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
    _recur(backward, operators.transition, drive, range(nb - 1, 0, -1), -1)
    remainder = np.stack(remainder, axis=-1) if remainder else np.empty(s0.shape + (0,))
    return forward, backward, remainder


def _zero_lag_each(series: np.ndarray, b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """filtfilt (F, T) of series f (F, T) by filter f (``b``, ``a`` (F, 3)), blocked (:class:`_BlockOperators`);
    equal to ``scipy.signal.filtfilt`` series by series to rounding."""
    z = np.empty(series.shape)
    for rows, values in _zero_lag_rows(series, b, a):
        z[rows] = values
    return z


def _zero_lag_rows(series: np.ndarray, b: np.ndarray, a: np.ndarray):
    """:func:`_zero_lag_each` a few series at a time: ``(rows, filtered)`` pairs, so that the products' temporaries
    and results stay small (the blocks' states come from one recursion for all series)."""
    F, T = series.shape
    K = _BLOCK
    nb = T // K
    blocks = series[:, :nb * K].reshape(F, nb, K)
    operators = _block_operators(b, a, K)
    weights = np.concatenate([operators.forward_input, operators.backward_input], axis=1)   # (F, 4, K)
    inputs = np.matmul(blocks, weights.transpose(0, 2, 1)).transpose(2, 0, 1)[..., None]     # (4, F, nb, 1)
    forward, backward, remainder = _block_states(series[:, None], inputs, b, a, operators)
    states = np.concatenate([forward[..., 0], backward[..., 0]], axis=1).transpose(2, 0, 1)  # (F, nb, 4)
    from_samples = operators.zero_lag[:, :, :K].transpose(0, 2, 1)
    from_states = operators.zero_lag[:, :, K:].transpose(0, 2, 1)
    chunk = max(1, _CHUNK // T)
    for first in range(0, F, chunk):
        rows = slice(first, min(first + chunk, F))
        z = np.empty((rows.stop - first, T))
        out = z[:, :nb * K].reshape(rows.stop - first, nb, K)
        np.matmul(blocks[rows], from_samples[rows], out=out)
        out += np.matmul(states[rows], from_states[rows])
        z[:, nb * K:] = remainder[rows, 0]
        yield rows, z


def _stein(P: np.ndarray, R: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """X (F, 2, 2) with ``X = P X Q + R``, i.e. ``Σ_k P^k R Q^k``: the closed forms of the sums over all time of
    the products of free responses below."""
    kron = np.einsum("fij,flk->fikjl", P, Q).reshape(len(R), 4, 4)
    return np.linalg.solve(np.eye(4) - kron, R.reshape(len(R), 4, 1)).reshape(len(R), 2, 2)


def _chebyshev(a: np.ndarray, n: int) -> np.ndarray:
    """``U_k = (p^k − p̄^k) / (p − p̄)`` (F, n + 1) for k = −1 … n − 1 (at index k + 1), p the pole of each filter's
    ``1 + a1 z⁻¹ + a2 z⁻²``, so that ``A^k = U_k A − a2 U_(k−1) I`` for lfilter's state matrix
    (:func:`_state_matrices`).

    From the poles' radius and angle (from −1 for poles in the left half-plane): products of A lose digits as
    the poles near ±1, where its eigenvectors become parallel."""
    k = np.arange(-1, n)
    sine = np.array([math.sqrt(float(4 * Fraction(a2) - Fraction(a1) ** 2)) / (2 * math.sqrt(a2)) for _, a1, a2 in a])
    wave = np.sin(np.arcsin(np.minimum(sine, 1.0))[:, None] * k) * np.where((a[:, 1:2] > 0) & (k % 2 == 0), -1.0, 1.0)
    with np.errstate(under="ignore"):
        return np.exp((k - 1) * (0.5 * np.log1p(a[:, 2:] - 1.0))) * wave / sine[:, None]


def _decay_rate(a: np.ndarray) -> np.ndarray:
    """−ln |p| per sample of the filters' poles (their radius is √a2)."""
    return -0.5 * np.log(a[:, 2])


def _span(rate):
    """Samples over which responses decaying at ``rate`` (per sample) fall by e^−_DECAY."""
    return np.ceil(_DECAY / np.asarray(rate)).astype(int) + 8


class _Bank(NamedTuple):
    """Series (S, T) prepared for the residual analysis of filters whose poles decay at least at ``rate``.

    filtfilt's residual over the series is that of ``x̄`` — its odd extension ``ext`` (N = T + 2p samples) continued
    by its first sample before it and its last, ``x_e``, after it — less the response to the backward pass's
    initial state (:func:`_edge_terms`).  Butterworth's zeros at z = −1 make ``1 − H(z)H(1/z) = c D(z)/(A(z)A(1/z))``
    with ``D = (z − 2 + z⁻¹)²`` and ``c = A(−1)²/16``, so that residual is a filter of the second differences
    ``y = (z − 2 + z⁻¹) x̄`` — zero outside the extension, and free of the positions' offset and trend.  Its square
    sum over all time is a Parseval sum of ``|Y|²`` (``power``, with the one-sided spectrum's weights); the parts
    outside the series come from the ``head`` and ``tail`` of y and the ``end`` of ``ext − x_e`` (and ``start``,
    ``ext₀ − x_e``), each as long as the slowest filter's memory or the extension."""

    series: np.ndarray      #: (S, T)
    power: np.ndarray       #: (S, M // 2 + 1): |Y_k|² × (1 or 2) / M
    head: np.ndarray        #: (S, W): y at u = 0 … W − 1
    tail: np.ndarray        #: (S, W): y at u = N − W … N − 1
    end: np.ndarray         #: (S, W): ext − x_e at u = N − W … N − 1
    start: np.ndarray       #: (S,): ext₀ − x_e
    length: int             #: N
    fft: int                #: M ≥ N + the slowest filter's memory
    pad: int                #: p
    rate: float             #: the slowest decay (per sample) the bank holds enough of

    @classmethod
    def of(cls, series: np.ndarray, rate: float = 1.0) -> _Bank:
        """The bank of series (S, T) for filters whose poles decay at least at ``rate`` (−ln |p| per sample)."""
        series = np.asarray(series, dtype=float)
        S, T = series.shape
        p = min(_PAD, T - 1)
        N = T + 2 * p
        span = int(_span(rate))
        window = min(N, p + 2 * span + 4)
        M = scipy.fft.next_fast_len(N + int(np.ceil(_ALIAS / rate)) + 8, real=True)
        power, head = np.empty((S, M // 2 + 1)), np.empty((S, window))
        tail = np.empty((S, window)) if window < N else head              # the whole of y, when it is short
        end, start = np.empty((S, min(N, span))), np.empty(S)
        chunk = max(1, _CHUNK // M)
        y = head if window == N else np.empty((min(chunk, S), N))
        for first in range(0, S, chunk):
            rows = slice(first, min(first + chunk, S))
            x = series[rows]
            ext = np.concatenate([2 * x[:, :1] - x[:, p:0:-1], x, 2 * x[:, -1:] - x[:, -2:-2 - p:-1]], axis=1)
            step = np.diff(ext, axis=1)
            into = y[rows] if window == N else y[:rows.stop - first]
            into[:, 0], into[:, -1] = (step[:, 0], -step[:, -1]) if N > 1 else (0.0, 0.0)
            np.subtract(step[:, 1:], step[:, :-1], out=into[:, 1:N - 1])
            Y = scipy.fft.rfft(into, n=M, axis=1)
            np.add(np.square(Y.real), np.square(Y.imag), out=power[rows])
            if window < N:
                head[rows], tail[rows] = into[:, :window], into[:, N - window:]
            np.subtract(ext[:, N - end.shape[1]:], ext[:, -1:], out=end[rows])
            start[rows] = ext[:, 0] - ext[:, -1]
        power[:, 1:(M + 1) // 2] *= 2
        power /= M
        return cls(series, power, head, tail, end, start, N, M, p, rate)


class _Constants(NamedTuple):
    """Per filter (F of them): lfilter's ``A``, ``B`` (:func:`_state_matrices`) and ``steady`` (lfilter_zi); c;
    ``B_d`` of ``(1 − z⁻¹)/A`` (same A); and the sums over all time of free responses' products
    ``Z_d = Σ A^k B_d C A^k`` (the backward pass's state after the forward pass's free response), ``Y_d = Σ (A^k)ᵀ
    K_dᵀ K_d A^k`` with ``K_d = C (I + Z_d A)`` (the square of both passes' free response), ``Y_c = Σ (A^k)ᵀ Cᵀ C
    A^k`` (of one pass's) and ``X = Σ A^k B C A^k``."""

    A: np.ndarray
    B: np.ndarray
    steady: np.ndarray
    c: np.ndarray
    Bd: np.ndarray
    Yd: np.ndarray
    Yc: np.ndarray
    Zd: np.ndarray
    X: np.ndarray

    @classmethod
    def of(cls, b: np.ndarray, a: np.ndarray) -> _Constants:
        A, B = _state_matrices(b, a)
        C = np.array([1.0, 0.0])
        AT = A.transpose(0, 2, 1)
        Bd = np.column_stack([-1.0 - a[:, 1], -a[:, 2]])
        Zd = _stein(A, Bd[:, :, None] * C, A)
        Kd = C + np.einsum("fk,fkl->fl", Zd[:, 0], A)
        c = np.array([math.fsum([1.0, -a1, a2]) for _, a1, a2 in a]) ** 2 / 16
        steady = np.linalg.solve(np.eye(2) - A, B[..., None])[..., 0]
        return cls(A, B, steady, c, Bd, _stein(AT, Kd[:, :, None] * Kd[:, None], A),
                   _stein(AT, np.broadcast_to(np.outer(C, C), A.shape), A), Zd, _stein(A, B[:, :, None] * C, A))


def _parseval(bank: _Bank, a: np.ndarray) -> np.ndarray:
    """Σ over all time of the residual of ``x̄`` (F, S) (:class:`_Bank`): the Parseval sum of |Y|² weighted by
    ``(1 − |H|²)² / (2 − 2 cos ω)² = (4 sin²(ω/2))² / (16 (Ω⁴ cos⁴(ω/2) + sin⁴(ω/2)))²``, the Butterworth response
    with ``Ω² = A(1)/A(−1)``.  The zero padding is longer than the filters' memory, so the circular aliasing is
    below rounding."""
    omega2 = np.array([math.fsum([1.0, a1, a2]) / math.fsum([1.0, -a1, a2]) for _, a1, a2 in a])
    half = np.pi * np.arange(bank.power.shape[1]) / bank.fft
    sin2, cos4 = np.sin(half) ** 2, np.cos(half) ** 4
    weights = sin2 / (4.0 * (omega2[:, None] ** 2 * cos4 + sin2 ** 2))
    return np.square(weights, out=weights) @ bank.power.T


def _quadratic(v: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``vᵀ M v`` (S, F) of vectors v (S, F, 2) and matrices M (F, 2, 2)."""
    v0, v1 = v[..., 0], v[..., 1]
    return v0 * v0 * M[:, 0, 0] + v0 * v1 * (M[:, 0, 1] + M[:, 1, 0]) + v1 * v1 * M[:, 1, 1]


def _times(v: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``M v`` (S, F, 2) of vectors v (S, F, 2) and matrices M (F, 2, 2)."""
    return v[..., :1] * M[:, :, 0] + v[..., 1:] * M[:, :, 1]


def _stacked(bank_rows: np.ndarray, kernels: np.ndarray) -> np.ndarray:
    """``Σ_j rows[:, j] kernels[f, j]`` (S, F, c) of rows (S, W) and kernels (F, W, c): one matrix product."""
    F, W, c = kernels.shape
    return (bank_rows @ kernels.transpose(1, 0, 2).reshape(W, F * c)).reshape(-1, F, c)


def _difference_pass(inputs, s0, s1, a1, a2) -> tuple[list, np.ndarray, np.ndarray]:
    """``(1 − z⁻¹)/A`` run over the inputs (each (S, 1) or (S, F)) from the state ``s0, s1`` (S, F) (lfilter's
    direct form II transposed): the outputs and the state after them."""
    outputs = []
    for x in inputs:
        y = x + s0
        s0, s1 = s1 - x - a1 * y, -a2 * y
        outputs.append(y)
    return outputs, s0, s1


def _edge_terms(bank: _Bank, k: _Constants, a: np.ndarray, L: int) -> np.ndarray:
    """What the filters' Parseval sums (:func:`_parseval`) hold beyond filtfilt's residual square sums (S, F), for
    filters whose responses fall by e^−_DECAY within L samples.

    On the extension, ``e = v − g``: ``v = −c ((1 − z)/A(1/z)) w``, ``w = ((1 − z⁻¹)/A(z)) y``, and
    ``g_u = C A^(N−1−u) φ`` the backward pass's start from ``lfilter_zi`` times the last output instead of the
    continued output (:func:`_end_states`).  So the sum over the series is the sum over all time of v², less v²
    before and after the series, less ``2 Σ v g`` (:func:`_cross`), plus ``Σ g²``.  v at the p extension samples
    each side comes from both passes run there, entered with their states: before the series the backward pass's
    from all of w after it (a kernel of y in closed form), after it the forward pass's from y before; beyond the
    extension v is the passes' free response, whose square sum is a closed form of the state there."""
    N, p = bank.length, bank.pad
    A, a1, a2 = k.A, a[:, 1], a[:, 2]
    U = _chebyshev(a, max(L, p + 1) + 2)

    def powers(v):                                               # A^j v (F, n, 2), j = 0 … n − 1
        return U[:, 1:, None] * (A @ v[:, :, None])[:, None, :, 0] - a2[:, None, None] * U[:, :-1, None] * v[:, None]

    def power(j):                                                # A^j (F, 2, 2)
        return U[:, j + 1, None, None] * A - a2[:, None, None] * U[:, j, None, None] * np.eye(2)

    ABd = powers(k.Bd)
    W = min(N, p + L)
    entry = np.concatenate([(k.Zd[:, None] @ ABd[:, :p][:, ::-1, :, None])[..., 0],
                            powers(k.Bd + (A @ k.Zd @ k.Bd[:, :, None])[..., 0])[:, :W - p]], axis=1)
    zero = np.zeros((len(bank.start), len(a)))
    w, *_ = _difference_pass([bank.head[:, u, None] for u in range(p)], zero, zero, a1, a2)
    state = _stacked(bank.head[:, :W], entry)                    # the backward pass's before the extension's end
    v, s0, s1 = _difference_pass(w[::-1], state[..., 0], state[..., 1], a1, a2)
    outside = np.square(v).sum(axis=0) + _quadratic(np.stack([s0, s1], axis=2), k.Yc)
    n = min(N - p, L)
    state = _stacked(bank.tail[:, bank.tail.shape[1] - p - 1::-1][:, :n], ABd[:, :n])   # the forward pass's
    w, s0, s1 = _difference_pass([bank.tail[:, u - p, None] for u in range(p)], state[..., 0], state[..., 1], a1, a2)
    after = np.stack([s0, s1], axis=2)
    state = _times(after, k.Zd)
    v, *_ = _difference_pass(w[::-1], state[..., 0], state[..., 1], a1, a2)
    outside = k.c ** 2 * (outside + np.square(v).sum(axis=0) + _quadratic(after, k.Yd))
    phi = _end_states(bank, k, powers, L)
    gram = power(p).transpose(0, 2, 1) @ k.Yc @ power(p)
    if N - p < U.shape[1] - 1:
        gram -= power(N - p).transpose(0, 2, 1) @ k.Yc @ power(N - p)
    return outside + 2 * _cross(bank, k, a, U, phi, L) - _quadratic(phi, gram)


def _end_states(bank: _Bank, k: _Constants, powers, L: int) -> np.ndarray:
    """``φ = steady (y_(N−1) − x_e) − X (s_N − steady x_e)`` (S, F, 2) of :func:`_edge_terms`, from the forward
    pass's state before and after the extension's last sample less the steady state of x_e: sums of
    ``A^j B (ext − x_e)`` back from there (with the first sample's constant before it in closed form)."""
    N = bank.length
    J, W = min(N, L), bank.end.shape[1]
    AB = powers(k.B)[:, J - 1::-1]                               # A^j B at u = N − 1 − j, from u = N − J on
    after, before = _stacked(bank.end[:, W - J:], AB), _stacked(bank.end[:, W - J:W - 1], AB[:, 1:])
    if N <= L:
        held = powers(k.steady)
        after += bank.start[:, None, None] * held[:, N]
        before += bank.start[:, None, None] * held[:, N - 1]
    return before[:, :, :1] * k.steady - _times(after, k.X)


def _cross(bank: _Bank, k: _Constants, a: np.ndarray, U: np.ndarray, phi: np.ndarray, L: int) -> np.ndarray:
    """``Σ_u v_u g_u`` over the series (S, F) (:func:`_edge_terms`): the kernels ``(C A^(N−1−u))ᵀ`` over the
    series' end, filtered as v is (forward, then backward entered with the state ``Z_d s`` the forward pass's free
    response leaves from the end on), against y."""
    N, p = bank.length, bank.pad
    W = min(N, p + 2 * L + 4)
    n = np.arange(p, min(N - 1 - p, L) + 1)
    G = np.zeros((len(a), W, 2))
    G[:, W - 1 - n] = U[:, n + 1, None] * k.A[:, None, 0] - a[:, 2, None, None] * U[:, n, None] * np.array([1.0, 0])
    difference = np.array([1.0, -1.0])
    for f in range(len(a)):
        w, state = scipy.signal.lfilter(difference, a[f], G[f], axis=0, zi=np.zeros((2, 2)))
        G[f] = scipy.signal.lfilter(difference, a[f], w[::-1], axis=0, zi=k.Zd[f] @ state)[0][::-1]
    return -k.c * (_stacked(bank.tail[:, bank.tail.shape[1] - W:], G) * phi).sum(axis=2)


def _bank_residual_squares(bank: _Bank, b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Σ_t (x − z)² (F, S) of filtfilt by each filter ``b``, ``a`` (F, 3) on each series of the bank: the Parseval
    sum (:func:`_parseval`) less the edge terms (:func:`_edge_terms`), those of filters of similar memory together.
    Equal to ``scipy.signal.filtfilt``'s to rounding, at a cost of one matrix product for all filters and a few
    short ones, whatever the series' length."""
    slowest = float(_decay_rate(a).min())
    if slowest < bank.rate:
        bank = _Bank.of(bank.series, slowest)
    squares = _parseval(bank, a)
    spans = np.minimum(_span(_decay_rate(a)), bank.length + 2)
    order = np.argsort(spans, kind="stable")
    while len(order):
        group = order[spans[order] <= 2 * spans[order[0]] + 32]
        squares[group] -= _edge_terms(bank, _Constants.of(b[group], a[group]), a[group], int(spans[group].max())).T
        order = order[len(group):]
    return squares


def _rms_residuals(bank: _Bank, rate: float, cutoffs: np.ndarray) -> np.ndarray:
    """RMS residuals (F, S) between the bank's series and their zero-lag low-passes at the cut-offs (F,) (Hz), as
    :func:`lowpass` would give them; cut-offs whose design frequency is the same (those clipped below Nyquist)
    are filtered once."""
    designs, which = np.unique(_design(cutoffs, rate), return_inverse=True)
    squares = _bank_residual_squares(bank, *_butterworth_coefficients(designs, rate))
    return np.sqrt(np.maximum(squares, 0.0) / bank.series.shape[1])[which.ravel()]


def residual_cutoff(x: np.ndarray, rate: float, *, fmin: float = 0.5, fmax: float | None = None,
                    step: float = 0.25) -> np.ndarray:
    """Cut-off of each series (columns of ``x``, shape (T, S)) by Winter's residual analysis.

    The RMS residual ``R(fc)`` between the signal and its filtered version falls with ``fc`` and becomes a
    straight line where only noise is removed; the line is fitted on the upper half of the frequency range and
    the chosen cut-off is the lowest ``fc`` where ``R(fc)`` drops to the line's intercept (the noise RMS).

    The series' spectra and edges are prepared once for all candidates (:class:`_Bank`), each candidate's residuals
    then cost little whatever the length (:func:`_bank_residual_squares`); below the upper half the candidates are
    computed a stack at a time from the lowest up, until every series has dropped to its intercept: the choice
    reads no others.
    """
    x = np.asarray(x, dtype=float).reshape(x.shape[0], -1)
    return _residual_cutoffs(np.ascontiguousarray(x.T), rate, fmin, fmax, step)


def _residual_cutoffs(series: np.ndarray, rate: float, fmin: float, fmax: float | None, step: float) -> np.ndarray:
    """:func:`residual_cutoff` of series (S, T)."""
    fmax = 0.4 * rate if fmax is None else fmax
    grid = np.arange(fmin, fmax + 1e-9, step)
    tail = grid >= 0.5 * fmax
    slowest = float(_decay_rate(_butterworth_coefficients(np.unique(_design(grid, rate)), rate)[1]).min())
    bank = _Bank.of(series, slowest)
    residual = np.full((grid.size, len(series)), np.nan)                                         # (F, S)
    residual[tail] = _rms_residuals(bank, rate, grid[tail])
    A = np.column_stack([np.ones(tail.sum()), grid[tail]])
    intercept = np.linalg.lstsq(A, residual[tail], rcond=None)[0][0]                                # (S,)
    searching = np.ones(len(series), dtype=bool)
    low, first_row, stack = np.count_nonzero(~tail), 0, _STACK   # the grid below the tail, from its lowest up
    while first_row < low and searching.any():
        rows = np.arange(first_row, min(first_row + stack, low))
        residual[np.ix_(rows, searching)] = _rms_residuals(bank, rate, grid[rows])[:, searching]
        searching &= ~(residual[rows] <= intercept[None]).any(axis=0)
        first_row, stack = rows[-1] + 1, max(_STACK // 2, 1)    # the rest mostly cross soon after
    below = residual <= intercept[None]
    first = np.where(below.any(axis=0), np.argmax(below, axis=0), grid.size - 1)
    cutoff = grid[first].copy()
    # linear interpolation between the grid points around the crossing
    i = np.clip(first, 1, grid.size - 1)
    s = np.arange(len(series))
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
    velocity, acceleration = np.empty_like(x), np.empty_like(x)
    velocity[:1] = velocity[-1:] = acceleration[:1] = acceleration[-1:] = np.nan
    frames = max(1, _CHUNK * max(1, len(x)) // max(1, x.size))   # a few frames at a time: small temporaries
    for first in range(1, len(x) - 1, frames):
        t = slice(first, min(first + frames, len(x) - 1))
        before, here, after = x[t.start - 1:t.stop - 1], x[t], x[t.start + 1:t.stop + 1]
        np.multiply(np.subtract(after, before, out=velocity[t]), rate / 2.0, out=velocity[t])
        np.subtract(after, 2.0 * here, out=acceleration[t])
        np.multiply(np.add(acceleration[t], before, out=acceleration[t]), rate ** 2, out=acceleration[t])
    return velocity, acceleration


@dataclass(frozen=True)
class Differentiated:
    """Filtered positions and their central-difference derivatives (shape of the input), and the cut-offs."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    cutoff: np.ndarray


def _segments(series: np.ndarray, rate: float, max_gap: float) -> tuple[dict, dict]:
    """The segments ``(first, end) → series`` that gaps longer than ``max_gap`` seconds leave in the series (T, S)
    (segments shorter than 16 samples dropped), in the order the series first reach them, and the fill of the
    shorter gaps inside them, ``(series, first) → [(samples, values)]``, by a cubic spline through the segment's
    finite samples.

    Each gap's spline is fitted to the :data:`_SPLINE_REACH` finite samples either side of it (or to the segment's
    end, where nearer): a cubic spline's dependence on a knot falls by 2 − √3 per knot between, so the rest of the
    segment would change the gap's values by less than their rounding.  Series with the same missing samples (a
    marker's coordinates) share their splines."""
    T = series.shape[0]
    finite = np.isfinite(series)
    complete = finite.all(axis=0)
    incomplete = np.flatnonzero(~complete)
    groups: dict[bytes, list[int]] = {}
    for s, mask in zip(incomplete, np.packbits(finite[:, incomplete], axis=0).T):
        groups.setdefault(mask.tobytes(), []).append(int(s))
    pieces, group_of, pending = {}, {}, {}
    for cols in groups.values():
        found = _pieces(finite[:, cols[0]], rate, max_gap)
        for _, gaps in found:                      # each gap's spline, to be solved with those of its size
            for k, (_, knots, interval) in enumerate(gaps):
                pending.setdefault((len(knots), len(cols)), []).append((gaps, k, knots, interval, cols))
        for s in cols:
            pieces[s], group_of[s] = found, cols
    for items in pending.values():                 # the splines of equal size (knots, series) at once
        owners, places, knots, intervals, columns = zip(*items)
        values = np.stack([series[k][:, c] for k, c in zip(knots, columns)])
        for gaps, k, fill in zip(owners, places, _spline_fills(np.array(knots), values, np.array(intervals))):
            gaps[k] = (gaps[k][0], fill)           # the gap's samples and, in its knots' place, their values
    segments: dict[tuple[int, int], list[int]] = {}
    fills: dict[tuple[int, int], list] = {}
    for s in range(series.shape[1]):   # in order, so that each segment lists its series in order
        if complete[s]:
            if T >= 16:
                segments.setdefault((0, T), []).append(s)
            continue
        column = group_of[s].index(s)
        for (a, b), gaps in pieces[s]:
            segments.setdefault((a, b), []).append(s)
            if gaps:
                fills[s, a] = [(missing, values[:, column]) for missing, values in gaps]
    return segments, fills


def _pieces(finite: np.ndarray, rate: float, max_gap: float) -> list:
    """Segments ``((first, end), [(missing samples, knots, the knot before the gap)])`` of series whose finite
    samples are ``finite`` (T,) (:func:`_segments`, which puts each gap's spline values in its knots' place)."""
    max_gap_samples = int(np.floor(max_gap * rate + 1e-9))
    idx = np.flatnonzero(finite)
    if len(idx) < 16:
        return []
    jumps = np.diff(idx) - 1
    breaks = np.flatnonzero(jumps > max_gap_samples)
    out = []
    for lo, hi in zip(np.r_[0, breaks + 1], np.r_[breaks + 1, len(idx)]):   # the knots of a segment
        a, b = int(idx[lo]), int(idx[hi - 1]) + 1
        if b - a < 16:
            continue
        gaps = []
        for j in lo + np.flatnonzero(jumps[lo:hi - 1]):                   # a gap after knot j
            first = max(lo, j - _SPLINE_REACH + 1)
            gaps.append((np.arange(idx[j] + 1, idx[j + 1]), idx[first:min(hi, j + _SPLINE_REACH + 1)], j - first))
        out.append(((a, b), gaps))
    return out


def _spline_fills(knots: np.ndarray, values: np.ndarray, interval: np.ndarray) -> list[np.ndarray]:
    """Each gap's samples (knots[g, i] + 1 … knots[g, i + 1] − 1 with i = ``interval[g]``) on the not-a-knot cubic
    spline through its ``knots`` (G, n, integer samples) and ``values`` (G, n, S): ``scipy.interpolate.
    CubicSpline``'s to rounding, with the tridiagonal system for the knots' slopes solved for all G gaps at once
    (:func:`_tridiagonal`) instead of one spline object per gap (a long trial has thousands of gaps)."""
    G, n = knots.shape
    x, y = knots.astype(float), values
    dx = np.diff(x, axis=1)                                                          # (G, n - 1)
    slope = np.diff(y, axis=1) / dx[..., None]                                       # (G, n - 1, S)
    if n == 2:
        s = np.repeat(slope, 2, axis=1)
    else:
        lower, diagonal, upper = np.zeros((G, n)), np.zeros((G, n)), np.zeros((G, n))
        rhs = np.zeros(y.shape)
        lower[:, 1:-1], diagonal[:, 1:-1], upper[:, 1:-1] = dx[:, 1:], 2 * (dx[:, :-1] + dx[:, 1:]), dx[:, :-1]
        rhs[:, 1:-1] = 3 * (dx[:, 1:, None] * slope[:, :-1] + dx[:, :-1, None] * slope[:, 1:])
        if n == 3:                                 # a parabola, as CubicSpline's not-a-knot with three points
            diagonal[:, 0], upper[:, 0], rhs[:, 0] = 1.0, 1.0, 2 * slope[:, 0]
            lower[:, -1], diagonal[:, -1], rhs[:, -1] = 1.0, 1.0, 2 * slope[:, -1]
        else:
            d0, d1 = x[:, 2] - x[:, 0], x[:, -1] - x[:, -3]
            diagonal[:, 0], upper[:, 0] = dx[:, 1], d0
            rhs[:, 0] = (((dx[:, 0] + 2 * d0) * dx[:, 1])[:, None] * slope[:, 0]
                         + (dx[:, 0] ** 2)[:, None] * slope[:, 1]) / d0[:, None]
            lower[:, -1], diagonal[:, -1] = d1, dx[:, -2]
            rhs[:, -1] = ((dx[:, -1] ** 2)[:, None] * slope[:, -2]
                          + ((2 * d1 + dx[:, -1]) * dx[:, -2])[:, None] * slope[:, -1]) / d1[:, None]
        s = _tridiagonal(lower, diagonal, upper, rhs)
    rows, i = np.arange(G), interval
    h, m = dx[rows, i][:, None], slope[rows, i]
    t = (s[rows, i] + s[rows, i + 1] - 2 * m) / h ** 2
    c1 = (m - s[rows, i]) / h - t * h
    fills = []
    for g in range(G):                             # the Hermite cubic of the gap's interval at its samples
        u = (np.arange(knots[g, i[g]] + 1, knots[g, i[g] + 1]) - x[g, i[g]])[:, None]
        fills.append(((t[g] * u + c1[g]) * u + s[g, i[g]]) * u + y[g, i[g]])
    return fills


def _tridiagonal(lower: np.ndarray, diagonal: np.ndarray, upper: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solutions (G, n, S) of G tridiagonal systems (``lower[:, k]`` multiplies unknown k − 1 in row k, ``upper``
    unknown k + 1) by elimination without pivoting, vectorised over the systems."""
    n = diagonal.shape[1]
    c, d = np.empty(diagonal.shape), np.empty(rhs.shape)
    c[:, 0], d[:, 0] = upper[:, 0] / diagonal[:, 0], rhs[:, 0] / diagonal[:, 0, None]
    for k in range(1, n):
        pivot = diagonal[:, k] - lower[:, k] * c[:, k - 1]
        c[:, k] = upper[:, k] / pivot
        d[:, k] = (rhs[:, k] - lower[:, k, None] * d[:, k - 1]) / pivot[:, None]
    for k in range(n - 2, -1, -1):
        d[:, k] -= c[:, k, None] * d[:, k + 1]
    return d


def butterworth_smooth(x, rate: float, *, cutoff: float | str = "residual", max_gap: float = 0.2,
                       points=None) -> Differentiated:
    """Butterworth-filter and differentiate ``x`` (T, ...), with the cut-off of each series by residual analysis.

    Gaps up to ``max_gap`` seconds are filled by a cubic spline before filtering; longer gaps split the series
    (segments shorter than 16 samples are left NaN).  Each segment's series are filtered together, each at its
    own cut-off (:func:`_zero_lag_rows`; equal to :func:`lowpass` series by series to rounding).  With markers
    ``x`` (T, N, 3), ``points`` filters only those markers and passes the others through (positions as given,
    derivatives and cut-offs NaN), the result in the trial's shape without copies.
    """
    if isinstance(cutoff, str) and cutoff != "residual":
        raise ValueError(f"Expected `cutoff` a frequency in Hz or 'residual', got {cutoff!r}")
    x = np.asarray(x, dtype=float)
    shape = x.shape
    series = x.reshape(shape[0], -1)
    markers = None if points is None else checked_points(points, x)
    # the chosen markers' coordinates as series: their columns of ``series``
    chosen = None if markers is None else (3 * markers[:, None] + np.arange(3)).ravel()
    position = np.full_like(series, np.nan)
    cutoffs = np.full(series.shape[1], np.nan if isinstance(cutoff, str) else float(cutoff))
    column = np.arange(series.shape[1]) if chosen is None else chosen
    segments, fills = _segments(series if chosen is None else series[:, chosen], rate, max_gap)
    # a series split by long gaps has one cut-off, its segment reached last's: the residual analysis runs on that
    # segment alone (a long trial with many occlusions has thousands of segments, each a separate analysis)
    last = {s: key for key, cols in segments.items() for s in cols}
    blocks = {}
    for (a, b), cols in segments.items():            # each segment's series, time along rows, gaps filled
        block = blocks[a, b] = series[a:b].T[column[cols]]
        for row, s in enumerate(cols):
            for missing, values in fills.get((s, a), ()):
                block[row, missing - a] = values
        analysed = [row for row, s in enumerate(cols) if last[s] == (a, b)]
        if isinstance(cutoff, str) and analysed:
            cutoffs[column[np.asarray(cols)[analysed]]] = _residual_cutoffs(block[analysed], rate, 0.5, None, 0.25)
    for (a, b), cols in segments.items():
        coefficients = _butterworth_coefficients(_design(cutoffs[column[cols]], rate), rate)
        for rows, z in _zero_lag_rows(blocks.pop((a, b)), *coefficients):
            position[a:b, column[np.asarray(cols)[rows]]] = z.T
    velocity, acceleration = central_differences(position, rate)
    if chosen is not None:
        others = (3 * passed_through(markers, shape[1])[:, None] + np.arange(3)).ravel()
        position[:, others] = series[:, others]
        velocity[:, others] = acceleration[:, others] = cutoffs[others] = np.nan
    return Differentiated(position.reshape(shape), velocity.reshape(shape), acceleration.reshape(shape),
                          cutoffs.reshape(shape[1:]) if len(shape) > 1 else cutoffs)
