"""Inverse dynamics with force plates against Vicon Nexus's stored kinetics and against synthetic truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_pig import CASES, _run

from mobilebody.errors import MobileBodyError
from mobilebody.kinematics import PigParameters, calibrate, plug_in_gait
from mobilebody.model.inverse_dynamics import assign_plates, leg_inverse_dynamics
from mobilebody.synthetic.lab import generate

VICON_CASES = [c for c in CASES if c[0] in ("btk-A", "btk-B-FF")]


@pytest.fixture(scope="module", params=VICON_CASES, ids=[c[0] for c in VICON_CASES])
def vicon_kinetics(request):
    trial, pig, parameters = _run(request.param)
    return trial, leg_inverse_dynamics(trial, pig, parameters.body_mass)


def _stance_rms(trial, kinetics, name):
    ours = kinetics.vicon_outputs()[name] * (1000.0 if name.endswith("Moment") else 1.0)   # Vicon's N·mm/kg
    reference = trial.outputs[name]
    stance = kinetics.grf[name[0]][:, 2] > 20.0
    both = stance & np.isfinite(ours).all(axis=1) & np.isfinite(reference).all(axis=1)
    assert both.sum() > 40, name
    return np.sqrt(np.mean((ours[both] - reference[both]) ** 2, axis=0))


@pytest.mark.parametrize("joint", ["Hip", "Knee", "Ankle"])
@pytest.mark.parametrize("side", "LR")
def test_moments_match_vicon_over_stance(vicon_kinetics, side, joint):
    trial, kinetics = vicon_kinetics
    sagittal, frontal, transverse = _stance_rms(trial, kinetics, f"{side}{joint}Moment")
    assert sagittal < 100.0            # issue 7: 0.1 N·m/kg; measured 9–59 N·mm/kg
    assert frontal < 40.0 and transverse < 25.0


@pytest.mark.parametrize("joint", ["Hip", "Knee", "Ankle"])
@pytest.mark.parametrize("side", "LR")
def test_forces_and_powers_match_vicon(vicon_kinetics, side, joint):
    trial, kinetics = vicon_kinetics
    assert (_stance_rms(trial, kinetics, f"{side}{joint}Force") < 0.08).all()          # N/kg
    assert _stance_rms(trial, kinetics, f"{side}{joint}Power")[2] < 0.2                 # W/kg


def test_ground_reactions_assigned_as_vicon_did(vicon_kinetics):
    trial, kinetics = vicon_kinetics
    mass = trial.subject["Bodymass"]
    for side in "LR":
        reference = trial.outputs[f"{side}GroundReactionForce"]       # labelled N, stored per kg
        both = np.isfinite(reference).all(axis=1)
        error = kinetics.grf[side][both] / mass - reference[both]
        rms = np.sqrt(np.mean(error ** 2, axis=0))
        assert (rms < 0.1).all(), (side, rms)          # N/kg (1 % of body weight; measured 0.01–0.06)


def test_straddling_foot_is_reported_and_summed():
    session = generate(seed=2, strides=3)
    plates = session.walk.force_plates_at_marker_rate()
    doubled = replace(plates, **{name: np.concatenate([getattr(plates, name)] * 2, axis=1)
                                 for name in ("force", "moment", "cop", "free_moment")},
                      **{name: np.concatenate([getattr(plates, name)] * 2, axis=0)
                         for name in ("corners", "centre", "rotation", "origin")},
                      types=plates.types * 2)
    single, _, _ = assign_plates(session.walk, plates)
    both, cops, report = assign_plates(session.walk, doubled)
    assert any("two plates" in line for line in report)
    np.testing.assert_allclose(both["force"]["R"], 2 * single["force"]["R"])
    assert np.nanmax(np.abs(cops["R"][:, :2] - assign_plates(session.walk, plates)[1]["R"][:, :2])) < 1e-9


def test_joint_moments_against_synthetic_truth():
    """Zero soft-tissue artefact: what remains is Plug-in-Gait's joint-centre and Dempster mass-model error."""
    session = generate(seed=1, sta_scale=0.0, strides=3)
    calibrated = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    pig = plug_in_gait(session.walk, calibrated)
    mass = session.walk.subject["Bodymass"]
    kinetics = leg_inverse_dynamics(session.walk, pig, mass)
    for side in "LR":
        stance = kinetics.grf[side][:, 2] > 20.0
        for joint, bone in (("Ankle", "foot"), ("Knee", "tibia"), ("Hip", "femur")):
            error = kinetics.moments[side + joint] - session.truth[side + joint + "Moment"]
            local = np.einsum("tji,tj->ti", pig.frames[f"{side} {bone}"], error)[stance] / mass
            sagittal_rms = np.sqrt(np.mean(local[:, 1] ** 2))
            assert sagittal_rms < {"Ankle": 0.05, "Knee": 0.12, "Hip": 0.35}[joint], (side, joint, sagittal_rms)


