"""The vectorised Butterworth smoother (issue 30) against the implementation it replaced, kept here as the reference:
Winter's residual analysis with one ``scipy.signal.filtfilt`` per candidate cut-off and per cut-off group.  The
chosen cut-offs and the outputs agree to 1e-9 (relative); timings live in ``bench/bench_smoothing.py``."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.interpolate
import scipy.signal

from mobilebody.preprocess import butterworth_smooth, central_differences, residual_cutoff
from mobilebody.preprocess.butterworth import (
    _CORRECTION,
    _Bank,
    _bank_residual_squares,
    _butterworth_coefficients,
    _design,
    _spline_fills,
    _zero_lag_each,
)
from mobilebody.validation import gait_like_signals

# --- the reference: the implementation before issue 30, verbatim but for names ---


def reference_lowpass(x, rate, cutoff):
    design = min(cutoff * _CORRECTION, 0.499 * rate)
    b, a = scipy.signal.butter(2, design, btype="low", fs=rate)
    return scipy.signal.filtfilt(b, a, x, axis=0, padtype="odd", padlen=min(3 * max(len(a), len(b)), x.shape[0] - 1))


def reference_residual_cutoff(x, rate, *, fmin=0.5, fmax=None, step=0.25):
    x = np.asarray(x, dtype=float).reshape(x.shape[0], -1)
    fmax = 0.4 * rate if fmax is None else fmax
    grid = np.arange(fmin, fmax + 1e-9, step)
    residual = np.array([np.sqrt(np.mean((x - reference_lowpass(x, rate, fc)) ** 2, axis=0)) for fc in grid])
    tail = grid >= 0.5 * fmax
    A = np.column_stack([np.ones(tail.sum()), grid[tail]])
    intercept = np.linalg.lstsq(A, residual[tail], rcond=None)[0][0]
    below = residual <= intercept[None]
    first = np.where(below.any(axis=0), np.argmax(below, axis=0), grid.size - 1)
    cutoff = grid[first].copy()
    i = np.clip(first, 1, grid.size - 1)
    s = np.arange(x.shape[1])
    r0, r1 = residual[i - 1, s], residual[i, s]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(r0 != r1, (r0 - intercept) / (r0 - r1), 1.0)
    return np.where(first > 0, grid[i - 1] + np.clip(frac, 0, 1) * step, cutoff)


def reference_butterworth_smooth(x, rate, *, cutoff="residual", max_gap=0.2):
    x = np.asarray(x, dtype=float)
    shape = x.shape
    T = shape[0]
    series = x.reshape(T, -1)
    t = np.arange(T)
    position = np.full_like(series, np.nan)
    cutoffs = np.full(series.shape[1], np.nan)
    max_gap_samples = int(np.floor(max_gap * rate + 1e-9))
    segments = {}
    filled = series.copy()
    for s in range(series.shape[1]):
        ok = np.isfinite(series[:, s])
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
    if isinstance(cutoff, str):
        for (a, b), cols in segments.items():
            cutoffs[cols] = reference_residual_cutoff(filled[a:b, cols], rate)
    else:
        cutoffs[:] = float(cutoff)
    for (a, b), cols in segments.items():
        for fc in np.unique(cutoffs[cols]):
            group = [c for c in cols if cutoffs[c] == fc]
            position[a:b, group] = reference_lowpass(filled[a:b, group], rate, fc)
    velocity, acceleration = central_differences(position, rate)
    return position.reshape(shape), velocity.reshape(shape), acceleration.reshape(shape), \
        cutoffs.reshape(shape[1:]) if len(shape) > 1 else cutoffs


# --- the data ---


def smoothing_test_data(noise, gaps):
    """The smoothing tests' data (tests/test_smoothing.py): 30 gait-like series, 1000 frames at 100 Hz."""
    p, _, _ = gait_like_signals(30, 1000, 100.0, 5)
    x = p + np.random.default_rng(6).normal(scale=noise, size=p.shape)
    if gaps:
        x[300:315, ::3] = np.nan
        x[600:604, 1::3] = np.nan
    return x


