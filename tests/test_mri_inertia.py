"""Segment mass properties from bone geometry (:func:`mobilebody.model.inverse_dynamics.bone_segment`): the model
against uniform solids, against today's marker-derived segments, and with an MRI phantom's bones against the
synthetic subject's true segments."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from mobilebody.constants import DEMPSTER
from mobilebody.kinematics import PigParameters, calibrate, plug_in_gait
from mobilebody.model.inverse_dynamics import (
    REFERENCE_WIDTH_RATIO,
    BoneGeometry,
    bone_segment,
    leg_inverse_dynamics,
    lower_body_from_kinematics,
    model_inverse_dynamics,
)
from mobilebody.synthetic import generate

BODY_MASS = 70.0


def _box_row(a: float, b: float, length: float, fraction: float = 0.1) -> tuple:
    """The table row of a uniform box (sides ``a`` along x, ``b`` along y, ``length`` along z; CoM at the middle)."""
    radii = np.sqrt(np.array([b ** 2 + length ** 2, a ** 2 + length ** 2, a ** 2 + b ** 2]) / 12.0) / length
    return fraction, 0.5, tuple(radii)


def test_bone_segment_reproduces_uniform_solid_cylinders():
    """From one uniform solid cylinder's row (radius R0, length L0) and its diameter-to-length ratio the model
    gives every other cylinder's moments exactly: m(3R² + L²)/12 across, mR²/2 about the long axis."""
    L0, R0 = 0.40, 0.05
    k_t, k_z = np.sqrt(1.0 / 12.0 + R0 ** 2 / (4.0 * L0 ** 2)), R0 / (np.sqrt(2.0) * L0)
    row = (0.1, 0.5, (k_t, k_t, k_z))
    m = 0.1 * BODY_MASS
    for L, R in ((0.40, 0.05), (0.35, 0.06), (0.47, 0.041), (0.20, 0.10)):
        segment = bone_segment(row, BODY_MASS, BoneGeometry(L, 2.0 * R), width_ratio=2.0 * R0 / L0)
        assert segment.mass == pytest.approx(m, rel=1e-15)
        np.testing.assert_allclose(segment.com, [0.0, 0.0, -L / 2.0], atol=1e-15)
        expected = m * np.array([(3 * R ** 2 + L ** 2) / 12.0, (3 * R ** 2 + L ** 2) / 12.0, R ** 2 / 2.0])
        np.testing.assert_allclose(segment.inertia, expected, rtol=1e-12)
    # without a width the cross-section keeps the table's proportion to the length
    L = 0.5
    segment = bone_segment(row, BODY_MASS, BoneGeometry(L))
    R = R0 * L / L0
    np.testing.assert_allclose(segment.inertia, m * np.array([(3 * R ** 2 + L ** 2) / 12.0] * 2 + [R ** 2 / 2.0]),
                               rtol=1e-12)


def test_bone_segment_reproduces_uniform_boxes():
    """A body without rotational symmetry: a box's row, stretched across by the width ratio and along by the
    length, is the stretched box (the second moments inverted from the three radii, then scaled)."""
    a0, b0, L0 = 0.06, 0.04, 0.30
    row = _box_row(a0, b0, L0)
    for a, L in ((0.06, 0.30), (0.075, 0.42), (0.05, 0.25)):
        b = b0 * a / a0
        segment = bone_segment(row, BODY_MASS, BoneGeometry(L, a), width_ratio=a0 / L0)
        m = 0.1 * BODY_MASS
        expected = m * np.array([b ** 2 + L ** 2, a ** 2 + L ** 2, a ** 2 + b ** 2]) / 12.0
        np.testing.assert_allclose(segment.inertia, expected, rtol=1e-12)


def test_bad_bone_geometry_is_refused():
    row = (0.1, 0.433, (0.323, 0.323, 0.102))
    with pytest.raises(ValueError, match="width-to-length ratio"):
        bone_segment(row, BODY_MASS, BoneGeometry(0.4, 0.08))
    with pytest.raises(ValueError, match="positive bone length"):
        bone_segment(row, BODY_MASS, BoneGeometry(0.0))
    with pytest.raises(ValueError, match="positive bone width"):
        bone_segment(row, BODY_MASS, BoneGeometry(0.4, float("nan")), width_ratio=0.2)


@pytest.fixture(scope="module")
def synthetic_pig():
    session = generate(1, strides=2)
    parameters = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    return session, plug_in_gait(session.walk, parameters), session.walk.subject["Bodymass"]


