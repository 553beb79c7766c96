"""The pipeline: filtering on the path, the markers' derivatives transmitted through a model (eq. 1) against
analytic truth and a second implementation, inverse dynamics with the default filter against synthetic truth, and
real trials' gaps bridged."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import DATA

from mobilebody.errors import MobileBodyError
from mobilebody.kinematics import PigParameters, calibrate, plug_in_gait
from mobilebody.kinematics.frames import axes, unit
from mobilebody.kinematics.motion import transmit_motion
from mobilebody.model.inverse_dynamics import leg_inverse_dynamics
from mobilebody.pipeline import KinematicsOptions, load_session, process, static_session
from mobilebody.preprocess.filtering import FilteredMarkers, filter_markers
from mobilebody.synthetic import generate
from mobilebody.trial import Trial


def _analytic_trial(T: int = 200, rate: float = 100.0):
    """Three markers on known smooth paths, with their exact velocities and accelerations."""
    t = np.arange(T) / rate
    w = 2 * np.pi * 0.9
    paths = []
    for k, (amp, phase) in enumerate(((0.05, 0.0), (0.03, 1.0), (0.04, 2.0))):
        c = np.array([0.3 * k, 0.1 * k * k, 0.9 - 0.2 * k])
        p = c + np.stack([1.2 * t + amp * np.sin(w * t + phase), amp * np.cos(w * t), 0.5 * amp * np.sin(2 * w * t)], 1)
        v = np.stack([1.2 + amp * w * np.cos(w * t + phase), -amp * w * np.sin(w * t),
                      amp * w * np.cos(2 * w * t)], 1)
        a = np.stack([-amp * w * w * np.sin(w * t + phase), -amp * w * w * np.cos(w * t),
                      -2 * amp * w * w * np.sin(2 * w * t)], 1)
        paths.append((p, v, a))
    x, v, a = (np.stack([q[i] for q in paths], axis=1) for i in range(3))
    trial = Trial(x, ("A", "B", "C"), rate)
    return FilteredMarkers(trial, "kalman", v, a, np.full_like(v, 1e-3), np.full_like(a, 0.1))


def _toy_model(trial: Trial):
    """A nonlinear model: the unit-vector frame of three markers and a point off their plane."""
    A, B, C = (trial.marker(n) for n in "ABC")
    x = unit(B - A)
    z = unit(np.cross(x, C - A))
    R = axes(x, np.cross(z, x), z)
    centre = A + 0.1 * z + 0.05 * x
    return SimpleNamespace(joint_centres={"P": centre}, frames={"F": R})


def test_transmitted_derivatives_match_the_chain_rule_on_analytic_paths():
    filtered = _analytic_trial()
    motion = transmit_motion(_toy_model, filtered, markers=("A",))
    # the truth: the model on the exact paths, differentiated in time with a tiny step (analytic positions)
    rate, dt = filtered.trial.rate, 1e-5
    t = np.arange(filtered.trial.n_frames) / rate

    def exact(shift):
        T = filtered.trial
        w = 2 * np.pi * 0.9
        markers = np.empty_like(T.markers)
        for k, (amp, phase) in enumerate(((0.05, 0.0), (0.03, 1.0), (0.04, 2.0))):
            c = np.array([0.3 * k, 0.1 * k * k, 0.9 - 0.2 * k])
            s = t + shift
            markers[:, k] = c + np.stack([1.2 * s + amp * np.sin(w * s + phase), amp * np.cos(w * s),
                                          0.5 * amp * np.sin(2 * w * s)], 1)
        return _toy_model(replace(T, markers=markers))

    plus, zero, minus = exact(dt), exact(0.0), exact(-dt)
    v_true = (plus.joint_centres["P"] - minus.joint_centres["P"]) / (2 * dt)
    a_true = (plus.joint_centres["P"] - 2 * zero.joint_centres["P"] + minus.joint_centres["P"]) / dt ** 2
    np.testing.assert_allclose(motion.velocity["P"], v_true, rtol=0, atol=5e-5)             # m/s (of ~1)
    np.testing.assert_allclose(motion.acceleration["P"], a_true, rtol=0, atol=2e-3)         # m/s² (of ~1)
    R = zero.frames["F"]
    W = (plus.frames["F"] - minus.frames["F"]) / (2 * dt) @ np.swapaxes(R, 1, 2)
    w_true = 0.5 * np.stack([W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0], W[:, 1, 0] - W[:, 0, 1]], 1)
    np.testing.assert_allclose(motion.angular_velocity["F"], w_true, rtol=0, atol=5e-5)
    dw_true = np.gradient(w_true, 1 / rate, axis=0, edge_order=2)
    np.testing.assert_allclose(motion.angular_acceleration["F"][2:-2], dw_true[2:-2], rtol=0,
                               atol=0.01 * np.abs(dw_true).max())
    np.testing.assert_array_equal(motion.acceleration["A"], filtered.acceleration[:, 0])   # markers passed on


def test_acceleration_sigma_is_the_linear_propagation():
    filtered = _analytic_trial(T=50)
    motion = transmit_motion(_toy_model, filtered, std_labels=("A", "B", "C"))
    # Monte-Carlo of the linearised map: random marker accelerations with the stated σ through J
    rng = np.random.default_rng(4)
    samples = []
    for _ in range(400):
        jitter = rng.normal(0.0, 0.1, filtered.acceleration.shape)
        shifted = replace(filtered, acceleration=filtered.acceleration + jitter)
        samples.append(transmit_motion(_toy_model, shifted).acceleration["P"])
    spread = np.std(np.array(samples), axis=0)
    np.testing.assert_allclose(motion.acceleration_std["P"], spread, rtol=0.15, atol=1e-3)


def test_filters_bridge_short_gaps_and_none_keeps_the_markers():
    walk = generate(5, strides=2).walk
    markers = walk.markers.copy()
    j = walk.labels.index("LKNE")
    markers[100:115, j] = np.nan                                 # 0.15 s at 100 Hz
    holed = replace(walk, markers=markers)
    assert filter_markers(holed, "none").trial is holed
    for method in ("kalman", "butterworth"):
        result = filter_markers(holed, method)
        assert result.bridged == 1
        gap = result.trial.markers[100:115, j]
        assert np.isfinite(gap).all()
        assert np.abs(gap - walk.markers[100:115, j]).max() < 0.01          # m, a swing-phase knee marker
        assert np.isfinite(result.acceleration[10:-10, j]).all()
    assert np.isnan(holed.markers[100:115, j]).all()                       # the input is not modified
    with pytest.raises(MobileBodyError, match="unknown filter"):
        filter_markers(holed, "median")


@pytest.mark.parametrize("seed", [41, 42])
def test_default_filter_inverse_dynamics_at_least_as_accurate_as_unfiltered(seed):
    """Stance moments against the synthetic subject's true ones, seeds not used for any choice."""
    session = generate(seed, strides=3)
    truth, mass = session.truth, session.walk.subject["Bodymass"]
    parameters = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    errors = {}
    for method in ("none", "kalman"):
        filtered = filter_markers(session.walk, method)
        result = plug_in_gait(filtered.trial, parameters)
        motion = None if method == "none" else transmit_motion(lambda t: plug_in_gait(t, parameters), filtered,
                                                                 result, markers=("LTOE", "RTOE"))
        kinetics = leg_inverse_dynamics(filtered.trial, result, mass, motion=motion)
        squares = []
        for side in "LR":
            stance = kinetics.grf[side][:, 2] > 20.0
            for joint in ("Hip", "Knee", "Ankle"):
                error = (kinetics.moments[side + joint] - truth[side + joint + "Moment"])[stance] / mass
                squares.append(np.nanmean(error ** 2))
        errors[method] = float(np.sqrt(np.mean(squares)))
    assert errors["kalman"] <= errors["none"]


