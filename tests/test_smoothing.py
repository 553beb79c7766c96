"""The production smoother: equal to the exact reference, gaps, self-tuning, accuracy against Butterworth."""

from __future__ import annotations

import numpy as np
import pytest

from mobilebody.preprocess import (
    DEFAULT_MEASUREMENT_NOISE,
    butterworth_smooth,
    central_differences,
    lowpass,
    residual_cutoff,
    smooth,
)
from mobilebody.preprocess.kalman import rts_smooth
from mobilebody.preprocess.smoothing import _diffuse_prior
from mobilebody.validation import gait_like_signals


def gait_like(n_series: int, T: int, rate: float, seed: int):
    """Smooth gait-like trajectories with known derivatives (the generator the validation study uses)."""
    return gait_like_signals(n_series, T, rate, seed)


def _segments(valid: np.ndarray, max_gap: int):
    idx = np.flatnonzero(valid)
    cuts = np.flatnonzero(np.diff(idx) - 1 > max_gap)
    return [(int(piece[0]), int(piece[-1]) + 1) for piece in np.split(idx, cuts + 1)]


@pytest.mark.parametrize("order", [3, 4])
def test_equals_exact_time_varying_smoother(order):
    """The windowed steady-state shortcut gives the exact RTS smoother (per segment, same prior)."""
    rate, T = 100.0, 700
    p, _, _ = gait_like(12, T, rate, seed=1)
    rng = np.random.default_rng(2)
    x = (p + rng.normal(scale=7e-4, size=p.shape)).reshape(T, 4, 3)
    x[100:115, 1] = np.nan          # bridged
    x[300:302, 2] = np.nan          # bridged
    x[:20, 3] = np.nan              # leading
    x[640:, 3] = np.nan             # trailing
    x[200:260, 0] = np.nan          # 0.6 s: not bridged, splits the trajectory
    x[400:405, 2] = np.nan          # two gaps in one transient
    x[410:413, 2] = np.nan
    x[690:695, 1] = np.nan          # a gap whose transient reaches the end of the trial
    x[5:8, 0] = np.nan              # a gap inside the start transient
    tuned = smooth(x, rate, order=order)
    # the model's own covariances: the tuned noise levels given (the default states them calibrated instead)
    result = smooth(x, rate, order=order, process_noise=tuned.process_noise, measurement_noise=tuned.measurement_noise)
    np.testing.assert_allclose(result.acceleration, tuned.acceleration, rtol=1e-7, atol=1e-9)
    dt = 1 / rate
    fields = [result.position, result.velocity, result.acceleration] + ([result.jerk] if order == 4 else [])
    stds = [result.position_std, result.velocity_std, result.acceleration_std] + \
           ([result.jerk_std] if order == 4 else [])
    tolerance = 1e-9 if order == 3 else 1e-7
    for g in range(4):
        r = result.measurement_noise[g] ** 2
        for c in range(3):
            z = x[:, g, c]
            for a, b in _segments(np.isfinite(z), 20):
                reference = rts_smooth(z[None, a:b], dt, result.process_noise[g], r, order=order,
                                       x0=np.eye(1, order)[0][None] * z[a], P0=_diffuse_prior(np.array([r]), order, dt))
                for j, (values, sd) in enumerate(zip(fields, stds)):
                    expected = reference.state[0, :, j]
                    np.testing.assert_allclose(values[a:b, g, c], expected, rtol=tolerance,
                                               atol=tolerance * np.abs(expected).max())
                    # the first samples' smoother gains involve the wide prior (condition ~1e10): 1e-5 there
                    # (1e-4 for the jerk model)
                    np.testing.assert_allclose(sd[a:a + 3, g, c], reference.std[0, :3, j],
                                               rtol=1e-5 if order == 3 else 1e-4)
                    np.testing.assert_allclose(sd[a + 3:b, g, c], reference.std[0, 3:, j], rtol=tolerance,
                                               atol=tolerance * reference.std[0, 3:, j].max())