def gait_trial(n_markers=60, T=3000, rate=100.0, seed=0):
    """60 markers × 3000 frames of gait-like trajectories, 0.7 mm noise, a few NaN gaps: short ones (bridged),
    a long one that splits a marker into two segments (each with a cut-off of its own), leading and trailing
    ones, and a segment too short to filter."""
    p, _, _ = gait_like_signals(n_markers * 3, T, rate, seed)
    x = (p + np.random.default_rng(seed + 1).normal(scale=7e-4, size=p.shape)).reshape(T, n_markers, 3)
    for m, (start, length) in zip(range(0, n_markers, 6), [(120, 5), (700, 18), (1500, 3), (2200, 11)] * 3):
        x[start:start + length, m] = np.nan
    x[1000:1060, 7] = np.nan                      # 0.6 s: splits marker 7
    x[:25, 13] = np.nan                           # leading
    x[2950:, 19, 2] = np.nan                      # trailing, one coordinate
    x[30:60, 25] = np.nan                         # leaves a 10-sample segment at the start: not filtered
    x[:20, 25] = np.nan
    return x, rate


def assert_same_outputs(ours, reference):
    position, velocity, acceleration, cutoff = reference
    np.testing.assert_allclose(ours.cutoff, cutoff, rtol=1e-9, atol=0)
    for mine, theirs in ((ours.position, position), (ours.velocity, velocity), (ours.acceleration, acceleration)):
        assert np.array_equal(np.isnan(mine), np.isnan(theirs))
        scale = np.nanmax(np.abs(theirs))
        np.testing.assert_allclose(mine, theirs, rtol=1e-9, atol=1e-9 * scale)


# --- the building blocks ---


@pytest.mark.parametrize("rate", [50.0, 100.0, 120.0, 200.0, 1000.0])
def test_coefficients_are_butters_to_the_last_bit(rate):
    designs = np.concatenate([_design(np.arange(0.5, 0.4 * rate + 1e-9, 0.25), rate),
                              np.random.default_rng(0).uniform(0.01, 0.499 * rate, 200)])
    b, a = _butterworth_coefficients(designs, rate)
    for i, design in enumerate(designs):
        b_ref, a_ref = scipy.signal.butter(2, design, btype="low", fs=rate)
        np.testing.assert_array_equal(b[i], b_ref)
        np.testing.assert_array_equal(a[i], a_ref)


@pytest.mark.parametrize("T", [2, 5, 10, 15, 16, 17, 31, 32, 33, 100, 777, 3000])
def test_blocked_filtfilt_equals_scipys(T):
    """Outputs and residual sums of squares of the blocked recursion, for trials shorter than a block, with and
    without a remainder, and at cut-offs from 0.5 Hz to the clipped one below Nyquist."""
    rng = np.random.default_rng(T)
    x = np.cumsum(rng.normal(scale=0.01, size=(4, T)), axis=1) + rng.uniform(-2, 2, size=(4, 1))
    cutoffs = np.array([0.5, 3.0, 6.5, 12.0, 20.0, 31.0, 40.0])
    b, a = _butterworth_coefficients(_design(cutoffs, 100.0), 100.0)
    expected = np.array([[scipy.signal.filtfilt(b[f], a[f], x[s], padlen=min(9, T - 1)) for s in range(4)]
                         for f in range(len(cutoffs))])                                            # (F, S, T)
    each = _zero_lag_each(np.repeat(x, len(cutoffs), axis=0), np.tile(b, (4, 1)), np.tile(a, (4, 1)))
    np.testing.assert_allclose(each.reshape(4, len(cutoffs), T).transpose(1, 0, 2), expected, rtol=0,
                               atol=1e-12 * np.abs(x).max())
    squares = _bank_residual_squares(_Bank.of(x), b, a)
    reference = ((x[None] - expected) ** 2).sum(axis=-1)
    # near Nyquist (the clipped design) filtfilt's own rounding reaches 1e-7 of the tiny residual there
    np.testing.assert_allclose(squares[:-2], reference[:-2], rtol=1e-9)
    np.testing.assert_allclose(squares[-2:], reference[-2:], rtol=1e-5, atol=1e-12 * (x ** 2).sum())


# --- the residual analysis and the smoother ---


@pytest.mark.parametrize("noise", [0.5e-3, 1e-3])
def test_residual_cutoff_equals_the_reference(noise):
    x = smoothing_test_data(noise, gaps=False)
    np.testing.assert_allclose(residual_cutoff(x, 100.0), reference_residual_cutoff(x, 100.0), rtol=1e-9)
    # another grid, and a series with no noise line at all (white noise: no drop to the intercept below the tail)
    white = np.random.default_rng(1).normal(size=(400, 2))
    both = np.column_stack([x[:400, :3], white])
    np.testing.assert_allclose(residual_cutoff(both, 120.0, fmin=1.0, step=0.5),
                               reference_residual_cutoff(both, 120.0, fmin=1.0, step=0.5), rtol=1e-9)


