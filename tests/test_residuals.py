"""Residual reduction (issue 24): the pelvis trajectory adjusted within a few millimetres and degrees so that the
24-DOF inverse dynamics balances the plates, checked on two Vicon walks and against a known perturbation."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from mobilebody import datasets
from mobilebody.model.inverse_dynamics import (
    assign_plates,
    coordinate_dynamics,
    free_joint_residuals,
    lower_body_from_kinematics,
    model_coordinates,
)
from mobilebody.model.residuals import ResidualBounds, measured_loads, reduce_residuals
from mobilebody.model.simulate import simulation_window
from mobilebody.pipeline import KinematicsOptions, load_session, process


@lru_cache(maxsize=None)
def walk(motion: str, static: str):
    session = load_session(datasets.path(motion), datasets.path(static))
    run = process(session, KinematicsOptions(model="pig"))
    trial, result = run.kinematics.trial, run.kinematics.result
    mass = run.kinetics.kinetics.body_mass
    ground, cops, _ = assign_plates(trial, trial.force_plates_at_marker_rate())
    start, stop, _ = simulation_window(trial, trial.force_plates_at_marker_rate())
    known = measured_loads(trial, ground)
    frames = known["L"] & known["R"]
    frames[:start] = frames[stop + 1:] = False
    return trial, lower_body_from_kinematics(trial, result, mass), model_coordinates(result), ground, cops, frames


@pytest.mark.parametrize("case", [("btk-a-motion", "btk-a-static"), ("btk-b-motion-ff", "btk-b-static-ff")])
def test_the_residual_force_falls_under_hicks_bound(case):
    trial, body, q, ground, cops, frames = walk(*case)
    bounds = ResidualBounds()
    reduction = reduce_residuals(body, q, trial.rate, ground, cops, frames, bounds)
    assert reduction.before.force_rms > reduction.before.force_bound            # the measured motion does not
    assert reduction.after.force_rms <= reduction.after.force_bound
    assert reduction.after.moment_rms < 0.5 * reduction.before.moment_rms
    # only the pelvis moves, within the bounds, and it joins the measured motion smoothly at the span's ends
    assert np.array_equal(reduction.q[:, 6:], q[:, 6:], equal_nan=True)
    assert np.abs(reduction.adjustment[:, :3]).max() <= bounds.translation + 1e-9
    assert np.abs(reduction.adjustment[:, 3:]).max() <= bounds.rotation + 1e-9
    moved = np.flatnonzero(np.abs(reduction.adjustment).max(axis=1) > 0)
    limit = np.r_[np.full(3, bounds.translation), np.full(3, bounds.rotation)]
    assert np.all(np.abs(reduction.adjustment[moved[[0, -1]]]) < 0.1 * limit)
    # the reported figures are the inverse dynamics of the adjusted motion
    again = coordinate_dynamics(reduction.body, reduction.q, trial.rate, ground, cops).residuals[reduction.frames, :3]
    assert np.sqrt(np.mean(np.sum(again ** 2, axis=1))) == pytest.approx(reduction.after.force_rms, rel=1e-6)


def test_trajectories_in_one_pass_equal_one_call_each():
    """The reduction's finite differences take all displaced trajectories in one pass: each equals its own call."""
    trial, body, q, ground, cops, frames = walk("btk-a-motion", "btk-a-static")
    span = slice(*np.flatnonzero(frames)[[0, -1]] + [0, 1])
    q = q[span]
    cut = {k: {s: v[s][span] for s in "LR"} for k, v in ground.items() if isinstance(v, dict)}
    cut_cops = {s: cops[s][span] for s in "LR"}
    rng = np.random.default_rng(3)
    displaced = q + rng.normal(scale=0.002, size=(4,) + q.shape) * (np.arange(24) < 6)
    together = free_joint_residuals(body, displaced, trial.rate, cut, cut_cops)
    for k in range(4):
        alone = coordinate_dynamics(body, displaced[k], trial.rate, cut, cut_cops).residuals[:, :6]
        np.testing.assert_array_equal(together[k], alone)
    assert np.nanmax(np.abs(together[1] - together[0])) > 1.0                # the displacements move the residuals


def test_a_known_pelvis_error_is_undone():
    """A 2 mm, 5 Hz ripple added to the pelvis's forward position (2 m/s² of acceleration, about 90 N here) is what
    the reduction removes: the residual after it is within 15 % of the unperturbed walk's."""
    trial, body, q, ground, cops, frames = walk("btk-a-motion", "btk-a-static")
    clean = reduce_residuals(body, q, trial.rate, ground, cops, frames)
    rippled = q.copy()
    rippled[:, 0] += 0.002 * np.sin(2 * np.pi * 5.0 * np.arange(q.shape[0]) / trial.rate)
    perturbed = reduce_residuals(body, rippled, trial.rate, ground, cops, frames)
    assert perturbed.before.force_rms > 1.15 * clean.before.force_rms
    assert perturbed.after.force_rms < 1.15 * clean.after.force_rms


def test_too_few_measured_frames_is_an_error():
    trial, body, q, ground, cops, frames = walk("btk-a-motion", "btk-a-static")
    few = np.zeros_like(frames)
    few[np.flatnonzero(frames)[:5]] = True
    with pytest.raises(ValueError, match="at least 10 frames"):
        reduce_residuals(body, q, trial.rate, ground, cops, few)