def test_no_plates_is_a_clear_error():
    session = generate(seed=2, strides=2)
    trial = replace(session.walk, force_plates=None)
    calibrated = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    with pytest.raises(MobileBodyError, match="no force plates"):
        leg_inverse_dynamics(trial, plug_in_gait(trial, calibrated), 70.0)


def test_cli_writes_vicon_kinetics(tmp_path):
    from conftest import DATA

    from mobilebody.cli import main
    from mobilebody.io import read_c3d

    motion = DATA / "btkdata/PiG_Motion-FlatFoot-Full.c3d"
    code = main(["kinematics", str(motion), "--static", str(DATA / "btkdata/PiG_Calibration-FlatFoot-Full.c3d"),
                 "--marker-diameter", "16", "--flat-foot", "both", "--out", str(tmp_path)])
    assert code == 0
    written = read_c3d(tmp_path / "outputs.c3d", force_plates=False)
    for side in "LR":
        ours, vicon = written.outputs[f"{side}KneeMoment"], written.outputs[f"{side}KneeMoment_input"]
        loaded = np.abs(written.outputs[f"{side}GroundReactionForce"][:, 2]) > 0.5      # N/kg
        both = loaded & np.isfinite(ours).all(axis=1) & np.isfinite(vicon).all(axis=1)
        assert both.sum() > 40
        assert np.sqrt(np.mean((ours[both, 0] - vicon[both, 0]) ** 2)) < 100.0          # N·mm/kg
    assert (tmp_path / "kinetics.csv").read_text().startswith("frame,time,LAnkleMoment_X")


@pytest.fixture(scope="module")
def set_a_model():
    from mobilebody.model.inverse_dynamics import model_inverse_dynamics

    trial, pig, parameters = _run(VICON_CASES[0])
    mass = parameters.body_mass
    return trial, pig, mass, model_inverse_dynamics(trial, pig, mass), leg_inverse_dynamics(trial, pig, mass)


def test_identified_model_reproduces_measured_orientations(set_a_model):
    from mobilebody.model.inverse_dynamics import FOOT_TO_MODEL
    from mobilebody.model.kinetostatics import FrameState

    trial, pig, _, dynamics, _ = set_a_model
    body, q, qd, qdd = dynamics.body, dynamics.q, dynamics.qd, dynamics.qdd
    pelvis = body.pelvis_chain().motion(FrameState.at_rest(len(q)), q[:, :6], qd[:, :6], qdd[:, :6])[-1]
    np.testing.assert_allclose(pelvis.R, pig.frames["pelvis"], atol=1e-12)
    for i, side in enumerate("LR"):
        cols = slice(6 + 9 * i, 15 + 9 * i)
        states = body.leg_chain(i).motion(pelvis, q[:, cols], qd[:, cols], qdd[:, cols])
        np.testing.assert_allclose(states[-1].R, pig.frames[f"{side} foot"] @ FOOT_TO_MODEL, atol=1e-12)
        # a rigid model of the mean segment lengths: the ankle lands within a few centimetres of PiG's
        assert np.linalg.norm(states[-1].r - pig.joint_centres[side + "AJC"], axis=1).max() < 0.03


def test_model_joint_torques_equal_newton_euler(set_a_model):
    """Eq. 24 residuals of the identified 24-DOF model against the segment-wise Newton–Euler pass (same masses)."""
    _, pig, mass, dynamics, kinetics = set_a_model
    for side in "LR":
        stance = kinetics.grf[side][:, 2] > 20.0
        for joint, parent in (("hip", "pelvis"), ("knee", f"{side} femur"), ("ankle", f"{side} tibia")):
            newton_euler = np.einsum("ti,ti->t", kinetics.moments[side + joint.capitalize()],
                                     pig.frames[parent][:, :, 1])     # about the first (flexion) Bryant axis
            difference = (dynamics[f"{side}_{joint}_ry"] - newton_euler)[stance] / mass
            assert np.sqrt(np.mean(difference ** 2)) < 0.06, (side, joint)      # N·m/kg; measured 0.010–0.039


