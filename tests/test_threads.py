"""The filters' threads (mobilebody.threads): the results do not depend on how many there are, the work is
really split, and a bad setting is a clear error."""

import threading
import time

import numpy as np
import pytest

from mobilebody.preprocess import smooth, smoothing
from mobilebody.threads import ENVIRONMENT_VARIABLE, run_all, worker_threads


def _gappy_walk(seed: int = 5, T: int = 4000, markers: int = 9) -> np.ndarray:
    """Smooth marker paths with noise and gaps of every kind: several transients per marker, so the data passes
    run several rounds of steady stretches."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 100.0
    x = np.stack([np.stack([np.sin(2 * np.pi * (0.9 + 0.1 * m) * t + c) * (0.1 + 0.02 * c) + 0.01 * m
                            for c in range(3)], axis=-1) for m in range(markers)], axis=1)
    x += rng.normal(0.0, 5e-4, x.shape)
    for m in range(markers):
        for start in rng.choice(T - 80, size=4, replace=False):
            x[start:start + rng.integers(1, 70), m] = np.nan
    x[:15, 2] = np.nan
    x[-30:, 4] = np.nan
    return x


@pytest.mark.parametrize("order", [3, 4])
def test_smooth_is_the_same_bit_for_bit_on_one_thread_and_on_three(monkeypatch, order):
    x = _gappy_walk()
    impacts = np.zeros(len(x), bool)
    impacts[::170] = True
    # a short trial, so the stretches are handed to threads however short; and count the rounds that were
    monkeypatch.setattr(smoothing, "PARALLEL_SAMPLES", 1)
    split = []

    def counted(tasks, parallel=True):
        tasks = list(tasks)
        split.append(parallel and len(tasks) > 1)
        return run_all(tasks, parallel)

    monkeypatch.setattr(smoothing, "run_all", counted)
    results = {}
    for threads in ("1", "3"):
        monkeypatch.setenv(ENVIRONMENT_VARIABLE, threads)
        results[threads] = smooth(x, 100.0, order=order, impacts=impacts)
    assert sum(split) >= 4        # the periodogram and several rounds of stretches, both ways
    one, three = results["1"], results["3"]
    for name in ("position", "velocity", "acceleration", "position_std", "velocity_std", "acceleration_std"):
        a, b = getattr(one, name), getattr(three, name)
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        assert np.array_equal(a[np.isfinite(a)], b[np.isfinite(b)]), name
    # the case exercises what it claims: finite output and gaps left open
    assert np.isfinite(one.position).mean() > 0.95 and np.isnan(one.position).any()


def test_run_all_splits_the_tasks_over_the_threads_and_raises_the_first_error(monkeypatch):
    monkeypatch.setenv(ENVIRONMENT_VARIABLE, "3")
    seen, out = set(), np.zeros(12)

    def task(k):
        seen.add(threading.get_ident())
        time.sleep(0.01)
        out[k] = k * k

    run_all(lambda k=k: task(k) for k in range(12))
    assert np.array_equal(out, np.arange(12) ** 2)
    assert len(seen) > 1

    monkeypatch.setenv(ENVIRONMENT_VARIABLE, "1")
    seen.clear()
    run_all(lambda k=k: task(k) for k in range(4))
    assert seen == {threading.get_ident()}

    def failing():
        raise ValueError("marker LHEE")

    monkeypatch.setenv(ENVIRONMENT_VARIABLE, "2")
    with pytest.raises(ValueError, match="LHEE"):
        run_all([lambda: None, failing, lambda: None])


def test_a_bad_thread_setting_is_named(monkeypatch):
    monkeypatch.setenv(ENVIRONMENT_VARIABLE, "two")
    with pytest.raises(ValueError, match=ENVIRONMENT_VARIABLE):
        worker_threads()
    monkeypatch.setenv(ENVIRONMENT_VARIABLE, "0")
    assert worker_threads() == 1
    monkeypatch.delenv(ENVIRONMENT_VARIABLE)
    assert worker_threads() >= 1
