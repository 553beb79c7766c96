"""Residual reduction: the 24-DOF model and its measured motion made dynamically consistent with the plates.

The free joint's generalised forces of eq. 24 (the pelvis's three forces and three moments) are zero for a model
whose motion and mass distribution agree with the measured ground reactions; measured gait never quite does
(soft-tissue artefact in the pelvis markers, a head-arms-trunk segment carried rigidly by the pelvis).  As
OpenSim's residual reduction (RRA) and AddBiomechanics (Werling et al. 2023) do, two things are adjusted within
what the data leave uncertain:

* the pelvis trajectory, by a smooth cubic B-spline correction of each of its six coordinates (knots every
  ``knot_spacing``; at most ``translation`` and ``rotation``, a few millimetres and degrees: the markers' noise
  and skin motion), which changes the accelerations the residuals respond to;
* optionally, the head-arms-trunk centre of mass in the pelvis frame (at most ``com_shift``), whose place the
  lower-body marker set does not see.

The residuals are affine in the spline coefficients to first order and exactly affine in the centre of mass, so
one bounded linear least-squares solve (two Gauss–Newton passes) minimises them over the frames whose ground
reactions are all measured, weighted by the bounds of Hicks et al. (2015, "Is my model good enough?"): residual
forces below 5 % of the peak external force, moments below 1 % of centre-of-mass height × that force.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.interpolate import BSpline
from scipy.optimize import lsq_linear

from ..constants import CONTACT_THRESHOLD
from ..preprocess.gait import gait_events, stance
from .inverse_dynamics import coordinate_dynamics, free_joint_residuals

__all__ = ["ResidualBounds", "ResidualFigures", "ResidualReduction", "reduce_residuals", "measured_loads",
           "residual_figures", "HICKS_FORCE_FRACTION", "HICKS_MOMENT_FRACTION"]

#: Hicks et al. 2015: residual force ≤ 5 % of the peak external force; moment ≤ 1 % of CoM height × that force
HICKS_FORCE_FRACTION = 0.05
HICKS_MOMENT_FRACTION = 0.01


@dataclass(frozen=True)
class ResidualBounds:
    """How far the adjustment may move things: pelvis translation (m) and rotation (rad) corrections, the
    head-arms-trunk centre of mass (m); the spline's knot spacing (s) and the weight of the corrections' size
    against the residuals (dimensionless, per unit bound)."""

    translation: float = 0.005
    rotation: float = np.radians(2.0)
    # off by default: on btk set A a trunk centre of mass moved 2-5 cm lowers the inverse dynamics' residual
    # moment (31 -> 6.5 N·m) but the forward simulation then tracks worse (left vertical GRF 0.36 -> 0.6 BW RMS)
    com_shift: float = 0.0
    knot_spacing: float = 0.04
    regularisation: float = 0.1


@dataclass(frozen=True)
class ResidualFigures:
    """RMS pelvis residual force (N) and moment (N·m) over the measured frames, with Hicks's bounds."""

    force_rms: float
    moment_rms: float
    force_bound: float
    moment_bound: float

    @property
    def within_bounds(self) -> bool:
        return self.force_rms <= self.force_bound and self.moment_rms <= self.moment_bound

    def as_json(self) -> dict:
        return {"force_rms_N": round(self.force_rms, 2), "moment_rms_Nm": round(self.moment_rms, 2),
                "hicks_force_bound_N": round(self.force_bound, 2), "hicks_moment_bound_Nm": round(self.moment_bound, 2),
                "within_hicks_bounds": bool(self.within_bounds)}


@dataclass(frozen=True)
class ResidualReduction:
    """The adjusted body and coordinates (T, 24; only the pelvis's six differ, by ``adjustment`` (T, 6)), the
    head-arms-trunk centre-of-mass shift (3,) in the pelvis frame, the frames the fit used, and the residuals
    before and after."""

    body: object
    q: np.ndarray
    adjustment: np.ndarray
    com_shift: np.ndarray
    frames: np.ndarray
    before: ResidualFigures
    after: ResidualFigures

    def as_json(self) -> dict:
        largest = np.abs(self.adjustment).max(axis=0)
        return {"before": self.before.as_json(), "after": self.after.as_json(),
                "pelvis_translation_max_mm": [round(float(v), 2) for v in 1000 * largest[:3]],
                "pelvis_rotation_max_deg": [round(float(v), 3) for v in np.degrees(largest[3:])],
                "hat_com_shift_mm": [round(float(v), 1) for v in 1000 * self.com_shift],
                "frames_fitted": int(self.frames.sum())}


def measured_loads(trial, ground: dict) -> dict:
    """Per side, (T,) bool: the foot is in swing (by the gait events) or stands on a plate — its load is known.
    Both true: the residuals see every load."""
    standing = stance(gait_events(trial), trial.n_frames)
    return {side: ~standing[side] | (ground["force"][side][:, 2] > CONTACT_THRESHOLD) for side in "LR"}