def test_session_pipeline_bridges_a_real_trials_gaps():
    motion, static = DATA / "pycgm/Movement_trial.c3d", DATA / "pycgm/Static_trial.c3d"
    session = load_session(motion, static, DATA / "pycgm/Test.vsk")
    smoothed = process(session, KinematicsOptions())
    run = smoothed.kinematics
    # every gap of at most 0.2 s inside a measured marker's trajectory is bridged (fragments of unlabelled
    # trajectories shorter than 16 samples are left as they are)
    raw = session.motion
    samples = np.isfinite(raw.markers).all(axis=2).sum(axis=0)
    short = 0
    for gap in raw.gaps():
        first = gap.first_frame - raw.first_frame
        inside = first > 0 and first + gap.length < raw.n_frames and gap.marker not in raw.modelled \
            and samples[raw.labels.index(gap.marker)] >= 16
        if inside and gap.length <= 0.2 * raw.rate:
            short += 1
            j = raw.labels.index(gap.marker)
            assert np.isfinite(run.trial.markers[first:first + gap.length, j]).all(), gap
    assert short > 0 and run.filtered.bridged >= short
    # the bundled walks' Plug-in-Gait markers are gap-free (Nexus filled them): knock 0.12 s out of one
    markers = raw.markers.copy()
    markers[150:162, raw.labels.index("LANK")] = np.nan
    holed = replace(session, motion=replace(raw, markers=markers))
    unfiltered = process(holed, KinematicsOptions(filter="none"), kinetics=False).kinematics
    bridged = process(holed, KinematicsOptions(), kinetics=False).kinematics
    assert np.isnan(unfiltered.result.angles["LKneeAngles"][150:162]).all()
    assert np.isfinite(bridged.result.angles["LKneeAngles"]).all()
    # where Nexus has outputs, the smoothed Plug-in-Gait stays close to them (Nexus filtered its markers itself)
    vicon = raw.outputs["LKneeAngles"]
    both = np.isfinite(vicon).all(axis=1)
    difference = np.degrees(run.result.angles["LKneeAngles"][both]) - vicon[both]
    assert np.sqrt(np.mean(difference ** 2)) < 1.0                         # deg
    assert smoothed.kinetics is not None and smoothed.kinetics.motion.acceleration_std is not None
    static_run = process(static_session(session), KinematicsOptions(filter="none"), kinetics=False)
    np.testing.assert_allclose(np.degrees(static_run.kinematics.result.angles["LAnkleAngles"]),
                               session.static.outputs["LAnkleAngles"], atol=0.01)


