"""Differentiation accuracy of the smoothers on signals with known accelerations (issue 29).

Three kinds of signal, each with white noise added:

* the synthetic lab's true marker trajectories (every marker of a subject, soft-tissue artefact and the thigh and
  shank wobble after each heel strike included), generated at 1 kHz so that their accelerations are known, and
  sampled at 100 Hz;
* three harmonics of a 1.1 s gait cycle (the line spectrum of a steady walk);
* a swing with an impact: a 0.9 Hz sway whose velocity drops by 1-2 m/s within about 20 ms.

Each method's acceleration error is its RMS over the trial (the first and last 20 samples left out, where every
method extrapolates) relative to the true acceleration's RMS, pooled over the series.  The peers are a zero-lag
Butterworth with the best cut-off chosen with the truth (the best a fixed low-pass can do), the same with
Winter's residual cut-off, and a cubic smoothing spline tuned by generalised cross-validation.

``python -m mobilebody.validation.smoothing_accuracy [first_seed [last_seed]]`` prints the table.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np
import scipy.interpolate

from ..preprocess import butterworth_smooth, central_differences, lowpass, smooth
from ..preprocess.gait import GaitEvents, gait_events, strike_impacts
from ..synthetic import generate

__all__ = ["harmonic_signals", "impact_signals", "lab_markers", "acceleration_error", "acceleration_coverage",
           "best_butterworth", "spline_acceleration", "subset", "Signals", "MethodScore", "compare", "main"]

TRIM = 20
_FINE = 10                  # the lab is generated at 10 × the sampling rate for its true accelerations


@dataclass(frozen=True)
class Signals:
    """Noisy samples ``x`` (T, S) or (T, N, 3), the truth's positions and accelerations, the samples scored."""

    name: str
    x: np.ndarray
    position: np.ndarray
    acceleration: np.ndarray
    scored: np.ndarray
    rate: float
    impacts: np.ndarray | None = None     # (T, N) the impact samples of each point, where known


