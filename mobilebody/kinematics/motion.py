"""Joint-centre and segment velocities and accelerations from the markers' filtered derivatives (eq. 1).

A kinematic model is a map ``φ`` from marker positions to joint centres and segment frames.  Its motion
transmission (eq. 1) gives velocities ``ṗ = J ẋ`` and accelerations ``p̈ = J ẍ + J̇ ẋ``.  Instead of writing ``J``
for every model, the model is evaluated on the markers' local Taylor extrapolations ``x± = x ± h ẋ + ½ h² ẍ``
(``ẋ``, ``ẍ`` the smoother's states at the same instant) and

    ṗ ≈ (φ(x+) − φ(x−)) / 2h,    p̈ ≈ (φ(x+) − 2 φ(x) + φ(x−)) / h²,

which equal ``J ẋ`` and ``J ẍ + ẋᵀ H ẋ`` up to O(h²) — the chain rule along the smoothed trajectory, with no
differencing of the model's outputs over time.  For a frame ``R``: ``ω̂ = Ṙ Rᵀ`` and ``ω̂̇ = R̈ Rᵀ − ω̂²``.

A model that is not smooth at a frame (a clip, a branch: MobileBody's closed knee near full extension) has a
second difference that grows like 1/h there; the one at step 2h then differs from the one at h, and at such frames
the output's own time derivative (central differences over the frames) is taken instead.

Uncertainties propagate linearly: ``σ²(p̈) = Σ_j (∂φ/∂x_j)² σ²(ẍ_j)`` over the coordinates ``x_j`` of the named
markers, with ``∂φ/∂x_j`` by central differences (the smoother's coordinates are independent of each other).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..preprocess.filtering import FilteredMarkers
from ..trial import Trial
from .frames import angular_velocity as frames_angular_velocity
from .frames import time_derivatives

__all__ = ["SegmentMotion", "transmit_motion", "vee"]

#: Taylor step as a fraction of the sample interval: small against the signal's time scale, large against the
#: models' numerical noise (closed-form models are exact to 1e-15 m)
STEP_FRACTION = 0.25
#: marker displacement (m) for the Jacobian columns of the σ propagation
JACOBIAN_STEP = 1e-5
#: a second difference at step 2h farther than this from the one at h (m/s² or rad/s², plus the relative part of
#: its size) marks a frame where the model is not smooth; a smooth model's two differ by O(h²)
KINK_ABSOLUTE = 1.0
KINK_RELATIVE = 0.1


@dataclass(frozen=True)
class SegmentMotion:
    """Time derivatives of a kinematic result in the lab frame (SI).

    Attributes
    ----------
    velocity, acceleration : mapping of str to ndarray, shape (T, 3), m/s, m/s²
        Of each joint centre (``LHJC`` …) and of the markers asked for.
    angular_velocity, angular_acceleration : mapping of str to ndarray, shape (T, 3), rad/s, rad/s²
        Of each segment frame (``pelvis``, ``L femur`` …).
    acceleration_std, angular_acceleration_std : mapping of str to ndarray, shape (T, 3), or None
        Standard deviations propagated from the markers' (None when not computed).
    """

    velocity: Mapping[str, np.ndarray]
    acceleration: Mapping[str, np.ndarray]
    angular_velocity: Mapping[str, np.ndarray]
    angular_acceleration: Mapping[str, np.ndarray]
    acceleration_std: Mapping[str, np.ndarray] | None = None
    angular_acceleration_std: Mapping[str, np.ndarray] | None = None
    #: per joint centre and frame, the frames where the model is not smooth (accelerations over time there)
    kinked: Mapping[str, np.ndarray] | None = None


def vee(W: np.ndarray) -> np.ndarray:
    """The vector ``w`` of the skew-symmetric part of ``W`` (..., 3, 3): ``ŵ = (W − Wᵀ)/2``."""
    return 0.5 * np.stack([W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]],
                          axis=-1)


def _outputs(result) -> tuple[dict, dict]:
    return dict(result.joint_centres), dict(result.frames)


def _differences(centres0: dict, frames0: dict, plus: tuple, minus: tuple, h: float) -> tuple[dict, ...]:
    """Velocities, accelerations, angular velocities and accelerations of the outputs by the central differences
    of step ``h`` along the markers' extrapolations (the module docstring)."""
    (centres_p, frames_p), (centres_m, frames_m) = plus, minus
    velocity = {k: (centres_p[k] - centres_m[k]) / (2 * h) for k in centres0}
    acceleration = {k: (centres_p[k] - 2 * centres0[k] + centres_m[k]) / h ** 2 for k in centres0}
    angular_velocity, angular_acceleration = {}, {}
    for k, R in frames0.items():
        Rt = np.swapaxes(R, -1, -2)
        W = (frames_p[k] - frames_m[k]) / (2 * h) @ Rt                      # ω̂ = Ṙ Rᵀ
        dW = (frames_p[k] - 2 * R + frames_m[k]) / h ** 2 @ Rt - W @ W       # ω̂̇ = R̈ Rᵀ − ω̂²
        angular_velocity[k], angular_acceleration[k] = vee(W), vee(dW)
    return velocity, acceleration, angular_velocity, angular_acceleration


