"""The MobileBody foot-up model: exact geometry, the centre transformation technique, synthetic accuracy."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import least_squares, minimize

from mobilebody.cli import main
from mobilebody.kinematics import PigParameters, calibrate, plug_in_gait
from mobilebody.kinematics.footup import (centre_transformation, chain_knee_centre, foot_ankle_centre, footup,
                                         knee_ankle_axis)
from mobilebody.kinematics.frames import rot_x, rot_y, rot_z, rotation_angle
from mobilebody.kinematics.pig import clinical_to_rotation
from mobilebody.synthetic import generate

EXACT = dict(sta_scale=0.0, noise=0.0, exact_landmarks=True, hip_error=False, oblique_ankle=False, subtalar=False,
             secondary_knee=False)


def _angle_between(Ra, Rb):
    return np.degrees(rotation_angle(Ra, Rb))


def test_axis_and_joint_centres_exact_on_a_hinge_leg():
    """Knee and ankle revolute about parallel axes, heel–toe normal to them, markers on the axes (the paper's
    assumptions): eqs. 26–28 recover the true axis and joint centres."""
    session = generate(4, strides=2, **EXACT)
    walk, truth, subject = session.walk, session.truth, session.subject
    for i, side in enumerate("LR"):
        d_knee = subject.knee_width[i] / 2 + subject.marker_radius
        d_ankle = subject.ankle_width[i] / 2 + subject.marker_radius
        u, knee, ankle, singular = knee_ankle_axis(walk.marker(side + "KNE"), walk.marker(side + "ANK"),
                                                   walk.marker(side + "HEE"), walk.marker(side + "TOE"),
                                                   d_knee, d_ankle, side)
        assert not singular.any()
        np.testing.assert_allclose(knee, truth[side + "KJC"], atol=1e-9)
        np.testing.assert_allclose(ankle, truth[side + "AJC"], atol=1e-9)
        lateral = (1 if side == "L" else -1) * truth[f"R_tibia_{side}"][..., 1]
        np.testing.assert_allclose(u, lateral, atol=1e-9)


def test_chain_knee_centre_exact_on_a_hinge_leg():
    """The closed chain's knee: at the true lengths from the true hip and ankle centres, in the knee plane, it is the
    true knee centre, also when the marker estimate it starts from is off by 2 cm in the plane (the nearer of the
    two intersections is taken)."""
    session = generate(4, strides=2, **EXACT)
    truth = session.truth
    for side in "LR":
        hip, knee, ankle = truth[side + "HJC"], truth[side + "KJC"], truth[side + "AJC"]
        axis = truth[f"R_tibia_{side}"][..., 1]
        femur_length = float(np.linalg.norm(hip - knee, axis=1).mean())
        tibia_length = float(np.linalg.norm(knee - ankle, axis=1).mean())
        shifted = knee + 0.02 * truth[f"R_tibia_{side}"][..., 0]
        for start in (knee, shifted):
            np.testing.assert_allclose(chain_knee_centre(hip, start, ankle, axis, femur_length, tibia_length), knee,
                                       atol=1e-6)


def test_foot_ankle_centre_exact_on_a_rigid_foot():
    """A rigid foot turning about the ankle axis carries the ankle centre: rebuilt from the heel and toe markers and
    the axis, a noisy estimate's median position is the true centre on every frame."""
    session = generate(4, strides=2, **EXACT)
    truth, walk = session.truth, session.walk
    rng = np.random.default_rng(1)
    for side in "LR":
        ankle = truth[side + "AJC"]
        noisy = ankle + rng.normal(scale=0.004, size=ankle.shape)
        axis = truth[f"R_tibia_{side}"][..., 1]
        every = np.ones(len(ankle), bool)
        carried = foot_ankle_centre(walk.marker(side + "HEE"), walk.marker(side + "TOE"), axis, noisy, every)
        assert np.max(np.linalg.norm(carried - ankle, axis=1)) < 0.001
        assert np.sqrt(np.mean(np.sum((noisy - ankle) ** 2, axis=1))) > 0.006


