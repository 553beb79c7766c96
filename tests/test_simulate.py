"""Forward simulation of the 24-DOF model with two elastic feet (issue: foot forward dynamics)."""

from __future__ import annotations

import numpy as np
import pytest

from mobilebody.errors import MobileBodyError


@pytest.fixture(scope="module")
def set_a():
    from mobilebody.datasets import data_dir
    from mobilebody.kinematics import plug_in_gait
    from mobilebody.model.foot import initial_foot, stance_data
    from mobilebody.model.inverse_dynamics import leg_inverse_dynamics
    from mobilebody.model.simulate import neutral_foot_rotation
    from mobilebody.validation.pig_study import CASES, load_case

    motion, static, p = load_case(data_dir(), CASES[1], force_plates=True)
    pig, static_pig = plug_in_gait(motion, p), plug_in_gait(static, p, static=True)
    kinetics = leg_inverse_dynamics(motion, pig, p.body_mass)
    # the starting geometry of eq. 25 (circles spanning the COP path): identification itself is tested elsewhere
    feet = {s: initial_foot(stance_data(motion, pig, kinetics, static, static_pig, s), p.body_mass) for s in "LR"}
    rotation = {s: neutral_foot_rotation(static, static_pig, s) for s in "LR"}
    return motion, static, static_pig, p, pig, feet, rotation


def test_walks_a_gait_cycle_and_reproduces_the_ground_reaction(set_a):
    from mobilebody.model.simulate import simulate_walk, simulation_window

    motion, _, _, p, pig, feet, rotation = set_a
    plates = motion.force_plates_at_marker_rate()
    start, stop, side = simulation_window(motion, plates)
    assert motion.time[stop] - motion.time[start] > 0.9                   # a whole cycle (1.03 s)
    # without the residual reduction, so that the fed-forward residual is the measured motion's own
    reported = []
    result = simulate_walk(motion, pig, p.body_mass, feet, start=start, stop=stop, plates=plates,
                           foot_rotation=rotation, reduce=False, progress=lambda t, d: reported.append((t, d)))
    m = result.metrics
    assert m["residual_reduction"] is None
    # progress while it runs: every 2 % of the span, in order, up to its end
    times = np.array([t for t, _ in reported])
    assert 40 <= len(reported) <= 52 and np.all(np.diff(times) > 0) and times[0] <= 0.005     # the first step
    duration = reported[-1][1]
    assert duration == pytest.approx(motion.time[stop] - motion.time[start]) and times[-1] > 0.97 * duration
    assert result.time[-1] - result.time[0] == pytest.approx(motion.time[stop] - motion.time[start], abs=0.005)
    assert m["pelvis_tracking_rms_m"] < 0.02 and m["joint_tracking_rms_deg"] < 6.0
    for s in "LR":      # measured with the identified feet: 0.35 / 0.38 BW
        assert m[s]["vertical_grf_rms_bw"] < 0.6, s
        assert m[s]["compared_fraction"] > 0.8
    # the stance foot carries the body: over its plate stance the simulated load is 0.6–1.4 of the measured one
    weight = p.body_mass * 9.81
    stance = result.grf_measured[side][:, 2] > 0.5 * weight
    ratio = result.contact_normal[side][stance].sum() / result.grf_measured[side][stance, 2].sum()
    assert 0.6 < ratio < 1.4
    # the residual actuators' total is the inverse dynamics' own pelvis residual (fed forward) plus the tracking
    from mobilebody.model.inverse_dynamics import model_inverse_dynamics

    own = model_inverse_dynamics(motion, pig, p.body_mass, plates).residuals[start:stop + 1, :3]
    own_rms = np.sqrt(np.mean(np.sum(own ** 2, axis=1))) / weight
    assert m["inverse_dynamics_residual_force_rms_bw"] == pytest.approx(own_rms, rel=0.05)
    total = result.residual_force[:, :3] - result.tracking_residual[:, :3]
    assert np.sqrt(np.mean(np.sum(total ** 2, axis=1))) / weight == pytest.approx(own_rms, rel=0.05)


