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