def test_centre_transformation_closed_form():
    rng = np.random.default_rng(0)
    T = 300
    R_pelvis = rot_z(rng.normal(0, 0.1, T)) @ rot_y(rng.normal(0, 0.1, T))
    origin = rng.normal(0, 0.05, (T, 3))
    hip_pelvis = np.array([-0.05, 0.09, -0.08])
    R_pf = rot_y(np.radians(25) * np.sin(np.linspace(0, 6, T))) @ rot_x(np.radians(5) * np.cos(np.linspace(0, 6, T)))
    hip_femur = np.array([0.01, 0.42, 0.0])
    femur_R = R_pelvis @ R_pf
    femur_origin = origin + np.einsum("tij,j->ti", R_pelvis, hip_pelvis) - np.einsum("tij,j->ti", femur_R, hip_femur)
    x, centroid, scatter = centre_transformation(R_pelvis, origin, femur_R, femur_origin)
    np.testing.assert_allclose(x, hip_femur[:2], atol=1e-9)       # the femur-fixed point that does not move
    np.testing.assert_allclose(centroid, hip_pelvis, atol=1e-9)
    assert scatter < 1e-9
    # with noise: the closed form equals a numerical minimisation of eq. 32
    noisy = femur_origin + rng.normal(0, 0.004, femur_origin.shape)
    x, _, _ = centre_transformation(R_pelvis, origin, femur_R, noisy)
    Rpf = np.swapaxes(R_pelvis, 1, 2) @ femur_R
    r = np.einsum("tji,tj->ti", R_pelvis, noisy - origin)

    def scatter_of(x2):
        points = r + Rpf[:, :, :2] @ x2
        return np.sum((points - points.mean(axis=0)) ** 2)

    best = minimize(scatter_of, np.zeros(2), method="BFGS", options={"gtol": 1e-12}).x
    np.testing.assert_allclose(x, best, atol=1e-6)


def test_better_than_plug_in_gait_on_synthetic_truth():
    """Issue criteria on 5 seeded subjects at STA scale 1 (means over 10 legs)."""
    pig_err, fu_err, marker_knee_err, tibia, hip = [], [], [], [], []
    for seed in range(5):
        session = generate(seed, strides=4)
        p = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
        pig = plug_in_gait(session.walk, p)
        fu = footup(session.walk, p, static=session.static)
        marker_knee = footup(session.walk, p, static=session.static, fuse_knee=False, fuse_ankle=False)
        for side in "LR":
            truth = session.truth[f"angle_{side}KneeAngles"]
            marker_knee_err.append(np.sqrt(np.mean((marker_knee.angles[side + "KneeAngles"][:, 0] - truth[:, 0]) ** 2)))
            pig_err.append(np.sqrt(np.mean((pig.angles[side + "KneeAngles"] - truth) ** 2, axis=0)))
            fu_err.append(np.sqrt(np.mean((fu.angles[side + "KneeAngles"] - truth) ** 2, axis=0)))
            true_tibia = session.truth[f"R_tibia_{side}"]
            tibia.append((np.sqrt(np.mean(_angle_between(pig.frames[f"{side} tibia"], true_tibia) ** 2)),
                          np.sqrt(np.mean(_angle_between(fu.frames[f"{side} tibia"], true_tibia) ** 2))))
            hip.append((np.mean(np.linalg.norm(pig.joint_centres[side + "HJC"] - session.truth[side + "HJC"], axis=1)),
                        np.mean(np.linalg.norm(fu.joint_centres[side + "HJC"] - session.truth[side + "HJC"], axis=1))))
    pig_err, fu_err = np.degrees(np.mean(pig_err, axis=0)), np.degrees(np.mean(fu_err, axis=0))
    assert fu_err[1] <= 0.6 * pig_err[1] and fu_err[2] <= 0.6 * pig_err[2], (pig_err, fu_err)
    assert fu_err[0] <= pig_err[0] + 0.5, (pig_err, fu_err)
    # knee and ankle centres fused with the closed chain's and the foot's beat the lateral markers' alone
    assert fu_err[0] < np.degrees(np.mean(marker_knee_err)) - 0.1, (fu_err, np.degrees(np.mean(marker_knee_err)))
    tibia, hip = np.mean(tibia, axis=0), np.mean(hip, axis=0)
    assert tibia[1] < tibia[0] and hip[1] < hip[0], (tibia, hip)


