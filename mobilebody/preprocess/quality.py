"""Plausibility of marker data: jumps no body can make, coordinates no lab holds, reported per marker and frames.

Garbage in a file (a corrupt block, a swapped label, a unit mix-up) must not pass silently into joint angles.
The checks are deliberately generous — they flag what cannot be a person walking, not what is unusual.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..trial import Trial, missing_runs

__all__ = ["QualityIssue", "MAX_MARKER_SPEED", "MAX_LAB_EXTENT", "MAX_MARKER_ACCELERATION", "SPIKE_ALLOWANCE",
           "spike_limit", "marker_issues", "runs_of"]

#: the fastest a marker on the body moves, m/s: a sprinter's foot in swing reaches ~20 m/s; faster between two
#: frames is a swapped label or corrupt data
MAX_MARKER_SPEED = 25.0
#: no gait laboratory is wider than this from its origin, m
MAX_LAB_EXTENT = 100.0
#: a skin marker's largest acceleration, m/s²: heel strike peaks near 10 g in walking, running stays below 15 g
MAX_MARKER_ACCELERATION = 150.0
#: the excursion from the neighbouring frames' mean that noise and reconstruction jitter never reach, m
SPIKE_ALLOWANCE = 0.010


@dataclass(frozen=True)
class QualityIssue:
    """One implausible signal: which, what is wrong, and the Vicon frame ranges (first, last; inclusive)."""

    signal: str
    problem: str
    frames: tuple[tuple[int, int], ...]

    @property
    def n_frames(self) -> int:
        return sum(last - first + 1 for first, last in self.frames)

    def line(self, shown: int = 4) -> str:
        ranges = [f"{a}" if a == b else f"{a}-{b}" for a, b in self.frames[:shown]]
        more = f" and {len(self.frames) - shown} more stretches" if len(self.frames) > shown else ""
        return f"{self.signal}: {self.problem} in frames {', '.join(ranges)}{more} ({self.n_frames} frames)"


def runs_of(mask: np.ndarray, first_frame: int, signal: str, problem: str) -> list[QualityIssue]:
    """The issue of the runs of True in ``mask`` (T,) with Vicon frame numbers from ``first_frame`` (none if
    ``mask`` is all False)."""
    runs = tuple((first_frame + start, first_frame + start + length - 1) for start, length in missing_runs(mask))
    return [QualityIssue(signal, problem, runs)] if runs else []


def spike_limit(rate: float) -> float:
    """The largest excursion of a sample from the mean of its neighbours that a body can make at ``rate`` (Hz), m:
    ``a dt² / 2`` at :data:`MAX_MARKER_ACCELERATION`, plus :data:`SPIKE_ALLOWANCE` for noise."""
    return SPIKE_ALLOWANCE + 0.5 * MAX_MARKER_ACCELERATION / rate ** 2


def _lengths(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Lengths of the vectors with components ``x``, ``y``, ``z``, summed in ``np.linalg.norm``'s order."""
    return np.sqrt(x * x + y * y + z * z)


def marker_issues(trial: Trial, max_speed: float = MAX_MARKER_SPEED, block: int = 16) -> tuple[QualityIssue, ...]:
    """Marker samples farther than :data:`MAX_LAB_EXTENT` from the origin, frame-to-frame jumps faster than
    ``max_speed`` (both samples of a jump are flagged), and one-frame excursions beyond :func:`spike_limit`."""
    measured = [j for j, label in enumerate(trial.labels) if label not in trial.modelled]
    issues: list[QualityIssue] = []
    limit = spike_limit(trial.rate)
    # a model's outputs in the file are not a camera's measurements; a block of markers at a time, each coordinate
    # on its own, so that a long trial needs no full-size temporaries
    for first in range(0, len(measured), block):
        columns = measured[first:first + block]
        x, y, z = (trial.markers[:, columns, c] for c in range(3))
        with np.errstate(invalid="ignore", over="ignore"):
            far = _lengths(x, y, z) > MAX_LAB_EXTENT                                      # (T, M)
            step = _lengths(*(np.diff(c, axis=0) for c in (x, y, z))) * trial.rate        # (T-1, M)
        fast = np.zeros_like(far)
        fast[1:] |= step > max_speed
        fast[:-1] |= step > max_speed
        fast &= ~far
        spike = np.zeros_like(far)
        with np.errstate(invalid="ignore", over="ignore"):
            spike[1:-1] = _lengths(*(c[1:-1] - 0.5 * (c[:-2] + c[2:]) for c in (x, y, z))) > limit
        spike &= ~far & ~fast
        for k in np.flatnonzero(far.any(axis=0) | fast.any(axis=0) | spike.any(axis=0)):
            label = trial.labels[columns[k]]
            issues += runs_of(far[:, k], trial.first_frame, label,
                              f"more than {MAX_LAB_EXTENT:g} m from the lab origin")
            issues += runs_of(fast[:, k], trial.first_frame, label, f"moves faster than {max_speed:g} m/s")
            issues += runs_of(spike[:, k], trial.first_frame, label,
                              f"leaves its neighbouring frames' path by more than {limit * 1000:.0f} mm")
    return tuple(issues)
