"""angle_issues: missing stretches, wrapped jumps and values out of range, checked against a per-sample loop."""

import math

import numpy as np

from mobilebody.kinematics.quality import ANGLE_RANGES, MAX_ANGLE_STEP, angle_issues


def _frames(issues, signal, words):
    """The Vicon frames of ``signal``'s issues whose problem mentions ``words``."""
    found = [i for i in issues if i.signal == signal and words in i.problem]
    return {f for i in found for a, b in i.frames for f in range(a, b + 1)}


def test_angle_issues_flag_what_a_per_sample_loop_flags():
    rate, T, first = 200.0, 120, 7
    rng = np.random.default_rng(5)
    knee = np.radians(np.stack([30 + 20 * np.sin(np.arange(T) / 15), rng.normal(0, 2, T), rng.normal(0, 3, T)], 1))
    knee[40, 0] = np.radians(175.0)                      # one frame beyond the knee's 170°
    knee[60:63] = np.nan                                 # missing
    pelvis = np.radians(np.stack([np.full(T, 10.0), np.zeros(T), np.linspace(170, 200, T)], 1))
    pelvis[:, 2] = np.angle(np.exp(1j * pelvis[:, 2]))   # crosses ±180°: wrapped, no jump
    pelvis[90, 1] = np.radians(30.0)                     # a 30° step at 200 Hz is 60° at 100 Hz: a jump
    angles = {"LKneeAngles": knee, "RPelvisAngles": pelvis, "NotAnAngle": np.zeros((T, 3))}
    issues = angle_issues(angles, first, rate)

    limit = math.radians(MAX_ANGLE_STEP) * 100.0 / rate
    for name, values in (("LKneeAngles", knee), ("RPelvisAngles", pelvis)):
        ranges = np.radians(np.array(ANGLE_RANGES[name[1:]]))
        missing, jumps, outside = set(), set(), [set(), set(), set()]
        for k in range(T):
            if np.isnan(values[k]).any():
                missing.add(first + k)
            for c in range(3):
                if values[k, c] < ranges[c, 0] or values[k, c] > ranges[c, 1]:
                    outside[c].add(first + k)
                if k > 0:
                    step = abs((values[k, c] - values[k - 1, c] + math.pi) % (2 * math.pi) - math.pi)
                    if step > limit:
                        jumps.add(first + k)
        assert _frames(issues, name, "missing") == missing, name
        assert _frames(issues, name, "jumps") == jumps, name
        for c, axis in enumerate("XYZ"):
            assert _frames(issues, name, f"{axis} outside") == outside[c], (name, axis)
    assert _frames(issues, "LKneeAngles", "X outside") == {47}
    assert _frames(issues, "RPelvisAngles", "jumps") == {97, 98}
    assert not _frames(issues, "RPelvisAngles", "Z outside")
    assert not [i for i in issues if i.signal == "NotAnAngle"]