def test_singular_and_missing_foot_frames_are_flagged():
    session = generate(2, strides=3)
    walk = session.walk
    markers = walk.markers.copy()
    toe, heel = walk.labels.index("LTOE"), walk.labels.index("LHEE")
    knee, ankle = walk.labels.index("LKNE"), walk.labels.index("LANK")
    markers[40:45, toe] = markers[40:45, heel] + (markers[40:45, knee] - markers[40:45, ankle])   # heel-toe ∥ tibia
    markers[80:90, toe] = np.nan
    from dataclasses import replace
    trial = replace(walk, markers=markers)
    p = calibrate(session.static, PigParameters.from_subject(walk.subject))
    result = footup(trial, p)
    assert set(range(41, 46)) <= set(result.flags["L_singular_frames"])
    missing = set(result.flags["L_frames_without_output"])
    assert set(range(41, 46)) | set(range(81, 91)) <= missing
    assert np.isnan(result.angles["LKneeAngles"][80:90]).all()
    assert np.isfinite(result.angles["LKneeAngles"][100:200]).all()


def test_cli_model_mobilebody(tmp_path, capsys):
    assert main(["synth", "--seed", "1", "--out", str(tmp_path), "--strides", "3", "--no-mri"]) == 0
    capsys.readouterr()
    assert main(["kinematics", str(tmp_path / "walk.c3d"), "--static", str(tmp_path / "static.c3d"), "--model",
                 "mobilebody", "--out", str(tmp_path / "mb")]) == 0
    printed = capsys.readouterr().out
    model = json.loads((tmp_path / "mb/model.json").read_text())
    for key in ("LHJC_pelvis", "LHJC_femur", "Lfemur_length_m", "Lclosure_out_of_plane_rms_m", "frame_residuals",
                "Lknee_centre_sd_m", "Ltibia_length_rms_m"):
        assert key in model
    for side in "LR":
        assert f"{side} hip centre: {model[side + 'HJC_source']}" in printed
    assert (tmp_path / "mb/outputs.c3d").exists() and (tmp_path / "mb/angles.csv").exists()


@pytest.fixture(scope="module")
def real_walks():
    from mobilebody.validation.studies import bundled_cases
    return {case.name: case for case in bundled_cases()}


@pytest.mark.parametrize("name", ["btk set A", "btk set B", "btk set C", "c3d.org sample 09"])
def test_real_walks_flexion_within_3_degrees_of_plug_in_gait(real_walks, name):
    """Issue criterion on the real Vicon walks: knee flexion within 3° RMS of Plug-in-Gait's (the paper: "basically
    equal"), and a smaller knee ab/adduction range (Plug-in-Gait's crosstalk)."""
    case = real_walks[name]
    pig = plug_in_gait(case.motion, case.parameters)
    fu = footup(case.motion, case.parameters, static=case.static)
    for side in "LR":
        ours, theirs = fu.angles[side + "KneeAngles"], pig.angles[side + "KneeAngles"]
        rms = np.degrees(np.sqrt(np.nanmean((ours[:, 0] - theirs[:, 0]) ** 2)))
        assert rms < 3.0, (side, rms)
        assert np.nanmax(ours[:, 1]) - np.nanmin(ours[:, 1]) < np.nanmax(theirs[:, 1]) - np.nanmin(theirs[:, 1])


def test_implausible_ctt_hip_falls_back_to_the_regression():
    """A femur that pivots 150 mm from where Davis's regression puts the hip: the centre transformation technique
    finds the pivot, and the model refuses it (a hip centre that far from the regression is a failed fit)."""
    from mobilebody.kinematics.footup import HJC_PLAUSIBLE_M, _hip_centre, replace_hjc
    from mobilebody.kinematics.pig import hip_joint_centre_local

    session = generate(1, strides=2)
    p = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    davis = hip_joint_centre_local(replace_hjc(p, "davis"), "R")
    T = 200
    phase = np.linspace(0, 4 * np.pi, T)
    R_femur = rot_y(0.4 * np.sin(phase)) @ rot_x(0.1 * np.cos(phase))
    R_pelvis, origin = np.broadcast_to(np.eye(3), (T, 3, 3)), np.zeros((T, 3))
    for shift, expect_ctt in ((0.01, True), (0.15, False)):
        pivot = davis + np.array([shift, 0.0, 0.0])
        knee = pivot - R_femur @ np.array([0.0, 0.4, 0.0])
        thigh = knee + R_femur @ np.array([0.0, 0.2, 0.05])
        model = {}
        hip = _hip_centre(p, "R", "ctt", None, R_pelvis, origin, None, thigh, R_femur[..., 2], knee, model)
        if expect_ctt:
            np.testing.assert_allclose(hip, pivot, atol=1e-6)
            assert model["RHJC_source"] == "centre transformation technique"
        else:
            assert shift > HJC_PLAUSIBLE_M
            np.testing.assert_allclose(hip, davis)
            assert "150 mm" in model["RHJC_source"], model["RHJC_source"]