@pytest.mark.parametrize("model", ["pig", "mobilebody"])
def test_stance_joint_moments_against_the_synthetic_truth(tmp_path, model):
    """Both models' 3-D joint moments over stance from the true ones (seed 12, unseen by any choice): under 0.3 of
    what an output of zero scores and 0.2 N·m/kg (measured 0.02-0.14; MobileBody's accelerations transmitted
    through its pose put 0.42 on its left hip)."""
    from mobilebody.synthetic.lab import write_session

    paths = write_session(generate(12, strides=3), tmp_path / "s")
    truth = np.load(paths["truth"])
    result = process(load_session(paths["walk"], paths["static"]), KinematicsOptions(model=model))
    kinetics = result.kinetics.kinetics
    for side in "LR":
        stance = np.isfinite(kinetics.cop[side][:, 0])
        for joint in ("Hip", "Knee", "Ankle"):
            true = truth[side + joint + "Moment"][stance]
            error = np.sqrt(np.mean(np.sum((kinetics.moments[side + joint][stance] - true) ** 2, axis=1)))
            zero = np.sqrt(np.mean(np.sum(true ** 2, axis=1)))
            assert error < 0.3 * zero and error / kinetics.body_mass < 0.2, (side, joint, error / kinetics.body_mass)


def test_mobilebody_transmitted_accelerations_equal_its_time_derivatives(tmp_path):
    """MobileBody's frozen pose is a smooth map: the accelerations transmitted through it agree with the time
    derivatives of its own joint centres and frames (a median over the trial held in the frozen model, the tibia
    device's and the foot's ankle place, once put tens of m/s² on the knee)."""
    from mobilebody.kinematics.frames import angular_velocity, time_derivatives

    session = generate(13, strides=3)
    assert "LTIBM1" in session.walk.labels                     # the tibia device carries the knee and ankle markers
    from mobilebody.synthetic.lab import write_session

    paths = write_session(session, tmp_path / "s")
    result = process(load_session(paths["walk"], paths["static"]), KinematicsOptions(model="mobilebody"))
    motion, bones = result.kinetics.motion, result.kinematics.result
    dt = 1.0 / result.kinematics.trial.rate
    for name in ("LKJC", "RKJC", "LAJC", "RAJC"):
        difference = np.linalg.norm(motion.acceleration[name] - time_derivatives(bones.joint_centres[name], dt)[1],
                                    axis=1)[5:-5]
        assert np.median(difference) < 2.0, name                # the bug: 14-44 m/s²
    for name in ("L femur", "R femur", "L tibia", "R tibia"):
        difference = np.linalg.norm(motion.angular_acceleration[name] - angular_velocity(bones.frames[name], dt)[1],
                                    axis=1)[5:-5]
        assert np.median(difference) < 5.0, name                # the bug: 25-130 rad/s²