def test_residual_reduction_lowers_what_the_residual_actuators_supply(set_a):
    """Issue 24: the pelvis trajectory adjusted to the plates first (model.residuals) — the inverse dynamics'
    residual where every load is measured falls under Hicks's force bound, and the simulation's residual
    actuators supply less than without the reduction (0.43 BW RMS on this cycle)."""
    from mobilebody.model.simulate import simulate_walk, simulation_window

    motion, _, _, p, pig, feet, rotation = set_a
    plates = motion.force_plates_at_marker_rate()
    start, stop, _ = simulation_window(motion, plates)
    plain = simulate_walk(motion, pig, p.body_mass, feet, start=start, stop=stop, plates=plates,
                          foot_rotation=rotation, reduce=False).metrics
    reduced = simulate_walk(motion, pig, p.body_mass, feet, start=start, stop=stop, plates=plates,
                            foot_rotation=rotation).metrics
    reduction = reduced["residual_reduction"]
    assert reduction["after"]["force_rms_N"] <= reduction["after"]["hicks_force_bound_N"]
    assert reduction["after"]["force_rms_N"] < 0.5 * reduction["before"]["force_rms_N"]
    assert max(reduction["pelvis_translation_max_mm"]) <= 5.0 + 1e-6
    assert (reduced["inverse_dynamics_residual_force_rms_bw_where_measured"]
            < 0.5 * plain["inverse_dynamics_residual_force_rms_bw_where_measured"])
    assert reduced["residual_force_rms_bw"] < plain["residual_force_rms_bw"]
    assert reduced["pelvis_tracking_rms_m"] < 0.02 and reduced["joint_tracking_rms_deg"] < 6.0
    # the contacts are off in measured swing: no simulated load there (the "no contact in swing")
    assert reduced["L"]["swing_contact_fraction"] == 0.0 and reduced["R"]["swing_contact_fraction"] == 0.0


def test_quiet_standing_balances_body_weight(set_a):
    """Newton's second law on the static trial: contact forces plus the pelvis residual carry the weight."""
    from mobilebody import datasets
    from mobilebody.io import read_c3d
    from mobilebody.model.simulate import simulate_walk
    from mobilebody.validation.pig_study import CASES

    _, static, static_pig, p, _, feet, rotation = set_a
    plates = read_c3d(datasets.path(CASES[1][2])).force_plates_at_marker_rate()
    assert plates is not None
    result = simulate_walk(static, static_pig, p.body_mass, feet, start=20, stop=70, plates=plates,
                           foot_rotation=rotation)
    weight = p.body_mass * 9.81
    late = result.time - result.time[0] > 0.2                              # after the start transient
    vertical = sum(result.contact_normal[s].sum(axis=1) for s in "LR") + result.residual_force[:, 2]
    assert np.mean(vertical[late]) == pytest.approx(weight, rel=0.05)
    # the feet, not the residual, carry it
    assert np.mean(sum(result.contact_normal[s].sum(axis=1) for s in "LR")[late]) > 0.7 * weight


def test_a_penetrating_foot_stops_with_time_and_state(set_a):
    from dataclasses import replace

    from mobilebody.model.simulate import SimulationError, simulate_walk

    motion, _, _, p, pig, feet, rotation = set_a
    sunk = {s: replace(f, hind_circle_z=f.hind_circle_z - 0.08) for s, f in feet.items()}
    with pytest.raises(SimulationError, match=r"stopped at t = \d+\.\d+ s \(frame \d+\).*penetrates"):
        simulate_walk(motion, pig, p.body_mass, sunk, start=107, stop=140, foot_rotation=rotation)
    with pytest.raises(MobileBodyError, match="window"):
        simulate_walk(motion, pig, p.body_mass, feet, start=300, stop=400)


def test_simulate_cli_errors(tmp_path):
    from mobilebody.cli import main
    from mobilebody.datasets import data_dir

    static = data_dir() / "btkdata" / "PiG_Calibration-FlatFoot-Full.c3d"
    assert main(["simulate", str(tmp_path / "missing.c3d"), "--static", str(static), "--out", str(tmp_path)]) == 1
    assert main(["simulate", str(static), "--static", str(static), "--start", "10", "--out", str(tmp_path)]) == 1


def test_the_floor_can_be_laid_where_the_feet_stand(set_a):
    """floor="stance": each foot's floor at the median height of its lower circle in loaded stance — the run
    reports the heights (within a few centimetres of the lab's floor) and simulates; an unknown choice is refused."""
    from mobilebody.model.simulate import simulate_walk, simulation_window

    motion, _, _, p, pig, feet, rotation = set_a
    plates = motion.force_plates_at_marker_rate()
    start, stop, _ = simulation_window(motion, plates)
    m = simulate_walk(motion, pig, p.body_mass, feet, start=start, stop=stop, plates=plates, foot_rotation=rotation,
                      floor="stance").metrics
    assert set(m["floor_height_mm"]) == {"L", "R"}
    assert all(abs(v) < 40.0 for v in m["floor_height_mm"].values())
    assert m["pelvis_tracking_rms_m"] < 0.02
    with pytest.raises(ValueError, match="floor"):
        simulate_walk(motion, pig, p.body_mass, feet, start=start, stop=stop, plates=plates, floor="moon")


