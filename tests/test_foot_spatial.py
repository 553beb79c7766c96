"""The elastic foot in 3-D (medial and lateral circles) and eq. 25 over the six pose values: the sagittal element
as its special case, analytic balance, and identification on known truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_foot import _stance

from mobilebody.model import foot_spatial as fs
from mobilebody.model.foot import ElasticFoot, StanceData, static_equilibrium


def _spatial_loads(m=30, roll_moment=0.0):
    ankle_x, force, moment, guess, cop = _stance(m=m)
    force3 = np.column_stack([force[:, 0], np.zeros(m), force[:, 1]])
    moment3 = np.column_stack([np.full(m, roll_moment), moment, np.zeros(m)])
    guess4 = np.column_stack([guess[:, 0], np.zeros(m), guess[:, 1], guess[:, 2]])
    return ankle_x, force3, moment3, guess4, cop


def test_a_load_in_the_foots_plane_gives_the_sagittal_equilibrium():
    """Second implementation: with the loads in the foot's plane the 3-D element (each circle split in two, half
    the stiffness each) rests as the sagittal one, unrolled."""
    foot = ElasticFoot()
    ankle_x, force, moment, guess, _ = _stance(m=30)
    planar = static_equilibrium(foot, ankle_x, force, moment, guess)
    _, force3, moment3, guess4, _ = _spatial_loads()
    spatial = fs.static_equilibrium(foot, np.column_stack([ankle_x, 0 * ankle_x]), 0 * ankle_x, force3, moment3,
                                    guess4)
    np.testing.assert_allclose(spatial[:, [0, 2, 3]], planar, atol=1e-9)        # measured 6e-17
    np.testing.assert_allclose(spatial[:, 1], 0.0, atol=1e-9)


@pytest.mark.parametrize("yaw", [0.0, 0.7])
def test_the_normal_forces_centre_is_the_centre_of_pressure(yaw):
    """Without friction and segment weights, the contacts' normal forces carry the vertical load with their centre
    at the COP the ankle wrench implies, in both horizontal directions, whatever the held heading."""
    foot = ElasticFoot(hind_mass=0.0, fore_mass=0.0)
    _, force, _, guess, cop = _spatial_loads()
    m = len(cop)
    force[:, 0] = 0.0
    lateral = 0.004 * np.cos(np.linspace(0, 3, m))
    at = np.column_stack([cop, lateral])
    c, s = np.cos(yaw), np.sin(yaw)
    at = at @ np.array([[c, s], [-s, c]])           # the COP turned with the foot's heading
    moment = np.column_stack([at[:, 1] * force[:, 2], -at[:, 0] * force[:, 2], np.zeros(m)])
    pose = fs.static_equilibrium(foot, np.zeros((m, 2)), np.full(m, yaw), force, moment, guess)
    R = fs.bryant_xyz(np.column_stack([pose[:, 1], pose[:, 2], np.full(m, yaw)]))
    geo = fs.circles(foot, np.column_stack([np.zeros((m, 2)), pose[:, 0]]), R, pose[:, 3])
    normal, points = fs.contact_forces(foot, R, geo["centres"])
    total = sum(normal)
    centre = sum(n[:, None] * p for n, p in zip(normal, points)) / total[:, None]
    np.testing.assert_allclose(total, -force[:, 2], rtol=1e-9)
    np.testing.assert_allclose(centre[:, :2], at, atol=1e-9)


def test_bryant_angles_invert_the_rotation():
    angles = np.random.default_rng(1).uniform(-1.2, 1.2, (50, 3))
    np.testing.assert_allclose(fs.bryant_angles(fs.bryant_xyz(angles)), angles, atol=1e-12)
    a = np.array([[0.3, 0.0, 0.0]])
    np.testing.assert_allclose(fs.bryant_xyz(a)[0, 1:, 1:], [[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3),
                                                                                             np.cos(0.3)]])


def _stance_of(truth: ElasticFoot, m=24, roll_moment=3.0):
    """A stance whose measured pose is the truth's equilibrium (known synthetic truth)."""
    ankle_x, force, moment, guess, cop = _spatial_loads(m, roll_moment)
    moment[:, 0] = roll_moment * np.sin(np.linspace(0.3, 2.8, m))
    yaw = np.full(m, 0.1)
    ankle_xy = np.column_stack([ankle_x, np.zeros(m)])
    pose = fs.static_equilibrium(truth, ankle_xy, yaw, force, moment, guess)
    measured = np.column_stack([ankle_xy, pose[:, :3], yaw])
    sagittal = StanceData("R", np.arange(m), ankle_x, pose[:, 0], pose[:, 2], force[:, [0, 2]], moment[:, 1], cop,
                          0.08)
    return fs.SpatialStance(sagittal, np.array([1.0, 0.0, 0.0]), measured, force, moment,
                            np.column_stack([cop, np.zeros(m), np.zeros(m)])), pose