def test_de_leva_masses_change_moments_by_a_few_percent(set_a_model):
    from mobilebody.model.inverse_dynamics import model_inverse_dynamics

    trial, pig, mass, dempster, kinetics = set_a_model
    de_leva = model_inverse_dynamics(trial, pig, mass, masses="deleva_male")
    assert de_leva.body.thigh[0].mass == pytest.approx(0.1416 * mass)
    stance = kinetics.grf["L"][:, 2] > 20.0
    a, b = dempster["L_hip_ry"][stance], de_leva["L_hip_ry"][stance]
    relative = np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(a ** 2))
    assert 0.003 < relative < 0.25
    with pytest.raises(ValueError, match="masses"):
        model_inverse_dynamics(trial, pig, mass, masses="unknown")


def test_free_joint_residuals_small_in_single_support_on_a_plate(set_a_model):
    """With the whole weight on a plate, the pelvis free joint only carries what the rigid head-arms-trunk
    approximation misses (without the plate it would carry the full 9.8 N/kg)."""
    from mobilebody.preprocess.gait import gait_events

    trial, _, mass, dynamics, kinetics = set_a_model
    events = gait_events(trial)
    checked = 0
    for side, other in (("L", "R"), ("R", "L")):
        swing = np.zeros(trial.n_frames, bool)
        for off in events.offs[other]:
            strikes = events.strikes[other][events.strikes[other] > off]
            if strikes.size:
                swing[off + 2:strikes[0] - 2] = True
        single = swing & (kinetics.grf[side][:, 2] > 20.0)
        if single.sum() < 20:
            continue
        checked += 1
        vertical = np.sqrt(np.mean(dynamics["pelvis_tz"][single] ** 2)) / mass
        assert vertical < 1.5, (side, vertical)          # N/kg; measured 0.6–0.9
    assert checked == 2


def test_inverse_dynamics_on_true_bones_recovers_true_moments():
    """Fed the true bone poses, the Newton–Euler pass recovers the lab's true joint moments; what remains is
    the foot's mass model (Dempster CoM half way to the toe vs the synthetic foot's own)."""
    from types import SimpleNamespace

    session = generate(seed=1, sta_scale=0.0, strides=3)
    truth = session.truth
    frames = {"pelvis": truth["R_pelvis"]}
    for side in "LR":
        for bone in ("femur", "tibia", "foot"):
            frames[f"{side} {bone}"] = truth[f"R_{bone}_{side}"]
    bones = SimpleNamespace(frames=frames, joint_centres={s + j: truth[s + j] for s in "LR" for j in ("HJC", "KJC",
                                                                                                       "AJC")})
    mass = session.walk.subject["Bodymass"]
    kinetics = leg_inverse_dynamics(session.walk, bones, mass)
    for side in "LR":
        stance = kinetics.grf[side][:, 2] > 20.0
        for joint in ("Ankle", "Knee", "Hip"):
            error = (kinetics.moments[side + joint] - truth[side + joint + "Moment"])[stance] / mass
            assert np.sqrt(np.mean(error ** 2, axis=0)).max() < 0.04, (side, joint)     # N·m/kg; measured ≤ 0.023


@pytest.mark.exudyn
def test_identified_model_equals_exudyn_on_measured_frames(set_a_model):
    """The subject's own (asymmetric) 24-DOF model as an Exudyn KinematicTree: the same eq. 24 residuals."""
    from mobilebody.model.kinetostatics import Wrench
    from mobilebody.model.lowerbody import ExudynLowerBody, kinetostatic_inverse_dynamics

    _, _, _, dynamics, kinetics = set_a_model
    frames = np.flatnonzero(np.isfinite(dynamics.qdd).all(axis=1) & (kinetics.grf["R"][:, 2] > 20.0))[::10][:8]
    q, qd, qdd = dynamics.q[frames], dynamics.qd[frames], dynamics.qdd[frames]
    rng = np.random.default_rng(11)
    loads = {i: Wrench(rng.normal(scale=300, size=(len(frames), 3)), rng.normal(scale=20, size=(len(frames), 3)))
             for i in (0, 1)}
    ours = kinetostatic_inverse_dynamics(dynamics.body, q, qd, qdd, loads)
    theirs = ExudynLowerBody(dynamics.body).inverse_dynamics(q, qd, qdd, loads)
    np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-9 * np.abs(theirs).max())
