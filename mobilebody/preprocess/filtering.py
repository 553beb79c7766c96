"""The preprocessing stage of the pipeline: a trial's markers filtered, gaps bridged, with their derivatives.

Three methods, one result type (:class:`FilteredMarkers`):

* ``"kalman"`` (default): the self-tuned Kalman/RTS smoother (:func:`~mobilebody.preprocess.smoothing.smooth`):
  positions, velocities and accelerations of one consistent white-jerk state, with their standard deviations;
  gaps up to ``max_gap`` bridged; around the trial's foot strikes (its gait events) a side's markers may take a
  wider bandwidth where their data support it (``smooth(..., impacts=)``).
* ``"butterworth"``: the 4th-order zero-lag Butterworth low-pass at each marker's residual-analysis cut-off
  (Winter), gaps up to ``max_gap`` filled by a cubic spline first; central differences for the derivatives, no σ.
* ``"none"``: the markers as recorded (Nexus has filtered the markers it stores; Plug-in-Gait on them reproduces
  Nexus's outputs); no derivatives, so the dynamics differentiate the model's outputs numerically.

Only camera-measured markers are filtered; model-computed points read from the file are kept as they are.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..constants import DEFAULT_MAX_GAP
from ..errors import MobileBodyError
from ..trial import Trial, missing_runs
from .butterworth import butterworth_smooth
from .gait import gait_events, strike_impacts
from .smoothing import MIN_FRAMES, smooth

__all__ = ["FILTERS", "FilteredMarkers", "filter_markers"]

#: the filter methods, the default first
FILTERS = ("kalman", "butterworth", "none")


@dataclass(frozen=True)
class FilteredMarkers:
    """A trial with filtered markers and their time derivatives.

    Attributes
    ----------
    trial : Trial
        The input trial with its measured markers replaced by the filtered positions (gaps ≤ ``max_gap`` bridged).
    method : str
        One of :data:`FILTERS`.
    velocity, acceleration : ndarray, shape (T, N, 3), m/s, m/s², or None
        Derivatives of ``trial.markers`` (None with ``"none"``; NaN for model-computed points).
    velocity_std, acceleration_std : ndarray, shape (T, N, 3), or None
        Their standard deviations (the Kalman smoother only; read-only, one value per marker and sample shared by
        its coordinates).
    bridged : int
        Number of marker gaps bridged.
    """

    trial: Trial
    method: str
    velocity: np.ndarray | None = None
    acceleration: np.ndarray | None = None
    velocity_std: np.ndarray | None = None
    acceleration_std: np.ndarray | None = None
    bridged: int = 0

    @property
    def has_derivatives(self) -> bool:
        return self.acceleration is not None


def filter_markers(trial: Trial, method: str = "kalman", *, max_gap: float = DEFAULT_MAX_GAP) -> FilteredMarkers:
    """Filter the measured markers of ``trial`` by ``method`` (see the module docstring); the input is not changed."""
    if method not in FILTERS:
        raise MobileBodyError(f"unknown filter {method!r}: {', '.join(FILTERS)}")
    if method == "none":
        return FilteredMarkers(trial, method)
    measured = [j for j, name in enumerate(trial.labels) if name not in trial.modelled]
    present = [j for j in measured if np.isfinite(trial.markers[:, j]).all(axis=1).sum() >= MIN_FRAMES]
    if trial.n_frames < MIN_FRAMES or not present:
        raise MobileBodyError(f"{trial.source}: too few samples to filter ({trial.n_frames} frames): "
                              f"use --filter none")
    # the smoothers pass the other points through: their results are the trial's shape, without copies
    if method == "kalman":
        impacts = strike_impacts(gait_events(trial), trial.labels, trial.n_frames)
        result = smooth(trial.markers, trial.rate, max_gap=max_gap, impacts=impacts, points=present)
        return FilteredMarkers(replace(trial, markers=result.position), method, result.velocity,
                               result.acceleration, result.velocity_std, result.acceleration_std,
                               len(result.bridged_gaps))
    result = butterworth_smooth(trial.markers, trial.rate, max_gap=max_gap, points=present)
    bridged = sum(len(missing_runs(~np.isfinite(trial.markers[:, j]).all(axis=1)
                                   & np.isfinite(result.position[:, j]).all(axis=1))) for j in present)
    return FilteredMarkers(replace(trial, markers=result.position), method, result.velocity, result.acceleration,
                           bridged=bridged)
