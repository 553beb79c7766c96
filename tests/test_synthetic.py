"""The synthetic lab: exact when Plug-in-Gait's assumptions hold, realistic errors otherwise, physics closure."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mobilebody.cli import main
from mobilebody.io import read_c3d
from mobilebody.kinematics import PigParameters, calibrate, plug_in_gait
from mobilebody.kinematics.frames import time_derivatives, to_local
from mobilebody.kinematics.pig import harrington_hip_centre
from mobilebody.synthetic import generate
from mobilebody.synthetic.lab import GRAVITY, _segments
from mobilebody.synthetic.subject import davis_hip_centre

EXACT = dict(sta_scale=0.0, noise=0.0, exact_landmarks=True, hip_error=False, oblique_ankle=False, subtalar=False)


def _pig(session):
    calibrated = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    return plug_in_gait(session.walk, calibrated)


@pytest.mark.parametrize("seed", [0, 7])
def test_plug_in_gait_exact_when_its_assumptions_hold(seed):
    """No artefact, no noise, exact landmarks, Davis hip centre, PiG ankle axis: PiG must recover the truth,
    including the true secondary knee motion (so the generator's conventions equal PiG's)."""
    session = generate(seed, strides=3, **EXACT)
    result = _pig(session)
    for name, angles in result.angles.items():
        np.testing.assert_allclose(angles, session.truth["angle_" + name], atol=1e-9, err_msg=name)
    for name in ("LHJC", "RKJC", "LAJC"):
        np.testing.assert_allclose(result.joint_centres[name], session.truth[name], atol=1e-12)


def test_realistic_errors_at_sta_scale_one():
    """Published Plug-in-Gait knee errors against bone-based truth: flexion 2–4°, ab/adduction 2–5°,
    rotation 3–8° RMS (literature.md §1.3), here as the mean over 10 seeded subjects (20 knees) — with the
    subject's tibial torsion entered, as those studies' labs measured it; with the files' TibialTorsion 0 the
    torsion (0–30°) shows as knee rotation."""
    from dataclasses import replace

    rms, untorsioned = [], []
    for seed in range(10):
        session = generate(seed, strides=4)
        calibrated = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
        # Vicon's TibialTorsion turns the ankle-axis tibia back to the knee's: minus the axis's transverse tilt
        torsion = tuple(-session.subject.ankle_axis_tilt[i][1] for i in range(2))
        for out, parameters in ((rms, replace(calibrated, tibial_torsion=torsion)), (untorsioned, calibrated)):
            result = plug_in_gait(session.walk, parameters)
            for side in "LR":
                error = np.degrees(result.angles[side + "KneeAngles"] - session.truth[f"angle_{side}KneeAngles"])
                out.append(np.sqrt(np.mean(error ** 2, axis=0)))
    mean = np.mean(rms, axis=0)   # measured: 2.4, 4.4, 5.4
    assert 2.0 <= mean[0] <= 4.0 and 2.0 <= mean[1] <= 5.0 and 3.0 <= mean[2] <= 8.0, mean
    assert np.mean(untorsioned, axis=0)[2] > 10.0


def test_features_plug_in_gait_does_not_model():
    subject = generate(2, strides=2).subject
    for i in range(2):
        harrington = harrington_hip_centre(2 * subject.asis_half_width, subject.pelvis_depth - 2 * subject.marker_radius,
                                           subject.leg_length[i], "LR"[i])
        assert 0.005 <= np.linalg.norm(subject.hip_centre[i] - harrington) <= 0.020
        assert np.linalg.norm(subject.hip_centre[i] - davis_hip_centre(subject.leg_length, subject.asis_half_width,
                                                                      i)) > 0.005
    session = generate(2, strides=3, sta_scale=0.0, noise=0.0, exact_landmarks=True, hip_error=False,
                       oblique_ankle=True, subtalar=False)
    result = _pig(session)
    knee = np.degrees(result.angles["LKneeAngles"] - session.truth["angle_LKneeAngles"])
    assert np.abs(knee[:, 2]).max() > 1.0       # the malleolus marker on an oblique axis turns PiG's tibia
    np.testing.assert_allclose(result.angles["LHipAngles"], session.truth["angle_LHipAngles"], atol=1e-9)
    truth = np.degrees(np.ptp(generate(2, strides=3).truth["angle_LKneeAngles"], axis=0))
    assert 3 <= truth[1] <= 8 and 7 <= truth[2] <= 18          # true knee AA ±2–3°, IE ±4–8° (issue)


def test_tibia_device_rigid_and_skin_markers_move():
    """Peak-to-peak marker travel relative to the bone (literature.md §1.2/1.3): thigh 10–18 mm and near-joint
    markers 20–30 mm, shank 5–17 mm, foot 2–4 mm, pelvis 3–15 mm; the device bow ≤ 1 mm."""
    session = generate(5, strides=3, noise=0.0)
    truth, walk = session.truth, session.walk
    bands = {"TIBM1": (0, 0.001), "TIBM2": (0, 0.001), "TIB": (0.004, 0.02), "ANK": (0.004, 0.022),
             "TIBM3": (0.004, 0.02), "THI": (0.008, 0.035), "KNE": (0.015, 0.04), "HEE": (0.001, 0.007),
             "TOE": (0.001, 0.007)}
    segment = {"TIBM1": "tibia", "TIBM2": "tibia", "TIB": "tibia", "ANK": "tibia", "TIBM3": "tibia",
               "THI": "femur", "KNE": "femur", "HEE": "foot", "TOE": "foot"}
    origin = {"tibia": "AJC", "femur": "KJC", "foot": "AJC"}
    for side in "LR":
        for name, (low, high) in bands.items():
            seg = segment[name]
            local = to_local(truth[f"R_{seg}_{side}"], truth[side + origin[seg]], walk.marker(side + name))
            travel = np.linalg.norm(np.ptp(local, axis=0))
            assert low <= travel <= high, (side + name, travel)
    for name in ("LASI", "RPSI"):
        local = to_local(truth["R_pelvis"], truth["pelvis_origin"], walk.marker(name))
        assert 0.003 <= np.linalg.norm(np.ptp(local, axis=0)) <= 0.015


def test_ground_reactions_close_and_are_realistic(tmp_path):
    session = generate(6, strides=5)
    subject, truth = session.subject, session.truth
    weight = subject.body_mass * 9.81
    plates = session.walk.force_plates
    peaks = np.nanmax(plates.vertical_force, axis=0) / weight
    assert ((peaks > 1.0) & (peaks < 1.4)).all()
    # closure: both feet together carry the whole-body momentum change (independent sum over segments)
    t = truth["time"]
    pose = session.pose(t)
    segs = _segments(subject, pose)
    total = sum(s["m"] * (time_derivatives(s["com"], t[1] - t[0])[1] - GRAVITY) for s in segs.values())
    inner = slice(5, -5)
    np.testing.assert_allclose((truth["grf_L"] + truth["grf_R"])[inner], total[inner], rtol=0, atol=0.05 * weight)
    # hip reaction = momentum change of the whole leg minus the ground reaction (independent of the recursion)
    leg = sum(segs["L" + n]["m"] * (time_derivatives(segs["L" + n]["com"], t[1] - t[0])[1] - GRAVITY)
              for n in ("foot", "shank", "thigh"))
    np.testing.assert_allclose(truth["LHipForce"][inner], (leg - truth["grf_L"])[inner], atol=0.05 * weight)
    # the ankle plantar-flexor moment peaks at a normal 1-2 N·m/kg in late stance
    ankle = truth["LAnkleMoment"]
    assert 0.8 < np.nanmax(np.linalg.norm(ankle, axis=1)) / subject.body_mass < 2.5


def test_cli_synth_files(tmp_path):
    assert main(["synth", "--seed", "3", "--out", str(tmp_path), "--strides", "3", "--flexed-scan", "40"]) == 0
    walk, static = read_c3d(tmp_path / "walk.c3d"), read_c3d(tmp_path / "static.c3d")
    flexed = json.loads((tmp_path / "mri_flexed" / "mri_landmarks.json").read_text())["landmarks"]
    assert flexed["knee_angles_deg"][0] == pytest.approx(40.0)
    assert (tmp_path / "mri" / "mri.npz").exists() and (tmp_path / "mri_flexed" / "mri.npz").exists()
    assert walk.rate == 100 and walk.force_plates.types == (2, 2) and len(walk.events) >= 10
    assert {"LKNM", "RMMA", "LTIBM1", "RTIBM3"} <= set(static.labels)
    assert walk.subject["LeftKneeWidth"] > 0.07
    truth = np.load(tmp_path / "truth.npz")
    assert truth["angle_LKneeAngles"].shape == (walk.n_frames, 3)
    meta = json.loads((tmp_path / "truth.json").read_text())
    assert meta["settings"]["seed"] == 3
    assert main(["kinematics", str(tmp_path / "walk.c3d"), "--static", str(tmp_path / "static.c3d"),
                 "--subject", str(tmp_path / "subject.json"), "--out", str(tmp_path / "pig")]) == 0


def test_a_walk_too_short_for_the_force_plates_is_refused():
    from mobilebody.errors import MobileBodyError

    with pytest.raises(MobileBodyError, match="too short for the two force plates.*at least 2 strides"):
        generate(3, strides=1)          # seed 3's one stride has no left footfall after the right one


@pytest.fixture(scope="module")
def phantom():
    from mobilebody.synthetic.mri import mri_phantom
    return mri_phantom(generate(3, strides=2))


def test_mri_phantom_geometry(phantom):
    from scipy import ndimage

    from mobilebody.synthetic.mri import load_icl_bone
    assert phantom.image.dtype == np.uint16 and phantom.image.ndim == 3
    # voxel volume of the femur equals the scaled mesh volume
    vertices, faces = phantom.meshes["femur_r"]
    tri = vertices[faces]
    volume = abs(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()) / 6
    voxel_volume = phantom.masks["femur_r"].sum() * np.prod(phantom.spacing)
    assert voxel_volume == pytest.approx(volume, rel=0.05)
    assert load_icl_bone("femur_r")[0].shape[0] == vertices.shape[0]
    # the femoral head in the image: a sphere fitted to the mask's surface voxels near the known centre
    mask = phantom.masks["femur_r"]
    surface = mask & ~ndimage.binary_erosion(mask)
    points = phantom.voxel_centres(np.argwhere(surface))
    centre = phantom.landmarks["femoral_head_centre"]
    near = points[np.linalg.norm(points - centre, axis=1) < 0.028]
    from mobilebody.mri import fit_sphere

    head = fit_sphere(near)
    assert np.linalg.norm(head.centre - centre) < 0.0015          # measured 0.7 mm (2 × 2 × 4 mm voxels)
    assert head.radius == pytest.approx(phantom.landmarks["femoral_head_radius"], abs=0.001)
    # contrast: marrow bright, cortex dark, soft tissue grey, air black
    inside = phantom.image[phantom.masks["femur_r"]]
    assert np.median(phantom.image[0]) < 300 and np.percentile(inside, 90) > 2500