@pytest.mark.parametrize("noise", [0.5e-3, 1e-3])
@pytest.mark.parametrize("gaps", [False, True])
def test_butterworth_smooth_equals_the_reference_on_the_test_data(noise, gaps):
    x = smoothing_test_data(noise, gaps)
    assert_same_outputs(butterworth_smooth(x, 100.0), reference_butterworth_smooth(x, 100.0))


def test_butterworth_smooth_equals_the_reference_on_a_gappy_gait_trial():
    x, rate = gait_trial()
    ours = butterworth_smooth(x, rate)
    assert_same_outputs(ours, reference_butterworth_smooth(x, rate))
    assert np.isnan(ours.position[:60, 25]).all() and np.isfinite(ours.position[60:, 25]).all()
    assert np.isnan(ours.position[1000:1060, 7]).all() and np.isfinite(ours.position[1060:, 7]).all()
    fixed = butterworth_smooth(x[:500], rate, cutoff=6.0)
    assert_same_outputs(fixed, reference_butterworth_smooth(x[:500], rate, cutoff=6.0))


def test_a_series_split_many_times_equals_the_reference():
    """Occlusions longer than max_gap split a marker into many segments; the cut-off is its last segment's."""
    x, rate = gait_trial()
    x = x[:1500].copy()
    for start in range(100, 1400, 150):                      # 0.3 s gaps: nine splits of series 3 and 4
        x[start:start + 30, 3:5] = np.nan
    x[700:760, 9] = np.nan
    ours = butterworth_smooth(x, rate)
    assert_same_outputs(ours, reference_butterworth_smooth(x, rate))
    assert np.isnan(ours.position[100:130, 3]).all() and np.isfinite(ours.position[130:250, 3]).all()


@pytest.mark.parametrize("n", [2, 3, 4, 7, 80])
def test_batched_gap_splines_equal_scipys_cubic_spline(n):
    """The gap fills' splines, solved for many gaps at once, against one scipy CubicSpline (not-a-knot) per gap."""
    rng = np.random.default_rng(n)
    G, S = 25, 3
    knots = np.sort(np.stack([rng.choice(np.arange(0, 4 * n + 40), n, replace=False) for _ in range(G)]), axis=1)
    interval = rng.integers(0, n - 1, G)
    knots[np.arange(G)[:, None], np.arange(n)[None]] += 3 * (np.arange(n)[None] > interval[:, None])  # a gap there
    values = np.cumsum(rng.normal(size=(G, n, S)), axis=1)
    for g, fill in enumerate(_spline_fills(knots, values, interval)):
        missing = np.arange(knots[g, interval[g]] + 1, knots[g, interval[g] + 1])
        expected = scipy.interpolate.CubicSpline(knots[g], values[g])(missing)
        assert fill.shape == expected.shape == (len(missing), S) and len(missing) >= 3
        np.testing.assert_allclose(fill, expected, rtol=0, atol=1e-10 * np.abs(values[g]).max())


def test_unknown_cutoff_method_is_refused():
    with pytest.raises(ValueError, match="residual"):
        butterworth_smooth(np.zeros((50, 2)), 100.0, cutoff="winter")


def test_points_filter_those_markers_as_alone_and_pass_the_others_through():
    """``points``: the chosen markers equal filtering them alone bit for bit (gaps filled, cut-offs), the others
    keep their positions with NaN derivatives and cut-offs; bad points are refused."""
    rng = np.random.default_rng(31)
    rate, T = 100.0, 500
    t = np.arange(T) / rate
    x = (np.sin(2 * np.pi * rng.uniform(0.5, 2.0, (1, 5, 3)) * t[:, None, None] + rng.uniform(0, 6, (1, 5, 3)))
         + rng.normal(scale=1e-3, size=(T, 5, 3)))
    x[100:110, 2] = np.nan                                  # a filled gap in a chosen marker
    x[300:340, 0] = np.nan                                  # a gap in a passed-through one
    chosen = [4, 2]
    alone = butterworth_smooth(x[:, chosen], rate)
    some = butterworth_smooth(x, rate, points=chosen)
    for name in ("position", "velocity", "acceleration", "cutoff"):
        np.testing.assert_array_equal(getattr(some, name)[:, chosen] if name != "cutoff" else some.cutoff[chosen],
                                      getattr(alone, name), err_msg=name)
    others = [0, 1, 3]
    np.testing.assert_array_equal(some.position[:, others], x[:, others])
    assert np.isnan(some.velocity[:, others]).all() and np.isnan(some.cutoff[others]).all()
    for bad in ([2, 2], [-1], []):
        with pytest.raises(ValueError, match="points"):
            butterworth_smooth(x, rate, points=bad)