@pytest.mark.parametrize("rate, cutoff", [(100.0, 0.5), (100.0, 6.0), (100.0, 40.0), (1000.0, 4.0), (1000.0, 300.0)])
def test_steady_stretches_equal_the_exact_smoother_at_any_bandwidth(rate, cutoff):
    """The steady stretches run as modal recursions (eigenvectors of the steady filter and smoother): equal to
    the exact time-varying RTS smoother from very low to very high cut-offs, with gaps of every kind (long
    enough that even the lowest cut-off's transients settle)."""
    T, order = 5000, 3
    dt = 1 / rate
    p, _, _ = gait_like(9, T, rate, seed=7)
    rng = np.random.default_rng(8)
    sigma = 6e-4
    x = (p + rng.normal(scale=sigma, size=p.shape)).reshape(T, 3, 3)
    x[200:209, 0] = np.nan
    x[700:701, 1] = np.nan
    x[:11, 2] = np.nan
    x[4990:, 1] = np.nan
    lam = (2 * np.pi * cutoff) ** (2 * order) * dt ** 2
    result = smooth(x, rate, process_noise=lam * sigma ** 2, measurement_noise=sigma, max_gap=0.2)
    for g in range(3):
        for c in range(3):
            z = x[:, g, c]
            for a, b in _segments(np.isfinite(z), int(0.2 * rate)):
                reference = rts_smooth(z[None, a:b], dt, lam * sigma ** 2, sigma ** 2, order=order,
                                       x0=np.eye(1, order)[0][None] * z[a],
                                       P0=_diffuse_prior(np.array([sigma ** 2]), order, dt))
                for j, values in enumerate([result.position, result.velocity, result.acceleration]):
                    expected = reference.state[0, :, j]
                    np.testing.assert_allclose(values[a:b, g, c], expected, rtol=1e-9,
                                               atol=1e-9 * np.abs(expected).max())


def test_gaps_bridged_reported_and_never_extrapolated():
    rate, T = 100.0, 500
    p, _, _ = gait_like(3, T, rate, seed=3)
    x = p + np.random.default_rng(4).normal(scale=5e-4, size=p.shape)
    x = x.reshape(T, 1, 3)
    x[:10] = np.nan
    x[150:170] = np.nan        # 0.20 s: bridged (the default limit)
    x[300:321] = np.nan        # 0.21 s: left open
    x[480:] = np.nan
    result = smooth(x, rate)
    pos, sd = result.position[:, 0, 0], result.position_std[:, 0, 0]
    assert np.isnan(pos[:10]).all() and np.isnan(pos[480:]).all() and np.isnan(pos[300:321]).all()
    assert np.isfinite(pos[10:300]).all() and np.isfinite(pos[321:480]).all()
    assert np.abs(pos[150:170] - p[150:170, 0]).max() < 3 * sd[150:170].max()
    assert sd[160] > 4 * sd[100]
    assert [(g.first, g.length) for g in result.bridged_gaps] == [(150, 20)]
    assert [(g.first, g.length) for g in result.unbridged_gaps] == [(0, 10), (300, 21), (480, 20)]
    longer = smooth(x, rate, max_gap=0.25)
    assert [(g.first, g.length) for g in longer.bridged_gaps] == [(150, 20), (300, 21)]


def _rms(values, truth, trim=20):
    return float(np.sqrt(np.nanmean((values[trim:-trim] - truth[trim:-trim]) ** 2)))