def residual_figures(residuals: np.ndarray, frames: np.ndarray, peak_force: float,
                     com_height: float) -> ResidualFigures:
    """RMS of the pelvis's residual force and moment vectors (T, 6) over ``frames`` beside Hicks's bounds."""
    def rms(x):
        return float(np.sqrt(np.mean(np.sum(x ** 2, axis=1))))

    return ResidualFigures(rms(residuals[frames, :3]), rms(residuals[frames, 3:]), HICKS_FORCE_FRACTION * peak_force,
                           HICKS_MOMENT_FRACTION * com_height * peak_force)


def _with_com(body, shift: np.ndarray):
    return replace(body, pelvis=replace(body.pelvis, com=body.pelvis.com + shift))


def reduce_residuals(body, q: np.ndarray, rate: float, ground: dict, cops: dict, frames: np.ndarray,
                     bounds: ResidualBounds = ResidualBounds()) -> ResidualReduction:
    """Adjust the pelvis trajectory and the head-arms-trunk centre of mass so that the free joint's residuals over
    ``frames`` (T,) bool are least (module docstring).  ``q`` (T, 24) finite on and around those frames."""
    span = np.flatnonzero(frames)
    if span.size < 10:
        raise ValueError(f"residual reduction needs at least 10 frames with every ground reaction measured, "
                         f"got {span.size}")
    # the fit runs on the frames' span with a margin, where the spline's ends cannot reach the fitted frames
    lo, hi = max(span[0] - 10, 0), min(span[-1] + 11, q.shape[0])
    local_q = q[lo:hi]
    use = frames[lo:hi].copy()
    use[:2] = use[-2:] = False                                        # the ends have no second derivative

    cut_ground = {k: {s: v[s][lo:hi] for s in "LR"} for k, v in ground.items() if isinstance(v, dict)}
    cut_cops = {s: cops[s][lo:hi] for s in "LR"}

    def residuals(body_, q_):
        return coordinate_dynamics(body_, q_, rate, cut_ground, cut_cops).residuals[:, :6]

    total = ground["force"]["L"][lo:hi] + ground["force"]["R"][lo:hi]
    peak = float(np.nanmax(np.linalg.norm(total[use], axis=1)))
    com_height = float(np.nanmean(local_q[use, 2]))                  # the mid-hip height: the body's CoM height
    scale_rows = np.tile(1.0 / np.r_[np.full(3, HICKS_FORCE_FRACTION * peak),
                                     np.full(3, HICKS_MOMENT_FRACTION * com_height * peak)], use.sum())
    t = np.arange(local_q.shape[0]) / rate
    k = 3
    inner = np.linspace(t[0], t[-1], max(int(round((t[-1] - t[0]) / bounds.knot_spacing)), 1) + 1)
    knots = np.r_[[t[0]] * k, inner, [t[-1]] * k]
    n_basis = len(knots) - k - 1 - 4
    # the first and last two basis functions are left out: the correction and its slope vanish at the span's
    # ends, so the adjusted motion joins the measured one without a jump in position or speed
    basis = BSpline.design_matrix(t, knots, k).toarray()[:, 2:-2]      # (T, n_basis)
    unit = np.r_[np.full(3, bounds.translation), np.full(3, bounds.rotation)]
    body_now, q_now = body, local_q.copy()
    coefficients = np.zeros(6 * n_basis + 3)
    before = residuals(body, local_q)
    for _ in range(2):
        r0 = residuals(body_now, q_now)
        # the trajectories with one basis function's step in one free-joint coordinate (c, then j), in one pass
        displaced = np.broadcast_to(q_now, (6, n_basis) + q_now.shape).copy()
        for c in range(6):
            displaced[c, :, :, c] += basis.T * unit[c]
        moved = free_joint_residuals(body_now, displaced.reshape((6 * n_basis,) + q_now.shape), rate, cut_ground,
                                     cut_cops)
        columns = list((moved - r0)[:, use].reshape(6 * n_basis, -1))
        for axis in range(3):
            shift = np.zeros(3)
            shift[axis] = bounds.com_shift
            columns.append((residuals(_with_com(body_now, shift), q_now) - r0)[use].ravel() if bounds.com_shift > 0
                           else np.zeros(6 * use.sum()))
        A = np.array(columns).T * scale_rows[:, None]
        b = -r0[use].ravel() * scale_rows
        # the step is bounded so that the total stays inside the bounds; the regularisation keeps it small
        lam = bounds.regularisation
        A = np.vstack([A, lam * np.eye(A.shape[1])])
        b = np.r_[b, -lam * coefficients]
        step = lsq_linear(A, b, bounds=(-1 - coefficients, 1 - coefficients)).x
        coefficients = coefficients + step
        adjustment = (basis @ coefficients[:-3].reshape(6, n_basis).T) * unit
        q_now = local_q.copy()
        q_now[:, :6] += adjustment
        body_now = _with_com(body, coefficients[-3:] * bounds.com_shift)
    after = residuals(body_now, q_now)
    q_out = q.copy()
    q_out[lo:hi] = q_now
    full = np.zeros((q.shape[0], 6))
    full[lo:hi] = q_now[:, :6] - local_q[:, :6]
    fitted = np.zeros(q.shape[0], bool)
    fitted[lo:hi] = use
    return ResidualReduction(body_now, q_out, full, coefficients[-3:] * bounds.com_shift, fitted,
                             residual_figures(before, use, peak, com_height),
                             residual_figures(after, use, peak, com_height))
