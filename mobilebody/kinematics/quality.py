"""Plausibility of joint angles: missing stretches, jumps between frames, values outside what joints do.

The ranges are wide (a child with cerebral palsy, a dancer): a value outside is a model fed bad markers.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..preprocess.quality import QualityIssue, runs_of
from .conventions import ANGLE_NAMES

__all__ = ["ANGLE_RANGES", "MAX_ANGLE_STEP", "angle_issues"]

#: per angle (without its side) the range of each component, deg (sagittal, frontal, transverse)
ANGLE_RANGES: dict[str, tuple[tuple[float, float], ...]] = {
    "PelvisAngles": ((-60, 60), (-60, 60), (-180, 180)),
    "HipAngles": ((-60, 150), (-60, 60), (-90, 90)),
    "KneeAngles": ((-45, 170), (-60, 60), (-90, 90)),
    "AnkleAngles": ((-90, 90), (-90, 90), (-90, 90)),
    "FootProgressAngles": ((-180, 180), (-180, 180), (-180, 180)),
}
#: the largest change of an angle between two frames at 100 Hz, deg (walking peaks near 7°; a flip is 180°)
MAX_ANGLE_STEP = 45.0


def angle_issues(angles: Mapping[str, np.ndarray], first_frame: int, rate: float) -> tuple[QualityIssue, ...]:
    """Missing stretches, jumps above ``MAX_ANGLE_STEP`` (scaled to 100 Hz; wrapped at ±180°) and values outside
    :data:`ANGLE_RANGES` of each angle (rad, (T, 3)), per component and Vicon frame range."""
    issues: list[QualityIssue] = []
    step_limit = np.radians(MAX_ANGLE_STEP) * 100.0 / rate
    for name in ANGLE_NAMES:
        if name not in angles:
            continue
        values = np.asarray(angles[name])
        with np.errstate(invalid="ignore"):
            wrapped = np.abs(np.angle(np.exp(1j * np.diff(values, axis=0))))
            limits = np.radians(np.array(ANGLE_RANGES[name[1:]]))
            outside = (values < limits[:, 0]) | (values > limits[:, 1])
        jumps = np.zeros(values.shape, bool)
        jumps[1:] |= wrapped > step_limit
        ranges = ANGLE_RANGES[name[1:]]
        issues += runs_of(np.isnan(values).any(axis=1), first_frame, name, "missing")
        issues += runs_of(jumps.any(axis=1), first_frame, name, f"jumps more than {MAX_ANGLE_STEP:g}° between frames")
        for k, axis in enumerate("XYZ"):
            issues += runs_of(outside[:, k], first_frame, name,
                              f"{axis} outside {ranges[k][0]:g} to {ranges[k][1]:g}°")
    return tuple(issues)