@pytest.mark.parametrize("noise", [0.5e-3, 1e-3])
@pytest.mark.parametrize("gaps", [False, True])
def test_acceleration_no_worse_than_residual_butterworth(noise, gaps):
    rate, T = 100.0, 1000
    p, v, a = gait_like(30, T, rate, seed=5)
    x = p + np.random.default_rng(6).normal(scale=noise, size=p.shape)
    if gaps:
        x[300:315, ::3] = np.nan
        x[600:604, 1::3] = np.nan
    estimated = smooth(x.reshape(T, 10, 3), rate)                                 # σ estimated (default)
    fixed = smooth(x.reshape(T, 10, 3), rate, measurement_noise=DEFAULT_MEASUREMENT_NOISE)
    butter = butterworth_smooth(x, rate)
    signal, speed = np.sqrt(np.mean(a ** 2)), np.sqrt(np.mean(v ** 2))
    b_acc = _rms(butter.acceleration, a) / signal
    b_vel = _rms(butter.velocity, v) / speed
    for kalman in (estimated, fixed):
        assert _rms(kalman.acceleration.reshape(T, -1), a) / signal <= b_acc
        assert _rms(kalman.velocity.reshape(T, -1), v) / speed <= b_vel
    # measured here (acceleration RMS error / signal RMS), no gaps | gaps:
    #   0.5 mm: estimated 0.141 | 0.164, fixed 0.7 mm 0.185 | 0.190, Butterworth (residual fc) 0.232 | 0.235
    #   1.0 mm: estimated 0.214 | 0.229, fixed 0.7 mm 0.214 | 0.229 (the data's noise floor overrides the
    #   small σ in the bandwidth choice), Butterworth (residual fc) 0.346 | 0.348
    limit = {0.5e-3: 0.18, 1e-3: 0.25}[noise]
    assert _rms(estimated.acceleration.reshape(T, -1), a) / signal < limit


@pytest.mark.parametrize("noise", [0.5e-3, 1e-3])
def test_measurement_noise_estimated(noise):
    rate, T = 100.0, 1500
    p, _, a = gait_like(15, T, rate, seed=7)
    x = p + np.random.default_rng(8).normal(scale=noise, size=p.shape)
    result = smooth(x.reshape(T, 5, 3), rate)
    np.testing.assert_allclose(result.measurement_noise, noise, rtol=0.1)
    fixed = smooth(x.reshape(T, 5, 3), rate, measurement_noise=noise)     # the true value given
    assert _rms(result.acceleration.reshape(T, -1), a) < 1.1 * _rms(fixed.acceleration.reshape(T, -1), a)


def test_tuned_process_noise_is_near_the_best_in_hindsight():
    rate, T = 100.0, 1200
    p, _, a = gait_like(3, T, rate, seed=9)
    x = p + np.random.default_rng(10).normal(scale=7e-4, size=p.shape)
    tuned = smooth(x.reshape(T, 1, 3), rate)
    sweep = tuned.process_noise[0] * 10.0 ** np.linspace(-2, 2, 17)
    errors = [_rms(smooth(x.reshape(T, 1, 3), rate, process_noise=q).acceleration.reshape(T, -1), a) for q in sweep]
    assert _rms(tuned.acceleration.reshape(T, -1), a) < 1.15 * min(errors)


def test_whittle_choice_agrees_with_exact_innovation_likelihood():
    """The frequency-domain likelihood (``bandwidth="likelihood"``) picks the λ the exact innovation likelihood
    picks (within ×3)."""
    rate, T = 100.0, 1500
    p, _, _ = gait_like(1, T, rate, seed=11)
    z = p[:, 0] + np.random.default_rng(12).normal(scale=7e-4, size=T)
    tuned = smooth(z, rate, measurement_noise=7e-4, bandwidth="likelihood")   # fixed σ: q alone is compared
    candidates = tuned.process_noise[0] * 10.0 ** np.linspace(-2, 2, 33)
    exact = rts_smooth(np.repeat(z[None], candidates.size, 0), 1 / rate, candidates, (7e-4) ** 2, smooth=False)
    best = candidates[np.argmax(exact.loglik)]
    assert abs(np.log10(best / tuned.process_noise[0])) < np.log10(3)