def test_separate_axes_sources_and_fallback():
    """Medial markers of the walk first, then the static's, then Plug-in-Gait's wand axes; with none of them the
    common axis, said in the model."""
    from dataclasses import replace

    session = generate(3, strides=3)
    p = calibrate(session.static, PigParameters.from_subject(session.walk.subject))

    def without(trial, suffixes):
        keep = [i for i, label in enumerate(trial.labels) if not label.endswith(suffixes)]
        return replace(trial, labels=tuple(trial.labels[i] for i in keep), markers=trial.markers[:, keep])

    for walk, static, expected in ((session.walk, session.static, "walk medial markers"),
                                   (without(session.walk, ("KNM", "MMA")), session.static, "static medial markers"),
                                   (without(session.walk, ("KNM", "MMA")), None, "Plug-in-Gait wands")):
        result = footup(walk, p, static=static)
        assert result.model["Laxis_turn_sources"] == [expected, expected]
    bare = without(session.walk, ("KNM", "MMA", "TIB"))
    result = footup(bare, p)
    assert "Laxis_turns_deg" not in result.model and "TIB" in result.model["Laxis_turns_note"]
    common = footup(bare, p, separate_axes=False)
    np.testing.assert_allclose(result.angles["LKneeAngles"], common.angles["LKneeAngles"], equal_nan=True)