def _kinks(fine: np.ndarray, coarse: np.ndarray) -> np.ndarray:
    """Frames (T,) where the second differences at steps h (``fine``) and 2h (``coarse``) disagree."""
    size = np.linalg.norm(fine, axis=-1)
    with np.errstate(invalid="ignore"):
        return np.linalg.norm(fine - coarse, axis=-1) > KINK_ABSOLUTE + KINK_RELATIVE * size


def transmit_motion(pose: Callable[[Trial], object], filtered: FilteredMarkers, result=None, *,
                    markers: Sequence[str] = (), std_labels: Sequence[str] | None = None) -> SegmentMotion:
    """Velocities and accelerations of ``pose``'s joint centres and frames (see the module docstring).

    Parameters
    ----------
    pose : callable
        Trial → a result with ``joint_centres`` and ``frames`` mappings; the model with its identified
        parameters held fixed (it must not re-identify them from the trial it is given).
    filtered : FilteredMarkers
        With derivatives (the Kalman smoother or the Butterworth filter).
    result : optional
        ``pose(filtered.trial)``, when already computed by that very function (a result of another run of the
        model, e.g. the identifying one, biases the accelerations by twice its difference over the step squared).
    markers : sequence of str
        Markers whose own filtered derivatives join the joint centres' (e.g. ``LTOE`` for the foot's CoM).
    std_labels : sequence of str, optional
        Markers whose acceleration σ is propagated (those the model reads); None: no σ.
    """
    if not filtered.has_derivatives:
        raise ValueError("Expected `filtered` with derivatives (method 'kalman' or 'butterworth'), got 'none'")
    trial = filtered.trial
    h = STEP_FRACTION / trial.rate
    x, v, a = trial.markers, np.nan_to_num(filtered.velocity), np.nan_to_num(filtered.acceleration)
    centres0, frames0 = _outputs(result if result is not None else pose(trial))
    steps = {}
    for step in (h, 2 * h):
        plus = _outputs(pose(replace(trial, markers=x + step * v + 0.5 * step * step * a)))
        minus = _outputs(pose(replace(trial, markers=x - step * v + 0.5 * step * step * a)))
        steps[step] = _differences(centres0, frames0, plus, minus, step)
    velocity, acceleration, angular_velocity, angular_acceleration = steps[h]
    kinked = {}
    for k, fine in acceleration.items():
        kinked[k] = _kinks(fine, steps[2 * h][1][k])
        acceleration[k] = np.where(kinked[k][:, None], time_derivatives(centres0[k], 1.0 / trial.rate)[1], fine)
    for k, fine in angular_acceleration.items():
        kinked[k] = _kinks(fine, steps[2 * h][3][k])
        over_time = frames_angular_velocity(frames0[k], 1.0 / trial.rate)[1]
        angular_acceleration[k] = np.where(kinked[k][:, None], over_time, fine)
    for label in markers:
        j = trial.labels.index(label)
        velocity[label], acceleration[label] = filtered.velocity[:, j], filtered.acceleration[:, j]
    if std_labels is None or filtered.acceleration_std is None:
        return SegmentMotion(velocity, acceleration, angular_velocity, angular_acceleration, kinked=kinked)
    point_var = {k: np.zeros_like(c) for k, c in centres0.items()}
    angle_var = {k: np.zeros(R.shape[:-1]) for k, R in frames0.items()}
    for label in std_labels:
        j = trial.labels.index(label)
        for c in range(3):
            sd = np.nan_to_num(filtered.acceleration_std[:, j, c])
            shifted = []
            for sign in (1.0, -1.0):
                displaced = x.copy()
                displaced[:, j, c] += sign * JACOBIAN_STEP
                shifted.append(_outputs(pose(replace(trial, markers=displaced))))
            (cp, fp), (cm, fm) = shifted
            for k in point_var:
                point_var[k] += ((cp[k] - cm[k]) / (2 * JACOBIAN_STEP) * sd[:, None]) ** 2
            for k, R in frames0.items():                 # ∂ω̇ = vee(∂R̈ Rᵀ) with ∂R̈ = (∂R/∂x_j) ẍ_j
                dR = (fp[k] - fm[k]) / (2 * JACOBIAN_STEP)
                angle_var[k] += (vee(dR @ np.swapaxes(R, -1, -2)) * sd[:, None]) ** 2
    point_sd = {k: np.sqrt(s) for k, s in point_var.items()}
    point_sd.update({label: filtered.acceleration_std[:, trial.labels.index(label)] for label in markers})
    return SegmentMotion(velocity, acceleration, angular_velocity, angular_acceleration, point_sd,
                         {k: np.sqrt(s) for k, s in angle_var.items()}, kinked)