def test_a_kink_in_the_model_takes_the_time_derivative_there():
    """A model with a clip (a point stopped at a wall) is not smooth where it touches the wall: the transmission
    finds those frames and takes the output's time derivative there, and keeps its own elsewhere."""
    from mobilebody.kinematics.frames import time_derivatives

    rate, T = 100.0, 200
    t = np.arange(T) / rate
    path = np.column_stack([0.05 * np.sin(2 * np.pi * t), np.zeros(T), np.zeros(T)])
    trial = Trial(markers=path[:, None, :], labels=("A",), rate=rate)
    velocity = np.column_stack([0.1 * np.pi * np.cos(2 * np.pi * t), np.zeros(T), np.zeros(T)])[:, None, :]
    acceleration = -(2 * np.pi) ** 2 * path[:, None, :]
    filtered = FilteredMarkers(trial, "kalman", velocity, acceleration)

    def clipped(tr):
        x = tr.markers[:, 0]
        centre = np.column_stack([np.minimum(x[:, 0], 0.03), x[:, 1], x[:, 2]])
        return SimpleNamespace(joint_centres={"P": centre}, frames={})

    motion = transmit_motion(clipped, filtered)
    # frames whose extrapolations at ±2h (h a quarter frame) reach the wall
    step = 2 * 0.25 / rate
    reach = np.abs(velocity[:, 0, 0]) * step + 0.5 * np.abs(acceleration[:, 0, 0]) * step ** 2
    wall = np.abs(path[:, 0] - 0.03) <= reach
    assert motion.kinked["P"][wall].any() and not motion.kinked["P"][~wall].any()
    centre = clipped(trial).joint_centres["P"]
    np.testing.assert_allclose(motion.acceleration["P"][motion.kinked["P"]],
                               time_derivatives(centre, 1 / rate)[1][motion.kinked["P"]])
    free = ~wall & (path[:, 0] < 0.03)
    np.testing.assert_allclose(motion.acceleration["P"][free], acceleration[free, 0], atol=1e-6)


@pytest.mark.parametrize("seed", [106, 110])
def test_the_static_through_the_walks_mobilebody_model_has_the_true_femur(tmp_path, seed):
    """A standing static holds no knee motion: MobileBody identified on the static alone turned one femur by
    26–32° on these subjects (0.9–10.4° on the other 13 legs of seeds 106–113). Mapped through the model identified
    on the walk (``process_static``), every femur frame is within 5° of the static's truth."""
    from mobilebody.pipeline import process_static
    from mobilebody.synthetic.lab import write_session

    paths = write_session(generate(seed, strides=3), tmp_path)
    truth = np.load(paths["truth"])
    options = KinematicsOptions(model="mobilebody")
    walk = process(load_session(paths["walk"], paths["static"]), options, kinetics=False)
    static = process_static(walk, options)
    assert static.kinematics.static and static.kinematics.trial.n_frames == walk.session.static.n_frames
    for side in "LR":
        R, true = static.kinematics.result.frames[side + " femur"], truth[f"static_R_femur_{side}"]
        turn = np.degrees(np.arccos(np.clip((np.einsum("tij,tij->t", R, true) - 1.0) / 2.0, -1.0, 1.0)))
        assert np.median(turn) <= 5.0, (side, np.median(turn))