def test_identification_recovers_the_true_design_vector_in_3d():
    truth = ElasticFoot(fore_circle_y=-0.004, hind_circle_y=0.003, fore_half_width=0.028, hind_half_width=0.014)
    stance, pose = _stance_of(truth)
    assert np.ptp(pose[:, 1]) > np.radians(0.05)            # the roll moment rolls the foot
    names = ("fore_circle_x", "hind_circle_x", "joint_x", "fore_half_width", "fore_circle_y", "hind_circle_y")
    start = truth.with_design(truth.design(names) + np.array([0.01, -0.006, 0.008, -0.004, 0.004, -0.003]), names)
    fit = fs.identify_spatial(stance, start, names=names)
    np.testing.assert_allclose(fit.foot.design(names), truth.design(names), atol=5e-4)
    assert fit.pose_rms["pitch"] < 1e-4 and fit.pose_rms["ankle_z"] < 1e-5
    assert set(fit.pose_rms) == set(fs.POSE_VALUES) and fit.held == ("ankle_x", "ankle_y", "yaw")
    assert np.isfinite(fit.std).all()


def test_a_prior_the_stance_cannot_check_is_reported_as_not_identified():
    """The fore pair's half width on a stance loaded only in the foot's plane: the prior alone holds it; a loose
    prior on the hind circle's position is narrowed by the stance."""
    truth = ElasticFoot()
    stance, _ = _stance_of(truth, roll_moment=0.0)
    prior = fs.FootPrior({"fore_half_width": (0.03, 0.002), "hind_x": (truth.hind_circle_x, 0.02)},
                         truth.hind_radius, truth.fore_radius, "test")
    fit = fs.identify_spatial(stance, truth, prior, names=("hind_circle_x", "fore_half_width"))
    assert any(u.startswith("fore_half_width") for u in fit.undetermined), fit.undetermined
    assert not any(u.startswith("hind_x") for u in fit.undetermined), fit.undetermined
    assert abs(fit.foot.fore_half_width - 0.03) < 1e-3


def test_cli_identifies_a_real_foot_in_3d_against_the_constant_baseline(tmp_path, capsys):
    """btk set A's right foot through the MobileBody model: all six pose values in foot_parameters.json, and the
    simulated roll and pitch closer to the measurement than their stance means are (what a constant scores)."""
    import json

    from conftest import DATA

    from mobilebody.cli import main

    assert main(["foot", str(DATA / "btkdata/PiG_Motion-FlatFoot-Full.c3d"), "--static",
                 str(DATA / "btkdata/PiG_Calibration-FlatFoot-Full.c3d"), "--marker-diameter", "16", "--flat-foot",
                 "both", "--side", "R", "--out", str(tmp_path)]) == 0
    spatial = json.loads((tmp_path / "foot_parameters.json").read_text())["R"]["spatial"]
    assert set(spatial["pose_rms"]) == set(fs.POSE_VALUES)
    assert all(spatial["pose_rms"][k] == 0.0 for k in spatial["held"])
    table = np.genfromtxt(tmp_path / "foot_stance.csv", delimiter=",", names=True)
    for name, simulated_rms in (("roll", spatial["pose_rms"]["roll"]), ("pitch", spatial["pose_rms"]["pitch"])):
        measured = table[f"{name}_measured_3d_deg"]
        np.testing.assert_allclose(np.sqrt(np.nanmean((table[f"{name}_simulated_3d_deg"] - measured) ** 2)),
                                   simulated_rms, rtol=1e-6)
        # measured: roll 1.32° against a constant's 3.16°, pitch 3.01° against 9.55°
        assert simulated_rms < 0.6 * np.std(measured), name
    assert spatial["pose_rms"]["pitch"] < 5.0                     # the paper's tolerance
    assert "in 3-D, eq. 25's six pose values" in capsys.readouterr().out


