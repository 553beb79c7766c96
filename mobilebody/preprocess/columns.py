"""Which markers of a trial's (T, N, 3) array a smoother works on, the others passed through (``points=``)."""

from __future__ import annotations

import numpy as np


def checked_points(points, x: np.ndarray) -> np.ndarray:
    """The marker indices ``points`` of the (T, N, 3) array ``x``, checked: distinct, in range, not empty."""
    if x.ndim != 3 or x.shape[-1] != 3:
        raise ValueError(f"Expected `points` with markers (T, N, 3), got shape {x.shape}")
    chosen = np.asarray(points, dtype=np.int64).ravel()
    if chosen.size == 0 or np.unique(chosen).size != chosen.size or chosen.min() < 0 or chosen.max() >= x.shape[1]:
        raise ValueError(f"Expected `points` distinct indices below {x.shape[1]}, got {list(chosen)[:8]}")
    return chosen


def passed_through(chosen: np.ndarray, n_points: int) -> np.ndarray:
    """The markers of ``n_points`` not ``chosen``."""
    return np.setdiff1d(np.arange(n_points), chosen)
