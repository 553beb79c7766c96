"""marker_issues: far samples, fast jumps and one-frame spikes, checked against a per-sample loop."""

import numpy as np

from mobilebody.preprocess.quality import MAX_LAB_EXTENT, MAX_MARKER_SPEED, marker_issues, spike_limit
from mobilebody.trial import Trial


def _reference_flags(markers, rate):
    """The three rules sample by sample, in plain Python: far, fast (both samples of a jump), spike."""
    T, N, _ = markers.shape
    limit = spike_limit(rate)
    far = np.zeros((T, N), bool)
    fast = np.zeros((T, N), bool)
    spike = np.zeros((T, N), bool)
    for j in range(N):
        for k in range(T):
            p = markers[k, j]
            far[k, j] = bool(np.sqrt(p @ p) > MAX_LAB_EXTENT)
            if k + 1 < T:
                d = markers[k + 1, j] - p
                if np.sqrt(d @ d) * rate > MAX_MARKER_SPEED:
                    fast[k, j] = fast[k + 1, j] = True
            if 0 < k < T - 1:
                e = p - 0.5 * (markers[k - 1, j] + markers[k + 1, j])
                spike[k, j] = bool(np.sqrt(e @ e) > limit)
    fast &= ~far
    spike &= ~far & ~fast
    return far, fast, spike


def _frames(mask, first_frame):
    return {first_frame + k for k in np.flatnonzero(mask)}


def test_marker_issues_flag_what_a_per_sample_loop_flags_and_skip_modelled_points():
    rng = np.random.default_rng(4)
    rate, T = 100.0, 300
    t = np.arange(T) / rate
    walk = np.stack([1.2 * t, 0.05 * np.sin(2 * np.pi * t), 0.9 + 0.02 * np.cos(4 * np.pi * t)], axis=1)
    markers = walk[:, None, :] + rng.normal(scale=1e-4, size=(T, 4, 3)) + np.array([0.0, 0.1, 0.2, 0.3])[:, None]
    markers[40, 0, 2] += 0.05                      # a one-frame spike (50 mm)
    markers[120:, 1] += [0.5, 0.0, 0.0]            # a jump of 0.5 m in one frame: 50 m/s
    markers[200:203, 2] = 150.0                    # three samples far from the origin
    markers[60:70, 2] = np.nan                     # a gap: not an issue of its own
    markers[50, 3, 0] += 0.2                       # a spike in a modelled point: ignored
    trial = Trial(markers, ("A", "B", "C", "M"), rate, first_frame=11, modelled=frozenset({"M"}))
    issues = marker_issues(trial)
    far, fast, spike = _reference_flags(markers, rate)
    for j, label in enumerate("ABC"):
        for mask, words in ((far, "from the lab origin"), (fast, "moves faster"), (spike, "neighbouring frames")):
            found = [i for i in issues if i.signal == label and words in i.problem]
            flagged = set().union(*(range(a, b + 1) for i in found for a, b in i.frames))
            assert flagged == _frames(mask[:, j], 11), (label, words)
    assert not [i for i in issues if i.signal == "M"]
    assert marker_issues(trial, block=2) == issues            # markers taken a block at a time: the same issues
    assert {i.signal for i in issues} == {"A", "B", "C"}      # each injected fault is found
    spikes_of_a = [i for i in issues if i.signal == "A" and "neighbouring" in i.problem]
    assert any(a <= 51 <= b for i in spikes_of_a for a, b in i.frames)       # sample 40 is Vicon frame 51