def test_the_drive_on_the_step_grid_is_the_interpolated_reference_a_step_ahead():
    """The pre-step reads precomputed rows: at grid time t the reference interpolated at t + step (applied, as
    generalised-α balances the step's end) and at t (recorded), off the grid interpolated directly."""
    from mobilebody.model.simulate import _Reference

    rng = np.random.default_rng(3)
    T = 12
    t = np.arange(T) * 0.01
    q, qd, Q = (rng.normal(size=(T, 24)) for _ in range(3))
    stance = {"L": np.arange(T) % 4 < 2, "R": np.arange(T) % 3 == 0}
    reference = _Reference(q, qd, Q, t - t[2], 2, 10, stance)
    step, steps = 0.0025, 32
    drive = reference.on_grid(step, steps)
    for k in (0, 5, 17, 32):
        applied, now, on = drive.rows(k * step, reference)
        later = reference.at(min(k + 1, steps) * step)
        for x, y, z in zip(applied, now, reference.at(k * step)):
            assert x.shape == y.shape == (26,) and not x[24:].any()
        np.testing.assert_allclose(np.concatenate([now[0][:24], now[2][:24]]),
                                   np.concatenate([reference.at(k * step)[0], reference.at(k * step)[2]]))
        np.testing.assert_allclose(applied[1][:24], later[1])
        assert list(on) == [reference.in_stance(s, k * step) for s in "LR"]
    applied, now, _ = drive.rows(5.5 * step, reference)            # a reduced step: between grid points
    np.testing.assert_allclose(now[0][:24], reference.at(5.5 * step)[0])
    np.testing.assert_allclose(applied[0][:24], reference.at(6.5 * step)[0])


def test_parking_circles_far_above_the_floor_leaves_the_run_unchanged(set_a, monkeypatch):
    """Circles switched off while far above the floor (PARKING_SPEED) give the same run as all circles on."""
    import mobilebody.model.simulate as simulate

    motion, _, _, p, pig, feet, rotation = set_a
    plates = motion.force_plates_at_marker_rate()
    start, _, _ = simulate.simulation_window(motion, plates)

    def run():
        return simulate.simulate_walk(motion, pig, p.body_mass, feet, start=start, stop=start + 30, plates=plates,
                                      foot_rotation=rotation, reduce=False)

    parked = run()
    monkeypatch.setattr(simulate, "PARKING_SPEED", float("inf"))
    on = run()
    np.testing.assert_array_equal(parked.q, on.q)
    for s in "LR":
        np.testing.assert_array_equal(parked.contact_normal[s], on.contact_normal[s])


def test_the_feet_can_be_put_where_the_markers_put_them(set_a):
    """The chain from the pelvis down, with one length per segment, misses the measured ankle centres by
    millimetres; feet_at_measured_poses moves the legs and the pelvis's height until both feet's frames are the
    measured ones (Plug-in-Gait's ankle centres and foot frames: an independent reference)."""
    from mobilebody.model.inverse_dynamics import FOOT_TO_MODEL, lower_body_from_kinematics, model_coordinates
    from mobilebody.model.kinetostatics import FrameState
    from mobilebody.model.lowerbody import leg_coordinates
    from mobilebody.model.simulate import feet_at_measured_poses

    motion, _, _, p, pig, _, _ = set_a
    body = lower_body_from_kinematics(motion, pig, p.body_mass)
    q = model_coordinates(pig)
    placed = feet_at_measured_poses(body, q, pig)
    finite = np.isfinite(q).all(axis=1)
    assert finite.sum() > 200

    def foot_errors(coordinates):
        T, rest = len(coordinates), np.zeros((len(coordinates), 9))
        pelvis = body.pelvis_chain().motion(FrameState.at_rest(T), coordinates[:, :6], rest[:, :6], rest[:, :6])[-1]
        out = []
        for i, side in enumerate("LR"):
            foot = body.leg_chain(i).motion(pelvis, coordinates[:, leg_coordinates(i)], rest, rest)[-1]
            target = pig.frames[f"{side} foot"] @ FOOT_TO_MODEL
            cosine = (np.trace(target @ np.swapaxes(foot.R, 1, 2), axis1=1, axis2=2) - 1.0) / 2.0
            out.append((np.linalg.norm(foot.r - pig.joint_centres[side + "AJC"], axis=1)[finite],
                        np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))[finite]))
        return out

    for (before, _), (after, turn) in zip(foot_errors(q), foot_errors(placed)):
        assert np.median(before) > 2e-3                     # the chain alone misses the ankle centres
        assert after.max() < 1e-4 and turn.max() < 0.01      # placed: within 0.1 mm and 0.01 deg
    assert np.array_equal(placed[finite, 3:6], q[finite, 3:6])            # the pelvis keeps its orientation
    assert np.degrees(np.abs(placed[finite, 6:] - q[finite, 6:]).max()) < 15.0