def test_shapes_and_per_marker_independence():
    """With given noise levels every marker is smoothed on its own; tuned, a marker's bandwidth is pooled with
    the trial's (so it can differ from the one it gets alone), and the pool needs no second marker."""
    rate, T = 100.0, 400
    p, _, _ = gait_like(9, T, rate, seed=13)
    x = (p + np.random.default_rng(14).normal(scale=7e-4, size=p.shape)).reshape(T, 3, 3)
    many = smooth(x, rate)
    fixed = dict(process_noise=many.process_noise[1], measurement_noise=many.measurement_noise[1])
    one = smooth(x[:, 1], rate, **fixed)
    assert many.position.shape == (T, 3, 3) and one.position.shape == (T, 3)
    np.testing.assert_allclose(one.position, many.position[:, 1], rtol=1e-9, atol=1e-12)
    alone = smooth(x[:, 1], rate)
    assert np.isfinite(alone.acceleration[5:-5]).all() and alone.cutoff.shape == (1,)
    single = smooth(x[:, 1, 0], rate)
    assert single.position.shape == (T,) and single.process_noise.shape == (1,)
    per_coordinate = smooth(x, rate, tune="coordinate")
    assert per_coordinate.process_noise.shape == (9,)


def test_empty_marker_and_bad_options():
    x = np.full((200, 2, 3), np.nan)
    x[:, 0] = np.linspace(0, 1, 200)[:, None] * np.array([1.0, 0.5, 0.1])
    result = smooth(x, 100.0)
    assert np.isnan(result.position[:, 1]).all()
    assert (1, 0, 200) in [(g.marker, g.first, g.length) for g in result.unbridged_gaps]
    np.testing.assert_allclose(result.velocity[5:-5, 0], np.tile([1.0, 0.5, 0.1], (190, 1)) * 100 / 199, rtol=1e-3)
    with pytest.raises(ValueError, match="positive `rate`"):
        smooth(x, 0)
    with pytest.raises(ValueError, match="measurement_noise"):
        smooth(x, 100.0, measurement_noise="guess")
    with pytest.raises(ValueError, match="order"):
        smooth(x, 100.0, order=2)


# ---------------------------------------------------------------------------------------- Butterworth
def test_lowpass_is_zero_lag_and_minus_3db_at_cutoff():
    rate = 100.0
    t = np.arange(4000) / rate
    slow = np.sin(2 * np.pi * 1.0 * t)
    np.testing.assert_allclose(lowpass(slow, rate, 6.0)[500:-500], slow[500:-500], atol=2e-3)   # no phase lag
    at_cutoff = lowpass(np.sin(2 * np.pi * 6.0 * t), rate, 6.0)[500:-500]
    assert np.sqrt(2) * np.sqrt(np.mean(at_cutoff ** 2)) == pytest.approx(1 / np.sqrt(2), abs=0.01)