def harmonic_signals(seed: int, *, n_series: int = 30, T: int = 1000, rate: float = 100.0,
                     noise: float = 0.8e-3, scale: float = 1.0) -> Signals:
    """Three harmonics of a 1.1 s cycle per series (amplitudes 10-50 mm / h^1.5 × ``scale``, random phases)."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / rate
    p, a = np.zeros((T, n_series)), np.zeros((T, n_series))
    for j in range(n_series):
        for h in range(1, 4):
            amplitude = scale * rng.uniform(0.01, 0.05) / h ** 1.5
            phase, w = rng.uniform(0, 2 * np.pi), 2 * np.pi * h / 1.1
            p[:, j] += amplitude * np.sin(w * t + phase)
            a[:, j] -= amplitude * w * w * np.sin(w * t + phase)
    x = p + rng.normal(scale=noise, size=p.shape)
    return Signals("three gait harmonics", x.reshape(T, -1, 3), p.reshape(T, -1, 3), a.reshape(T, -1, 3),
                   np.ones((T, n_series // 3, 3), bool), rate)


def impact_signals(seed: int, *, n_series: int = 30, T: int = 600, rate: float = 100.0,
                   noise: float = 0.8e-3) -> Signals:
    """A 0.9 Hz sway with one impact per series: the velocity falls by 1-2 m/s along a logistic step of
    4-8 ms time constant (a heel strike's deceleration) at a random time."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / rate
    p, a = np.zeros((T, n_series)), np.zeros((T, n_series))
    impacts = np.zeros((T, n_series // 3), bool)
    for j in range(n_series):
        amplitude, phase, w = rng.uniform(0.02, 0.06), rng.uniform(0, 2 * np.pi), 2 * np.pi * 0.9
        drop, tau, at = rng.uniform(1.0, 2.0), rng.uniform(0.004, 0.008), rng.uniform(0.3, 0.7) * t[-1]
        impacts[int(round(at * rate)), j // 3] = True
        u = (t - at) / tau
        # velocity -drop·σ(u): position -drop·τ·softplus(u), acceleration -drop·σ'(u)/τ
        p[:, j] = amplitude * np.sin(w * t + phase) - drop * tau * np.logaddexp(0.0, u)
        impact = drop / tau / (4 * np.cosh(np.clip(u / 2, -300.0, 300.0)) ** 2)
        a[:, j] = -amplitude * w * w * np.sin(w * t + phase) - impact
    x = p + rng.normal(scale=noise, size=p.shape)
    return Signals("sway with an impact", x.reshape(T, -1, 3), p.reshape(T, -1, 3), a.reshape(T, -1, 3),
                   np.ones((T, n_series // 3, 3), bool), rate, impacts)


def lab_markers(seed: int, *, noise: float, strides: int = 6, rate: float = 100.0) -> Signals:
    """Every marker of synthetic subject ``seed`` walking, with white noise of ``noise`` (m).

    The lab is generated at ``10 × rate`` and sampled at ``rate``; the true accelerations are its second
    differences at the fine rate.  A heel strike starts a wobble whose velocity jumps, so the fine second
    difference spanning the jump is a spike of no physical meaning: those samples are not scored.
    """
    session = generate(seed, noise=0.0, rate=_FINE * rate, analog_rate=_FINE * rate, strides=strides)
    fine = session.walk.markers
    accel = np.full_like(fine, np.nan)
    accel[1:-1] = (fine[2:] - 2 * fine[1:-1] + fine[:-2]) * (_FINE * rate) ** 2
    spike = np.zeros(fine.shape, bool)
    spike[2:-2] = np.abs(accel[2:-2] - 0.5 * (accel[1:-3] + accel[3:-1])) > 30.0
    pick = np.arange(0, fine.shape[0], _FINE)
    p, a = fine[pick], accel[pick]
    x = p + np.random.default_rng(10_000 + seed).normal(scale=noise, size=p.shape)
    strikes = gait_events(session.walk).strikes           # the walk's own events, at the fine rate
    events = GaitEvents({s: np.round(np.asarray(v) / _FINE).astype(int) for s, v in strikes.items()}, {}, "C3D")
    impacts = strike_impacts(events, session.walk.labels, x.shape[0])
    return Signals(f"synthetic lab markers, {noise * 1e3:g} mm", x, p, a, ~spike[pick] & np.isfinite(a), rate,
                   impacts)


def acceleration_error(estimate: np.ndarray, signals: Signals) -> float:
    """RMS acceleration error over the scored samples relative to the true acceleration's RMS."""
    inner = slice(TRIM, -TRIM)
    keep = signals.scored[inner] & np.isfinite(estimate[inner])
    error = (estimate - signals.acceleration)[inner][keep]
    return float(np.sqrt(np.mean(error ** 2)) / np.sqrt(np.mean(signals.acceleration[inner][keep] ** 2)))


def best_butterworth(signals: Signals, scored_markers: int | None = None,
                     cutoffs=np.arange(2.0, 20.01, 0.25)) -> tuple[float, float]:
    """The Butterworth cut-off (one for all series) with the least acceleration error, chosen with the truth:
    (error, cut-off Hz); scored on ``scored_markers`` markers spread over the set when given."""
    T = signals.x.shape[0]
    flat = signals.x.reshape(T, -1)
    keep = _picked(signals, scored_markers)
    part = subset(signals, keep)
    best = (np.inf, np.nan)
    for cutoff in cutoffs:
        _, acceleration = central_differences(lowpass(flat, signals.rate, cutoff), signals.rate)
        best = min(best, (acceleration_error(acceleration.reshape(signals.x.shape)[:, keep], part), float(cutoff)))
    return best


def spline_acceleration(x: np.ndarray, rate: float) -> np.ndarray:
    """Second derivative of a cubic smoothing spline per series, its smoothing chosen by GCV."""
    T = x.shape[0]
    flat = x.reshape(T, -1)
    t = np.arange(T) / rate
    out = np.empty_like(flat)
    for j in range(flat.shape[1]):   # one spline per series: SciPy fits one at a time
        out[:, j] = scipy.interpolate.make_smoothing_spline(t, flat[:, j]).derivative(2)(t)
    return out.reshape(x.shape)


@dataclass(frozen=True)
class MethodScore:
    """One method on one kind of signal: acceleration error (mean over seeds), the worst seed, and the ±1σ
    coverage of the stated acceleration σ (NaN for methods that state none)."""

    signal: str
    method: str
    error: float
    worst: float
    coverage: float


def acceleration_coverage(acceleration: np.ndarray, acceleration_std: np.ndarray, signals: Signals) -> float:
    """Share of the scored samples whose acceleration error is within the stated ±1σ."""
    inner = slice(TRIM, -TRIM)
    keep = signals.scored[inner]
    error = np.abs(acceleration - signals.acceleration)[inner]
    return float(np.mean((error < acceleration_std[inner])[keep]))


def _picked(signals: Signals, markers: int | None) -> np.ndarray | slice:
    """The first, the last and evenly spaced markers between them (all with ``None``)."""
    N = signals.x.shape[1]
    if markers is None or markers >= N:
        return slice(None)
    return np.unique(np.linspace(0, N - 1, markers).round().astype(int))


def subset(signals: Signals, keep) -> Signals:
    """The signals of the markers ``keep`` (an index or slice along axis 1)."""
    return Signals(signals.name, signals.x[:, keep], signals.position[:, keep], signals.acceleration[:, keep],
                   signals.scored[:, keep], signals.rate,
                   None if signals.impacts is None else signals.impacts[:, keep])


def _scores(signals: Signals, scored_markers: int | None = None) -> dict[str, tuple[float, float]]:
    """(acceleration error, coverage) of every method on one set of signals.  Every method smooths the whole
    set (the default pools its bandwidth over it); with ``scored_markers`` all are scored on that many markers
    spread over the set (:func:`_picked`), and the spline (half a second per series) fits those alone."""
    default = smooth(signals.x, signals.rate, impacts=signals.impacts)
    steady = smooth(signals.x, signals.rate)
    likelihood = smooth(signals.x, signals.rate, bandwidth="likelihood")
    T = signals.x.shape[0]
    winter = butterworth_smooth(signals.x.reshape(T, -1), signals.rate).acceleration.reshape(signals.x.shape)
    keep = _picked(signals, scored_markers)
    part = subset(signals, keep)
    scores = {}
    for name, result in (("MobileBody (acceleration risk, default)", default),
                         ("MobileBody, no impact windows", steady),
                         ("MobileBody, likelihood bandwidth (before)", likelihood)):
        scores[name] = (acceleration_error(result.acceleration[:, keep], part),
                        acceleration_coverage(result.acceleration[:, keep], result.acceleration_std[:, keep],
                                              part))
    scores["Butterworth, best cut-off (truth-chosen)"] = (best_butterworth(signals, scored_markers)[0], np.nan)
    scores["Butterworth, Winter residual cut-off"] = (acceleration_error(winter[:, keep], part), np.nan)
    scores["cubic spline, GCV"] = (acceleration_error(spline_acceleration(part.x, part.rate), part), np.nan)
    return scores


def compare(seeds, *, lab_subjects: int = 5, scored_markers: int | None = None) -> list[MethodScore]:
    """Every method on every kind of signal, over ``seeds`` (the lab over the first ``lab_subjects`` of them);
    ``scored_markers`` as in :func:`_scores`."""
    seeds = list(seeds)
    kinds = {"three gait harmonics": [harmonic_signals(s) for s in seeds],
             "sway with an impact": [impact_signals(s) for s in seeds]}
    for noise in (0.5e-3, 1e-3):
        kinds[f"synthetic lab markers, {noise * 1e3:g} mm"] = [lab_markers(s, noise=noise)
                                                              for s in seeds[:lab_subjects]]
    rows = []
    for kind, sets in kinds.items():
        per_seed = [_scores(s, scored_markers) for s in sets]
        for method in per_seed[0]:
            errors = [scores[method][0] for scores in per_seed]
            coverage = [scores[method][1] for scores in per_seed]
            rows.append(MethodScore(kind, method, float(np.mean(errors)), float(np.max(errors)),
                                    float(np.mean(coverage))))
    return rows


def smoothing_speed(n_markers: int = 60, T: int = 3000, rate: float = 100.0, repeats: int = 3) -> float:
    """Marker-samples per second of the default smoother (tuning included), best of ``repeats``."""
    x = harmonic_signals(0, n_series=3 * n_markers, T=T, rate=rate).x
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        smooth(x, rate)
        best = min(best, time.perf_counter() - start)
    return n_markers * T / best


def format_table(rows: list[MethodScore]) -> list[str]:
    lines = [f"{'signal':36s} {'method':44s} {'acc. error':>10s} {'worst':>7s} {'±1σ cover':>9s}"]
    for row in rows:
        cover = "" if np.isnan(row.coverage) else f"{100 * row.coverage:8.1f}%"
        lines.append(f"{row.signal:36s} {row.method:44s} {100 * row.error:9.1f}% {100 * row.worst:6.1f}% {cover:>9s}")
    return lines


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    first = int(argv[0]) if argv else 100
    last = int(argv[1]) if len(argv) > 1 else first + 10
    print(f"seeds {first}-{last - 1} (the lab: the first 5); acceleration RMS error / true acceleration RMS")
    print("\n".join(format_table(compare(range(first, last)))))
    print(f"speed: {smoothing_speed() / 1e6:.2f} M marker-samples/s (60 markers × 3000 frames, tuning included)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