@pytest.fixture(scope="module")
def stairs():
    """pyCGM's sample walk: a stair descent with a force plate in each of four steps."""
    from mobilebody.datasets import data_dir
    from mobilebody.kinematics import plug_in_gait
    from mobilebody.model.inverse_dynamics import leg_inverse_dynamics
    from mobilebody.model.simulate import identified_feet, neutral_foot_rotation
    from mobilebody.validation.pig_study import CASES, load_case

    motion, static, p = load_case(data_dir(), CASES[0], force_plates=True)
    pig, static_pig = plug_in_gait(motion, p), plug_in_gait(static, p, static=True)
    kinetics = leg_inverse_dynamics(motion, pig, p.body_mass)
    # identified (eq. 25), as `mobilebody simulate` stands on them: the starting geometry floats above the steps
    feet, _ = identified_feet(motion, pig, kinetics, static, static_pig, p.body_mass)
    rotation = {s: neutral_foot_rotation(static, static_pig, s) for s in "LR"}
    return motion, p, pig, feet, rotation


def test_each_stance_stands_on_its_own_step(stairs):
    """plate_floors: in each stance on a plate the floor is that plate's surface; the heel marker's lowest point in
    the stance (an independent measurement) then lies a marker's radius and a heel pad above it, on every step."""
    from mobilebody.model.simulate import plate_floors
    from mobilebody.preprocess.gait import gait_events, stance
    from mobilebody.trial import missing_runs

    motion = stairs[0]
    floors = plate_floors(motion, motion.force_plates_at_marker_rate())
    standing = stance(gait_events(motion), motion.n_frames)
    steps = []
    for i, side in enumerate("LR"):
        heel = motion.marker(side + "HEE")[:, 2]
        for a, length in missing_runs(standing[side]):
            b = a + length
            if np.ptp(floors[a:b, i]) == 0 and floors[a, i] != 0.0:     # a stance on a raised plate
                steps.append(floors[a, i])
                assert 0.01 < np.nanmin(heel[a:b]) - floors[a, i] < 0.08, (side, motion.frames[a])
    assert len(steps) == 3 and np.ptp(steps) > 0.35                    # three raised steps, 0.2 m apart


def test_a_stair_descent_is_simulated_on_its_steps(stairs):
    """On the lab's z = 0 the stair walk's feet never reach a floor and the residual actuators carry the body; on
    the plates' steps the contacts carry it."""
    from mobilebody.model.simulate import simulate_walk, simulation_window

    motion, p, pig, feet, rotation = stairs
    plates = motion.force_plates_at_marker_rate()
    start, stop, _ = simulation_window(motion, plates)
    runs = {floor: simulate_walk(motion, pig, p.body_mass, feet, start=start, stop=stop, plates=plates,
                                 foot_rotation=rotation, floor=floor).metrics for floor in ("lab", "plates")}
    lab, steps = runs["lab"], runs["plates"]
    assert lab["L"]["peak_simulated_bw"] == 0.0 and lab["R"]["peak_simulated_bw"] == 0.0
    assert lab["residual_force_rms_bw_where_measured"] > 0.8
    assert steps["R"]["peak_simulated_bw"] > 0.8 and steps["L"]["peak_simulated_bw"] > 0.8
    assert steps["residual_force_rms_bw_where_measured"] < 0.5 * lab["residual_force_rms_bw_where_measured"]
    assert steps["pelvis_tracking_rms_m"] < 0.5 * lab["pelvis_tracking_rms_m"]
    assert isinstance(steps["floor_height_mm"]["R"], list)             # the right foot steps down in the window