def test_central_differences_exact_on_quadratics_and_residual_cutoff():
    rate = 50.0
    t = np.arange(100) / rate
    velocity, acceleration = central_differences(3 + 2 * t - 4.5 * t ** 2, rate)
    np.testing.assert_allclose(velocity[1:-1], 2 - 9 * t[1:-1], rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(acceleration[1:-1], -9.0, rtol=1e-10)
    assert np.isnan(velocity[[0, -1]]).all()
    p, _, _ = gait_like(4, 1000, 100.0, seed=15)
    cut = residual_cutoff(p + np.random.default_rng(16).normal(scale=1e-3, size=p.shape), 100.0)
    assert ((cut > 2) & (cut < 12)).all()


@pytest.mark.parametrize("noise", [0.5e-3, 1e-3])
def test_reported_uncertainty_covers_two_thirds_of_the_errors(noise):
    """±1σ covers the true error 58-78 % of the time for position, velocity and acceleration (issue 29: 68 %
    within ±10 points).  Measured: 0.5 mm 68 / 62 / 60 %, 1 mm 68 / 65 / 63 %.  The model's own covariance
    (white jerk) covers 92-94 % of the acceleration errors: about twice too wide."""
    rate, T = 100.0, 1500
    p, v, a = gait_like(30, T, rate, seed=21)
    x = p + np.random.default_rng(22).normal(scale=noise, size=p.shape)
    result = smooth(x.reshape(T, 10, 3), rate)
    model = smooth(x.reshape(T, 10, 3), rate, process_noise=result.process_noise,
                   measurement_noise=result.measurement_noise)
    inner = slice(20, -20)
    coverage = {}
    for name, truth in (("position", p), ("velocity", v), ("acceleration", a)):
        error = np.abs(getattr(result, name).reshape(T, -1) - truth)[inner]
        coverage[name] = (error < getattr(result, name + "_std").reshape(T, -1)[inner]).mean()
        assert 0.58 <= coverage[name] <= 0.78, coverage
    error = np.abs(model.acceleration.reshape(T, -1) - a)[inner]
    assert (error < model.acceleration_std.reshape(T, -1)[inner]).mean() > 0.85


def test_long_series_transform_over_the_longest_length_with_small_prime_factors():
    """Up to _EXACT_TRANSFORM the periodogram takes every difference; beyond it, the largest length ≤ N whose
    prime factors are at most 19 (brute force), leaving out under 0.5 % of the series."""
    from mobilebody.preprocess.smoothing import _EXACT_TRANSFORM, _transform_length

    def smooth_19(n):
        for p in (2, 3, 5, 7, 11, 13, 17, 19):
            while n % p == 0:
                n //= p
        return n == 1

    assert _transform_length(2998) == 2998 and _transform_length(_EXACT_TRANSFORM) == _EXACT_TRANSFORM
    for N in (_EXACT_TRANSFORM + 1, 29998, 99998, 179_999, 1_000_003):
        length = _transform_length(N)
        assert smooth_19(length) and not any(smooth_19(m) for m in range(length + 1, N + 1)), N
        assert (N - length) / N < 0.005


def test_points_smooth_those_markers_as_alone_and_pass_the_others_through():
    """``points``: the chosen markers' result equals smoothing them alone (bit for bit, impacts and gaps too);
    the other markers keep their positions, with NaN derivatives, σ and per-marker figures; gap reports name the
    trial's markers."""
    rate, T = 100.0, 600
    p, _, _ = gait_like(15, T, rate, seed=21)
    x = (p + np.random.default_rng(22).normal(scale=7e-4, size=p.shape)).reshape(T, 5, 3)
    x[200:212, 3] = np.nan                                 # a bridged gap in a chosen marker
    x[300:330, 0] = np.nan                                 # a gap in a passed-through one
    impacts = np.zeros((T, 5), bool)
    impacts[[150, 260, 370], 3] = True
    chosen = [4, 1, 3]
    alone = smooth(x[:, chosen], rate, impacts=impacts[:, chosen])
    some = smooth(x, rate, points=chosen, impacts=impacts)
    for name in ("position", "velocity", "acceleration", "position_std", "velocity_std", "acceleration_std"):
        np.testing.assert_array_equal(getattr(some, name)[:, chosen], getattr(alone, name), err_msg=name)
    for name in ("process_noise", "measurement_noise", "cutoff"):
        np.testing.assert_array_equal(getattr(some, name)[chosen], getattr(alone, name), err_msg=name)
    others = [0, 2]
    np.testing.assert_array_equal(some.position[:, others], x[:, others])
    assert np.isnan(some.acceleration[:, others]).all() and np.isnan(some.velocity_std[:, others]).all()
    assert np.isnan(some.process_noise[others]).all()
    assert [(g.marker, g.first, g.length) for g in some.bridged_gaps] == [(3, 200, 12)]
    assert [(g.marker, g.first, g.length) for g in alone.bridged_gaps] == [(2, 200, 12)]
    for bad in ([1, 1], [5], []):
        with pytest.raises(ValueError, match="points"):
            smooth(x, rate, points=bad)
    with pytest.raises(ValueError, match="points"):
        smooth(x[:, 0], rate, points=[0])
