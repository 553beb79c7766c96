"""Marker preprocessing: Kalman/RTS smoothing with derivatives and uncertainty, gap bridging, and the
Butterworth/central-difference alternative for comparison."""

from .butterworth import (
           butterworth_smooth,
           central_differences,
           lowpass,
           residual_cutoff,
)
from .smoothing import (
           DEFAULT_MEASUREMENT_NOISE,
           GapReport,
           Smoothed,
           describe_gaps,
           smooth,
           smooth_trial,
)

__all__ = ["smooth", "smooth_trial", "describe_gaps", "Smoothed", "GapReport", "DEFAULT_MEASUREMENT_NOISE", "butterworth_smooth", "lowpass",
           "residual_cutoff", "central_differences"]
from .filtering import FILTERS, FilteredMarkers, filter_markers

__all__ += ["FILTERS", "FilteredMarkers", "filter_markers"]