def test_the_printed_summary_names_the_floors_only_off_a_level_walkway():
    from types import SimpleNamespace

    from mobilebody.report.simulation import simulation_lines

    side = {"vertical_grf_rms_N": 100.0, "vertical_grf_rms_bw": 0.2, "compared_fraction": 0.9}
    metrics = {"L": side, "R": side, "pelvis_tracking_rms_m": 0.004, "joint_tracking_rms_deg": 1.0,
               "residual_force_rms_bw": 0.3, "residual_force_rms_bw_where_measured": 0.2,
               "inverse_dynamics_residual_force_rms_bw_where_measured": 0.05, "real_time_factor": 8.0}
    notes = {s: {"identified": True} for s in "LR"}
    level = simulation_lines(SimpleNamespace(metrics={**metrics, "floor_height_mm": {"L": 0.0, "R": 0.0}}), notes)
    stairs = simulation_lines(SimpleNamespace(metrics={**metrics, "floor_height_mm": {"L": [0.0, 388.9],
                                                                                      "R": [583.8, 195.5]}}), notes)
    assert not any("floors" in line for line in level)
    assert "floors (the plates' surfaces, mm): L 0 -> 389; R 584 -> 196" in stairs


def test_the_shear_and_centre_of_pressure_are_the_connectors_own(set_a, monkeypatch):
    """The friction computed after the run from the recorded states equals what Exudyn's rolling-disc connectors
    apply (their ForceLocal output in the pre-step, turned into the lab frame), and the simulated centre of pressure
    stays under the measured foot."""
    import exudyn as exu

    import mobilebody.model.simulate as simulate
    from mobilebody.model.simulate import simulate_walk, simulation_window

    motion, _, _, p, pig, feet, rotation = set_a
    plates = motion.force_plates_at_marker_rate()
    start, stop, _ = simulation_window(motion, plates)
    applied, track = [], simulate._track_step

    def track_and_ask(mbs_, t, model, *args):
        ok = track(mbs_, t, model, *args)
        row = {}
        for side in "LR":
            force = np.zeros(3)
            for c in model.contacts_of[side]:
                if mbs_.GetObjectParameter(c.number, "activeConnector"):
                    local = np.asarray(mbs_.GetObjectOutput(c.number, exu.OutputVariableType.ForceLocal))
                    turn = np.asarray(mbs_.GetObjectOutput(c.number, exu.OutputVariableType.RotationMatrix))
                    force += turn.reshape(3, 3) @ local
            row[side] = force
        applied.append(row)
        return ok

    monkeypatch.setattr(simulate, "_track_step", track_and_ask)
    result = simulate_walk(motion, pig, p.body_mass, feet, start=start, stop=start + 60, plates=plates,
                           foot_rotation=rotation)
    for side in "LR":
        exudyn = np.array([row[side] for row in applied])[:len(result.time)]
        loaded = result.contact_normal[side].sum(axis=1) > 20.0
        if not loaded.any():
            continue
        difference = np.abs(exudyn[loaded, :2] - result.contact_shear[side][loaded])
        assert np.median(difference) < 1e-6 and np.percentile(difference, 95) < 1.0, side
        assert np.abs(result.contact_shear[side][loaded]).max() > 5.0            # there is friction to compare
        cop, measured = result.contact_cop[side], result.cop_measured[side]
        both = np.isfinite(cop).all(axis=1) & np.isfinite(measured).all(axis=1)
        assert both.sum() > 10 and np.median(np.linalg.norm(cop[both] - measured[both], axis=1)) < 0.08


def test_the_stance_feet_do_not_chatter(set_a):
    """The simulated shear along the walk, where the plates measure it, beats zero shear on both feet of btk set A,
    and the friction changes smoothly from step to step (a friction zone too narrow chatters at +-1 BW)."""
    from mobilebody.constants import STANDARD_GRAVITY
    from mobilebody.model.inverse_dynamics import leg_inverse_dynamics
    from mobilebody.model.simulate import identified_feet, simulate_walk, simulation_window

    motion, static, static_pig, p, pig, _, rotation = set_a
    # the identified feet, as `mobilebody simulate` stands on them (the starting geometry hides the chatter)
    feet, _ = identified_feet(motion, pig, leg_inverse_dynamics(motion, pig, p.body_mass), static, static_pig,
                              p.body_mass)
    plates = motion.force_plates_at_marker_rate()
    start, stop, _ = simulation_window(motion, plates)
    result = simulate_walk(motion, pig, p.body_mass, feet, start=start, stop=stop, plates=plates,
                           foot_rotation=rotation)
    weight = p.body_mass * STANDARD_GRAVITY
    for side in "LR":
        m = result.metrics[side]
        assert m["ap_shear_rms_bw"] < m["ap_shear_zero_rms_bw"], side
        steps = np.diff(result.contact_shear[side], axis=0)
        assert np.sqrt(np.mean(steps ** 2)) < 0.05 * weight, side