def test_score_closed_form_and_cli(tmp_path):
    """SCoRE recovers an exact pivot fixed in both segments, equals a numerical minimisation with noise, and is
    selectable in the CLI (a functional hip centre with Plug-in-Gait is a clear error)."""
    from mobilebody.kinematics.footup import symmetric_centre

    rng = np.random.default_rng(3)
    T = 300
    R_pelvis = rot_z(rng.normal(0, 0.1, T)) @ rot_y(rng.normal(0, 0.1, T))
    origin = rng.normal(0, 0.05, (T, 3))
    hip_pelvis, hip_femur = np.array([-0.05, 0.09, -0.08]), np.array([0.01, 0.42, 0.015])
    phase = np.linspace(0, 6, T)
    femur_R = R_pelvis @ rot_y(np.radians(25) * np.sin(phase)) @ rot_x(np.radians(8) * np.cos(1.3 * phase))
    femur_origin = origin + np.einsum("tij,j->ti", R_pelvis, hip_pelvis) - np.einsum("tij,j->ti", femur_R, hip_femur)
    c_p, c_f, rms = symmetric_centre(R_pelvis, origin, femur_R, femur_origin)
    np.testing.assert_allclose(c_p, hip_pelvis, atol=1e-9)
    np.testing.assert_allclose(c_f, hip_femur, atol=1e-9)
    assert rms < 1e-9
    noisy = femur_origin + rng.normal(0, 0.004, femur_origin.shape)
    c_p, c_f, _ = symmetric_centre(R_pelvis, origin, femur_R, noisy)

    def mismatch(x):
        d = np.einsum("tij,j->ti", R_pelvis, x[:3]) + origin - np.einsum("tij,j->ti", femur_R, x[3:]) - noisy
        return d.ravel()

    best = least_squares(mismatch, np.zeros(6), xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    np.testing.assert_allclose(np.concatenate([c_p, c_f]), best, atol=1e-8)

    assert main(["synth", "--seed", "2", "--out", str(tmp_path), "--strides", "3", "--no-mri"]) == 0
    walk, static = str(tmp_path / "walk.c3d"), str(tmp_path / "static.c3d")
    assert main(["kinematics", walk, "--static", static, "--model", "mobilebody", "--hjc", "score", "--out",
                 str(tmp_path / "score")]) == 0
    model = json.loads((tmp_path / "score/model.json").read_text())
    assert model["hjc_method"] == "score" and (model["LHJC_source"] == "SCoRE" or "Davis" in model["LHJC_source"])
    assert main(["kinematics", walk, "--static", static, "--model", "mobilebody", "--hjc", "davis", "--out",
                 str(tmp_path / "davis")]) == 0
    assert json.loads((tmp_path / "davis/model.json").read_text())["LHJC_source"] == "davis"
    assert main(["kinematics", walk, "--static", static, "--hjc", "score", "--out", str(tmp_path / "pig")]) != 0


def test_knee_axis_turn_that_breaks_the_closure_is_rejected():
    """Medial knee markers turned by 40° about the shank (a misplaced marker, a wand a clinician set wrongly) would
    turn the knee axis so far that the hip leaves the knee's plane as the knee flexes: the turn is rejected, said
    in the model, and the leg keeps the closure's axis; a plausible turn (the markers as placed) is kept."""
    from dataclasses import replace

    session = generate(3, strides=3)
    p = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    walk = session.walk
    index = {label: i for i, label in enumerate(walk.labels)}
    markers = walk.markers.copy()
    knee = markers[:, index["RKNE"]]
    medial = markers[:, index["RKNM"]]
    centre = 0.5 * (knee + medial)
    shank = knee - walk.marker("RANK")
    shank /= np.linalg.norm(shank, axis=1)[:, None]
    turn = np.radians(40.0)
    rel = medial - centre
    along = np.einsum("ti,ti->t", rel, shank)[:, None] * shank
    # Rodrigues about the shank line: the medial marker swung round the knee's midpoint
    markers[:, index["RKNM"]] = centre + np.cos(turn) * rel + np.sin(turn) * np.cross(shank, rel) \
        + (1 - np.cos(turn)) * along
    swung = replace(walk, markers=markers)
    plain, wrong = footup(walk, p, static=session.static), footup(swung, p, static=session.static)
    assert "Raxis_turns_note" not in plain.model and abs(plain.model["Raxis_turns_deg"][0]) > 0.5
    assert "rejected" in wrong.model["Raxis_turns_note"], wrong.model
    assert wrong.model["Raxis_turns_deg"][0] == 0.0
    assert wrong.model["Raxis_turns_sd_deg"][0] > plain.model["Raxis_turns_sd_deg"][0]     # trusted less in fusion
    assert wrong.model["Rclosure_out_of_plane_rms_m"] < 0.03
    # the left leg is untouched
    np.testing.assert_allclose(wrong.angles["LKneeAngles"], plain.angles["LKneeAngles"], equal_nan=True)


def test_stair_descent_flexion_within_3_degrees_of_crosstalk_corrected_plug_in_gait(real_walks):
    """pycgm's stair descent: Plug-in-Gait's knee ab/adduction follows flexion (range > 40°), the sign of thigh
    wands set far off; the knee-axis turn they suggest is rejected by the closure (hip > 150 mm out of the knee's
    plane).  With the ThighRotation that removes the cross-talk (Rivest 2005) Plug-in-Gait's flexion agrees with
    MobileBody's within 3° RMS (measured 1.2 / 1.9°); the raw one does not (16.6 / 22.6°)."""
    from dataclasses import replace

    from mobilebody.kinematics.pig import crosstalk_thigh_rotation

    case = real_walks["pycgm (stairs)"]
    raw = plug_in_gait(case.motion, case.parameters)
    offsets = crosstalk_thigh_rotation(case.motion, case.parameters)
    corrected = plug_in_gait(case.motion, replace(case.parameters, thigh_rotation=offsets))
    fu = footup(case.motion, case.parameters, static=case.static)
    for i, side in enumerate("LR"):
        assert "rejected" in fu.model[side + "axis_turns_note"]
        assert np.degrees(np.ptp(raw.angles[side + "KneeAngles"][:, 1])) > 40
        assert abs(np.degrees(offsets[i])) > 40
        assert np.degrees(np.ptp(corrected.angles[side + "KneeAngles"][:, 1])) < 15
        difference = fu.angles[side + "KneeAngles"][:, 0] - corrected.angles[side + "KneeAngles"][:, 0]
        assert np.degrees(np.sqrt(np.nanmean(difference ** 2))) < 3.0


def test_crosstalk_thigh_rotation_recovers_a_turned_thigh_wand():
    """Synthetic hinge-knee walk whose right thigh marker is swung by 30° about the hip–knee-marker line (the axis
    of Plug-in-Gait's chord, so ThighRotation undoes it exactly): the cross-talk correction finds 30°, and the
    untouched left side stays near zero.  (True ab/adduction that follows flexion would be taken for cross-talk
    too: the method's known limit, so the knee here is a hinge.)"""
    from dataclasses import replace

    from mobilebody.kinematics.pig import crosstalk_thigh_rotation

    session = generate(2, strides=3, **EXACT)
    p = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    walk = session.walk
    index = {label: i for i, label in enumerate(walk.labels)}
    markers = walk.markers.copy()
    hip, knee_marker = session.truth["RHJC"], markers[:, index["RKNE"]]
    line = (hip - knee_marker) / np.linalg.norm(hip - knee_marker, axis=1)[:, None]
    rel = markers[:, index["RTHI"]] - knee_marker
    along = np.einsum("ti,ti->t", rel, line)[:, None] * line
    turn = np.radians(30.0)
    markers[:, index["RTHI"]] = knee_marker + np.cos(turn) * rel + np.sin(turn) * np.cross(line, rel) \
        + (1 - np.cos(turn)) * along
    left, right = crosstalk_thigh_rotation(replace(walk, markers=markers), p)
    assert abs(np.degrees(left)) < 1.0, np.degrees(left)
    assert abs(abs(np.degrees(right)) - 30.0) < 1.0, np.degrees(right)


def test_femur_follows_a_given_knee_coupling():
    """With the subject's true secondary-motion coupling (ab/adduction and rotation linear in flexion, the synthetic
    lab's truth) the femur frame turns with it: the frames reproduce the given angles exactly, and the knee's
    ab/adduction and rotation errors fall well below the hinge's (whose secondary angles are zero)."""
    session = generate(1, strides=3)
    p = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    from mobilebody.synthetic.lab import coupled_knee_angles

    coupling = {s: (lambda c: lambda f: coupled_knee_angles(f, c)[:, 1:])(session.model["coupling"][s]) for s in "LR"}
    hinge = footup(session.walk, p, static=session.static)
    coupled = footup(session.walk, p, static=session.static, knee_secondary=coupling)
    for s in "LR":
        angles = coupled.angles[s + "KneeAngles"]
        np.testing.assert_allclose(angles[:, 1:], coupling[s](angles[:, 0]), atol=1e-9)
        np.testing.assert_allclose(angles[:, 0], hinge.angles[s + "KneeAngles"][:, 0], atol=1e-9)
        # the tibia keeps its long axis and turns about it from the (femur's) knee axis by the femur's coupled
        # turn at the median flexion, the femur's Y seen from the tibia
        median = np.nanmedian(hinge.angles[s + "KneeAngles"][:, 0])
        knee = clinical_to_rotation(np.array([median, *coupling[s](np.array([median]))[0]]), "Knee", s)
        femur_y = knee[1]                                                    # R_tibia = R_femur K
        turn = np.arctan2(femur_y[0], femur_y[1]) * -1.0                     # from the tibia's Y to the femur's
        hinge_tibia, tibia = hinge.frames[f"{s} tibia"], coupled.frames[f"{s} tibia"]
        np.testing.assert_allclose(tibia[..., 2], hinge_tibia[..., 2], atol=1e-12)
        c, s_ = np.cos(turn), np.sin(turn)
        np.testing.assert_allclose(tibia[..., 1], c * hinge_tibia[..., 1] + s_ * hinge_tibia[..., 0], atol=1e-9)
        truth = session.truth[f"angle_{s}KneeAngles"]
        error = {name: np.degrees(np.sqrt(np.mean((r.angles[s + "KneeAngles"] - truth) ** 2, axis=0)))
                 for name, r in (("hinge", hinge), ("coupled", coupled))}
        assert np.all(error["coupled"][1:] < 0.5 * error["hinge"][1:]), (s, error)
        assert np.all(error["coupled"][1:] < 1.0), (s, error)