def test_the_mri_prior_is_frame_free_and_names_what_is_missing():
    """The prior from the foot's landmarks: the triangle of ankle centre, heel circle and first metatarsal circle,
    the same in any pose of the scan; and equal to the element's quantities on a foot built from it."""
    from mobilebody.errors import MobileBodyError
    from mobilebody.mri.foot import foot_prior
    from mobilebody.mri.landmarks import BoneLandmarks, Landmark

    truth = ElasticFoot(fore_circle_y=0.01, fore_half_width=0.025, hind_circle_y=0.004, hind_radius=0.016,
                        fore_radius=0.011)
    points = {"ankle_centre": np.zeros(3), "hindfoot_contact_circle": fs._hind_centre(truth),
              "forefoot_medial_contact_circle": fs._fore_centre(truth, +1)}
    axis = np.array([0.05, 1.0, 0.15]) / np.linalg.norm([0.05, 1.0, 0.15])      # inclined, pointing left
    lateral = -axis                                                              # a right foot's bone frame z
    forward = np.cross(lateral, [0.0, 0.0, 1.0]) * -1.0
    bone_frame = np.column_stack([forward / np.linalg.norm(forward), np.cross(lateral, forward) /
                                  np.linalg.norm(forward), lateral])
    rng = np.random.default_rng(4)
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    offset = rng.normal(size=3)
    priors, frameless = [], []
    for rotation, shift in ((np.eye(3), np.zeros(3)), (R, offset)):
        marks = {name: Landmark("point", rotation @ value + shift, 0.001) for name, value in points.items()}
        marks["hindfoot_contact"] = marks["hindfoot_contact_circle"]
        marks["forefoot_medial_contact"] = marks["forefoot_medial_contact_circle"]
        marks["hindfoot_contact_radius"] = Landmark("length", np.array(0.016), 0.001)
        marks["forefoot_medial_contact_radius"] = Landmark("length", np.array(0.011), 0.001)
        priors.append(replace(foot_prior(BoneLandmarks("foot", marks, rotation @ bone_frame), "R"),
                              ankle_axis=tuple(axis)))
        frameless.append(foot_prior(BoneLandmarks("foot", marks), "R"))
    assert frameless[0].quantities.keys() == {"hind_distance", "fore_left_distance", "hind_fore_left_span",
                                              "hind_radius", "fore_radius"}
    assert priors[0].quantities.keys() == frameless[0].quantities.keys() | {"hind_across", "hind_fore_left_heading"}
    for name, (value, sd) in priors[0].quantities.items():
        assert value == pytest.approx(priors[1].quantities[name][0], abs=1e-12)
        assert value == pytest.approx(priors[0].value(name, truth), abs=1e-12)
    assert np.abs(priors[0].residuals(truth)).max() < 1e-9
    assert (priors[0].hind_radius, priors[0].fore_radius) == (0.016, 0.011)
    with pytest.raises(MobileBodyError, match="forefoot_medial_contact"):
        foot_prior(BoneLandmarks("foot", {"ankle_centre": marks["ankle_centre"],
                                          "hindfoot_contact": marks["hindfoot_contact"]}), "R", "scan.npz")


def test_cli_foot_mri_that_is_missing_is_named_before_any_work(tmp_path, capsys):
    from conftest import DATA

    from mobilebody.cli import main

    missing = tmp_path / "no_scan.npz"
    assert main(["foot", str(DATA / "btkdata/PiG_Motion-FlatFoot-Full.c3d"), "--static",
                 str(DATA / "btkdata/PiG_Calibration-FlatFoot-Full.c3d"), "--foot-mri", str(missing), "--out",
                 str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "no_scan.npz" in err and "not found" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_the_mri_prior_brings_the_identified_circles_to_the_bones():
    """Issue 31, on known truth (phantom seed 3's bones as the element's circles, 1 mm / 1° noise on the pose):
    eq. 25 with the MRI's foot geometry (landmarks on the bones' surfaces) puts the heel and first metatarsal
    circles within 3 mm of the truth.  The baseline is the prior alone (its triangle standing on the static's
    floor, :func:`initial_spatial_foot`); eq. 25 without the prior misses by 6–42 mm (README)."""
    from mobilebody.mri.foot import foot_prior
    from mobilebody.synthetic.foot import phantom_foot_stance

    case = phantom_foot_stance(3)
    stance, prior = case.stance, foot_prior(case.landmarks, "R")
    alone = case.circle_errors(fs.initial_spatial_foot(stance, 60.0, prior.standing(stance.sagittal.neutral_height,
                                                                                     stance.ankle_axis)))
    fused = fs.identify_spatial_stance(stance, 60.0, prior)
    with_prior = case.circle_errors(fused.foot)
    assert max(with_prior) < 0.003 and all(f < a + 0.0005 for f, a in zip(with_prior, alone)), (with_prior, alone)
    assert fused.pose_rms["pitch"] < np.radians(2.0) and fused.pose_rms["ankle_z"] < 0.002