@pytest.mark.parametrize("masses", ["dempster", "deleva_male"])
def test_bones_at_the_marker_lengths_give_todays_segments(synthetic_pig, masses):
    """Bone geometry equal to the marker joint-centre lengths (width at the reference ratio, or none) gives the
    24-DOF model and its eq. 24 residuals that the marker-only route gives."""
    session, pig, mass = synthetic_pig
    today = lower_body_from_kinematics(session.walk, pig, mass, masses)
    for with_width in (False, True):
        bones = {s: {"thigh": BoneGeometry(today.femur_length[i], REFERENCE_WIDTH_RATIO["thigh"]
                                           * today.femur_length[i] if with_width else None),
                     "shank": BoneGeometry(today.tibia_length[i])} for i, s in enumerate("LR")}
        body = lower_body_from_kinematics(session.walk, pig, mass, masses, bones=bones)
        pairs = [(body.pelvis, today.pelvis)] + [pair for name in ("thigh", "shank", "foot")
                                                 for pair in zip(getattr(body, name), getattr(today, name))]
        for ours, theirs in pairs:
            assert ours.mass == pytest.approx(theirs.mass, rel=1e-15)
            np.testing.assert_allclose(ours.com, theirs.com, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(ours.inertia, theirs.inertia, rtol=1e-12)
        assert body.femur_length == today.femur_length and body.tibia_length == today.tibia_length
    residuals = model_inverse_dynamics(session.walk, pig, mass, masses=masses, bones=bones).residuals
    np.testing.assert_allclose(residuals, model_inverse_dynamics(session.walk, pig, mass, masses=masses).residuals,
                               rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="foot"):
        lower_body_from_kinematics(session.walk, pig, mass, masses, bones={"R": {"foot": BoneGeometry(0.2)}})


def test_leg_inverse_dynamics_on_true_bones_with_their_lengths_is_unchanged(synthetic_pig):
    """On the true (rigid) bones the reference lines keep their length, so bones of that length change nothing;
    a longer thigh bone moves its CoM distally and changes the hip moment."""
    session, _, mass = synthetic_pig
    truth = session.truth
    frames = {"pelvis": truth["R_pelvis"]} | {f"{s} {b}": truth[f"R_{b}_{s}"] for s in "LR"
                                              for b in ("femur", "tibia", "foot")}
    true_bones = SimpleNamespace(frames=frames, joint_centres={s + j: truth[s + j] for s in "LR"
                                                               for j in ("HJC", "KJC", "AJC")})
    lengths = {s: {"thigh": float(np.linalg.norm(truth[s + "HJC"][0] - truth[s + "KJC"][0])),
                   "shank": float(np.linalg.norm(truth[s + "KJC"][0] - truth[s + "AJC"][0]))} for s in "LR"}
    bones = {s: {n: BoneGeometry(L) for n, L in v.items()} for s, v in lengths.items()}
    plain = leg_inverse_dynamics(session.walk, true_bones, mass)
    scaled = leg_inverse_dynamics(session.walk, true_bones, mass, bones=bones)
    for joint, moment in plain.moments.items():
        ok = np.isfinite(moment).all(axis=1)
        np.testing.assert_allclose(scaled.moments[joint][ok], moment[ok], rtol=1e-9, atol=1e-9)
    longer = {"R": {"thigh": BoneGeometry(lengths["R"]["thigh"] + 0.02)}}
    changed = leg_inverse_dynamics(session.walk, true_bones, mass, bones=longer)
    assert np.nanmax(np.abs(changed.moments["RHip"] - plain.moments["RHip"])) > 0.1          # N·m
    np.testing.assert_array_equal(changed.moments["LHip"], plain.moments["LHip"])


def test_run_kinetics_takes_the_kinematics_bone_geometry(synthetic_pig):
    """The pipeline's kinetics stage scales the segments by the bones its kinematics run carries."""
    from mobilebody.pipeline import KinematicsOptions
    from mobilebody.pipeline.run import run_kinematics, run_kinetics
    from mobilebody.pipeline.session import Session

    session, _, mass = synthetic_pig
    walk = Session(session.walk, session.static, session.walk.subject, "synthetic")
    run = run_kinematics(walk, KinematicsOptions(model="mobilebody", filter="none"))
    assert run.bones is None
    bones = {"R": {"thigh": BoneGeometry(0.45, 0.09), "shank": BoneGeometry(0.43)}}
    kinetics = run_kinetics(replace(run, bones=bones)).kinetics
    expected = leg_inverse_dynamics(run.trial, run.result, mass, bones=bones)
    np.testing.assert_array_equal(kinetics.moments["RHip"], expected.moments["RHip"])
    assert not np.allclose(kinetics.moments["RHip"], run_kinetics(run).kinetics.moments["RHip"], equal_nan=True)


def _true_segments(session) -> dict:
    """The synthetic subject's right thigh and shank (synthetic.lab: Dempster on the true lengths, long-axis
    moment 0.2 of the transverse): CoM distance from the proximal joint (m), transverse and long-axis moments."""
    truth, mass = session.truth, session.walk.subject["Bodymass"]
    out = {}
    for name, top, bottom in (("thigh", "RHJC", "RKJC"), ("shank", "RKJC", "RAJC")):
        fraction, com, k = DEMPSTER[name]
        L = float(np.linalg.norm(truth[top][0] - truth[bottom][0]))
        out[name] = (com * L, fraction * mass * (k * L) ** 2, 0.2 * fraction * mass * (k * L) ** 2)
    return out


def _errors(body, truth: dict) -> dict:
    """Right thigh and shank: |CoM error| (m) and relative transverse-moment error."""
    return {name: (abs(-segment.com[2] - truth[name][0]), abs(segment.inertia[0] / truth[name][1] - 1.0))
            for name, segment in (("thigh", body.thigh[1]), ("shank", body.shank[1]))}


def test_mri_phantom_bones_bring_the_segments_nearer_the_truth():
    """Seed 12's MRI phantom (femur, tibia, talus): the scan's bone lengths put the right thigh's and shank's CoM and
    transverse moments nearer the truth than the marker joint centres.  Measured (CoM error mm, moment %):
    markers thigh 8.4, 10.0, shank 2.6, 2.9; MRI thigh 0.1, 0.1, shank 0.7, 0.8 (the width takes the thigh's
    moment error to 0.7 %: the synthetic truth, Dempster on lengths alone, has no width in it)."""
    from mobilebody.kinematics.footup import footup
    from mobilebody.mri.fusion import mri_model
    from mobilebody.mri.landmarks import BoneLandmarks, Landmark, extract_landmarks
    from mobilebody.mri.segmentation import segment_bones
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION, mri_phantom

    session = generate(12, strides=2)
    phantom = mri_phantom(session, bones=("femur_r", "tibia_r", "talus_r"))
    segmentation = segment_bones(phantom.image, phantom.spacing, phantom.origin)
    landmarks = extract_landmarks(segmentation.surfaces, "R", PHANTOM_ORIENTATION, segmentation.normals)
    # the pelvis (only the hip centres need it) from the phantom's true spines: not voxelised, to keep this fast
    landmarks["pelvis"] = BoneLandmarks("pelvis", {n: Landmark("point", phantom.landmarks[n], 0.002)
                                                   for n in ("LASIS", "RASIS", "LPSIS", "RPSIS")})
    parameters = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    model = mri_model(landmarks, session.static, parameters, "R", PHANTOM_ORIENTATION)
    bones = model.bone_geometry()
    assert set(bones) == {"R"} and set(bones["R"]) == {"thigh", "shank"}
    assert bones["R"]["thigh"].width == pytest.approx(float(landmarks["femur"].landmarks["condyle_width"].value))
    assert bones["R"]["shank"].width is None
    mass, truth = session.walk.subject["Bodymass"], _true_segments(session)
    plain = footup(session.walk, parameters, static=session.static)
    markers = _errors(lower_body_from_kinematics(session.walk, plain, mass), truth)
    lengths = {"R": {n: BoneGeometry(b.length) for n, b in bones["R"].items()}}
    scanned = _errors(lower_body_from_kinematics(session.walk, plain, mass, bones=lengths), truth)
    with_width = lower_body_from_kinematics(session.walk, plain, mass, bones=bones)
    for name in ("thigh", "shank"):
        assert scanned[name][0] < markers[name][0] and scanned[name][0] < 0.002, (name, scanned, markers)
        assert scanned[name][1] < markers[name][1] and scanned[name][1] < 0.02, (name, scanned, markers)
    # the width scales the thigh's cross-section: the phantom's (ICL) femur is 5 % wider for its length than the
    # reference ratio, which raises its transverse moment by ~0.5 % and its long-axis one by ~10 %
    stretch = bones["R"]["thigh"].width / (REFERENCE_WIDTH_RATIO["thigh"] * bones["R"]["thigh"].length)
    assert 1.0 < stretch < 1.1
    thigh = with_width.thigh[1]
    long_axis = lower_body_from_kinematics(session.walk, plain, mass, bones=lengths).thigh[1].inertia[2]
    assert thigh.inertia[2] == pytest.approx(stretch ** 2 * long_axis, rel=1e-12)
    assert 0.0 < thigh.inertia[0] / truth["thigh"][1] - 1.0 < 0.015
