"""MRI fusion (paper §4): segmentation, landmarks against references, registration and fusion against truth."""

from __future__ import annotations

import re

import numpy as np
import pytest

from mobilebody.errors import InputFileError, MobileBodyError

ICL_HIP = np.array([80.24, -26.64, 18.37]) / 1000       # data/staple-icl-mri/README.md (STAPLE, MRI frame)
ICL_KNEE = np.array([66.34, -28.26, -409.45]) / 1000
ICL_KNEE_AXIS = np.array([0.9995, 0.0326, 0.0013])
ICL_ANKLE = np.array([53.76, -29.31, -833.90]) / 1000
ICL_ANKLE_AXIS = np.array([0.877, -0.480, 0.006])


def _angle(a, b):
    return np.degrees(np.arccos(min(1.0, abs(float(np.dot(a, b)) / np.linalg.norm(a) / np.linalg.norm(b)))))


@pytest.fixture(scope="module")
def icl():
    from mobilebody.mri.sources import load_mri_source
    from mobilebody.datasets import data_dir

    return load_mri_source(data_dir() / "staple-icl-mri" / "npz", "RAS")


def test_real_femoral_heads_within_1mm_of_the_references(icl):
    from mobilebody.datasets import data_dir
    from mobilebody.mri.sources import load_mri_source

    femur = icl.landmarks["femur"].landmarks
    assert np.linalg.norm(femur["femoral_head_centre"].value - ICL_HIP) < 0.001          # measured 0.42 mm
    assert np.linalg.norm(femur["femoral_head_centre_superquadric"].value - ICL_HIP) < 0.001
    # OpenSim gait2354 femur: its body origin is the hip joint centre (README)
    opensim = load_mri_source(data_dir() / "opensim-models" / "Geometry" / "femur_r.vtp", "ASR")
    head = opensim.landmarks["femur"].landmarks
    assert np.linalg.norm(head["femoral_head_centre"].value) < 0.001                     # measured 0.65 mm
    assert np.linalg.norm(head["femoral_head_centre_superquadric"].value) < 0.001
    assert 0.020 < float(head["femoral_head_radius"].value) < 0.027


def test_acetabulum_found_from_a_guess_30mm_off(icl):
    """A regression or mirrored hip centre may be 30 mm off (the phantom's left hips are up to 32 mm from the
    mirrored right): the search must still settle on the cup, not on a wall (the former 3 × 3 × 3 grid of local
    fits ended 31 mm off for one of these directions)."""
    from mobilebody.mri.landmarks import _acetabulum, _clean

    pelvis = _clean(icl.surfaces["pelvis"], "pelvis")
    reference = _acetabulum(pelvis, ICL_HIP, 0.0243)
    assert np.linalg.norm(reference.centre - ICL_HIP) < 0.0025                          # 1.8 mm: cup vs head
    directions = np.random.default_rng(1).normal(size=(8, 3))
    for direction in directions / np.linalg.norm(directions, axis=1, keepdims=True):
        fit = _acetabulum(pelvis, reference.centre + 0.030 * direction, 0.0243, search=0.036)
        assert np.linalg.norm(fit.centre - reference.centre) < 0.0005, direction       # 0–0.33 mm


def test_real_knee_and_ankle_against_staple(icl):
    femur = icl.landmarks["femur"].landmarks
    assert np.linalg.norm(femur["condyle_centre"].value - ICL_KNEE) < 0.002              # measured 0.7 mm
    assert _angle(femur["knee_axis"].value, ICL_KNEE_AXIS) < 2.0                          # 0.5°
    ankle = icl.landmarks["foot"].landmarks
    assert np.linalg.norm(ankle["ankle_centre"].value - ICL_ANKLE) < 0.002               # 0.9 mm
    assert _angle(ankle["ankle_axis"].value, ICL_ANKLE_AXIS) < 2.0                        # 0.6°
    # foot contact points (§4.4): heel behind the ankle, first metatarsal head medial of the fifth (RAS: right +x)
    assert ankle["hindfoot_contact"].value[1] < ankle["ankle_centre"].value[1] - 0.03
    assert ankle["forefoot_medial_contact"].value[1] > ankle["ankle_centre"].value[1] + 0.06
    assert ankle["forefoot_medial_contact"].value[0] < ankle["forefoot_lateral_contact"].value[0] - 0.015
    # the Chopart joint line (§4.4 item 3), found once the calcn mesh is split into its shells: no reference
    # publishes it, so anatomy: the talonavicular joint (talar head's pole) in front of the ankle, the
    # calcaneocuboid joint lateral of it, behind it and lower (the line's obliquity), a talar head of 10-25 mm
    assert "forefoot_r" in icl.surfaces and len(icl.surfaces["calcn_r"]) < len(icl.surfaces["forefoot_r"])
    assert 0.010 < float(ankle["talar_head_radius"].value) < 0.025                       # 13.7 mm
    lateral = ICL_ANKLE_AXIS / np.linalg.norm(ICL_ANKLE_AXIS)                             # right foot: lateral
    forward = np.cross(np.array([0.0, 0.0, 1.0]), lateral)
    tn, cc = ankle["talonavicular_centre"].value, ankle["calcaneocuboid_centre"].value
    assert 0.02 < (tn - ICL_ANKLE) @ forward < 0.05                                       # 35 mm
    line = cc - tn
    assert line @ lateral > 0.01 and line @ forward < -0.005 and line[2] < -0.005         # 20, 15, 16 mm
    assert ankle["chopart_axis"].value @ line == pytest.approx(np.linalg.norm(line))
    pelvis = icl.landmarks["pelvis"].landmarks
    # the acetabular sphere and the femoral head share a centre (joint space a few mm all round)
    assert np.linalg.norm(pelvis["RHJC"].value - femur["femoral_head_centre"].value) < 0.004
    assert pelvis["LHJC"].value[0] < 0 < pelvis["RHJC"].value[0]                         # RAS: right is +x
    # femur frame (§4.2): origin at the head centre, z along the knee axis, x normal to (knee axis, head)
    frame = icl.landmarks["femur"].frame
    np.testing.assert_allclose(frame.T @ frame, np.eye(3), atol=1e-12)
    assert abs(frame[:, 0] @ (femur["condyle_centre"].value - femur["femoral_head_centre"].value)) < 1e-9


@pytest.fixture(scope="module")
def phantom_case():
    from mobilebody.kinematics import PigParameters, calibrate
    from mobilebody.mri.landmarks import extract_landmarks
    from mobilebody.mri.segmentation import segment_bones
    from mobilebody.synthetic import generate
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION, mri_phantom

    session = generate(3, strides=4)
    phantom = mri_phantom(session)
    segmentation = segment_bones(phantom.image, phantom.spacing, phantom.origin)
    landmarks = extract_landmarks(segmentation.surfaces, "R", PHANTOM_ORIENTATION, segmentation.normals)
    parameters = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    return session, phantom, segmentation, landmarks, parameters


def test_segmentation_recovers_the_bone_surfaces(phantom_case):
    from scipy.spatial import cKDTree

    from mobilebody.io.surfaces import sample_surface

    _, phantom, segmentation, _, _ = phantom_case
    assert {"pelvis", "femur", "tibia", "talus", "calcaneus"} <= set(segmentation.surfaces)
    for bone, mesh in (("femur", "femur_r"), ("tibia", "tibia_r"), ("talus", "talus_r"), ("pelvis", "pelvis")):
        dense = sample_surface(*phantom.meshes[mesh], spacing=0.0004)
        distance, _ = cKDTree(dense).query(segmentation.surfaces[bone])
        assert np.median(distance) < 0.0008 and np.percentile(distance, 95) < 0.0022, bone  # 2 × 2 × 4 mm voxels


def test_segmented_surfaces_are_unbiased_in_every_direction(phantom_case):
    """The sub-voxel edges sit at the marrow–cortex step's half level: at the mask's threshold (between marrow
    and soft tissue) the bones came out 0.35–0.55 mm too small sideways and 0.95–1.3 mm up and down; now
    0.12–0.26 mm sideways and 0.5–0.77 mm across the 4 mm slices, where the darkest sample across the cortex is a
    partial volume and the level a little high."""
    from scipy.spatial import cKDTree

    from mobilebody.io.surfaces import sample_surface

    _, phantom, segmentation, _, _ = phantom_case
    for bone, mesh in (("femur", "femur_r"), ("tibia", "tibia_r"), ("talus", "talus_r"), ("pelvis", "pelvis")):
        vertices, faces = phantom.meshes[mesh]
        tri = vertices[faces]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        outward = np.sign(np.einsum("fi,fi->", tri.mean(axis=1), normal))        # sign of the enclosed volume
        normal = outward * normal / np.linalg.norm(normal, axis=1)[:, None]
        # the nearest point of the surface (dense area samples) and the normal of the face it lies on
        dense = sample_surface(vertices, faces, spacing=0.0003)
        _, owner = cKDTree(tri.mean(axis=1)).query(dense)
        points = segmentation.surfaces[bone]
        _, nearest = cKDTree(dense).query(points)
        normal = normal[owner[nearest]]
        signed = np.einsum("ni,ni->n", points - dense[nearest], normal)           # + outside the bone
        up = normal[:, 2]
        for faces_looking, chosen, bound in (("up", up > 0.7, 0.00085), ("down", up < -0.7, 0.00085),
                                             ("sideways", np.abs(up) < 0.3, 0.0003)):
            assert chosen.sum() > 100 and abs(np.mean(signed[chosen])) < bound, (bone, faces_looking)


def test_phantom_pelvis_is_not_folded(phantom_case):
    """The placement's shifts (up to 33 mm) must not turn faces inside out: a folded mesh voxelises into crossed
    slivers that are no bone (5 % of the faces were folded before the fades were lengthened)."""
    from mobilebody.mri.registration import rigid_transform
    from mobilebody.synthetic.mri import load_icl_bone

    _, phantom, _, _, _ = phantom_case
    placed, faces = phantom.meshes["pelvis"]
    original, _ = load_icl_bone("pelvis")
    _, R, _ = rigid_transform(original, placed, scale=True)

    def face_normals(v):
        return np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])

    turned = np.einsum("fi,fi->f", face_normals(original) @ R.T, face_normals(placed)) <= 0
    assert turned.sum() == 0, f"{turned.sum()} of {len(faces)} faces turned over"


def test_phantom_landmarks_against_truth(phantom_case):
    _, phantom, _, landmarks, _ = phantom_case
    truth = phantom.landmarks
    femur, pelvis, foot = (landmarks[b].landmarks for b in ("femur", "pelvis", "foot"))
    assert np.linalg.norm(femur["femoral_head_centre"].value - truth["RHJC"]) < 0.001     # measured 0.30 mm
    assert np.linalg.norm(femur["condyle_centre"].value - truth["RKJC"]) < 0.002          # 1.05 mm
    assert np.linalg.norm(foot["ankle_centre"].value - truth["RAJC"]) < 0.002             # 1.26 mm
    assert np.linalg.norm(pelvis["RHJC"].value - truth["RHJC"]) < 0.003                   # 0.63 mm (acetabulum)
    assert np.linalg.norm(pelvis["LHJC"].value - truth["LHJC"]) < 0.003
    assert _angle(femur["knee_axis"].value, truth["knee_axis"]) < 3.0                     # 2.2°
    assert float(femur["femur_length"].value) == pytest.approx(truth["femur_length"], abs=0.002)
    # the neck's narrowest section is narrower than the head and wider than half of it (measured 29.8 mm against
    # a 47 mm head; slices across the whole femur once gave 0.62 m)
    neck, head = float(femur["neck_min_diameter"].value), 2.0 * float(femur["femoral_head_radius"].value)
    assert 0.5 * head < neck < 0.8 * head
    for name in ("RASIS", "LASIS", "RPSIS", "LPSIS"):
        assert np.linalg.norm(pelvis[name].value - truth[name]) < 0.002, name             # 0.5 0.6 1.5 1.0 mm
    # the Chopart joint line against the same definition on the phantom's bone surfaces
    assert np.linalg.norm(foot["talonavicular_centre"].value - truth["talonavicular_centre"]) < 0.002   # 0.5 mm
    assert np.linalg.norm(foot["calcaneocuboid_centre"].value - truth["calcaneocuboid_centre"]) < 0.002   # 0.9 mm
    assert _angle(foot["chopart_axis"].value, truth["chopart_axis"]) < 4.0                # 0.4°
    assert foot["calcaneocuboid_centre"].method == "middle of the calcaneocuboid facets"
    assert foot["talonavicular_centre"].method == "middle of the talonavicular facets"


def test_stated_uncertainties_cover_the_phantom_errors(phantom_case):
    """landmarks.json's uncertainties carry the segmentation's systematic floor: a fit's own scatter stated
    0.1 mm for the femoral head (0.3 mm off) and 0.4° for the knee axis (2.3° off)."""
    _, phantom, _, landmarks, _ = phantom_case
    truth = phantom.landmarks
    femur, foot = landmarks["femur"].landmarks, landmarks["foot"].landmarks
    for mark, true in ((femur["femoral_head_centre"], truth["RHJC"]), (femur["femoral_head_centre_superquadric"],
                                                                      truth["RHJC"]),
                       (femur["condyle_centre"], truth["RKJC"]), (foot["ankle_centre"], truth["RAJC"])):
        assert np.linalg.norm(mark.value - true) < 3 * mark.uncertainty, mark.method
    for mark, true in ((femur["knee_axis"], truth["knee_axis"]), (foot["ankle_axis"], truth["ankle_axis"])):
        assert np.radians(_angle(mark.value, true)) < 3 * mark.uncertainty, mark.method


def test_registration_and_fusion_beat_the_centre_transformation(phantom_case):
    from mobilebody.kinematics.footup import footup
    from mobilebody.mri.fusion import footup_with_mri, mri_model
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION

    session, _, _, landmarks, parameters = phantom_case
    model = mri_model(landmarks, session.static, parameters, "R", PHANTOM_ORIENTATION)
    true_hip = session.subject.hip_centre[1]
    assert np.linalg.norm(model.hip_centre["R"] - true_hip) < 0.005                       # measured 0.8 mm
    assert model.registration["geometry_mismatch_m"] < 0.015
    assert model.femur_length["R"][0] == pytest.approx(session.subject.femur_length[1], abs=0.002)
    plain = footup(session.walk, parameters, static=session.static)
    fused = footup_with_mri(session.walk, parameters, model, static=session.static)
    error_plain = np.linalg.norm(plain.model.legs["R"].hip.pelvis - true_hip)
    error_fused = np.linalg.norm(fused.model.legs["R"].hip.pelvis - true_hip)
    assert error_fused < 0.005 and error_fused < 0.5 * error_plain
    entry = fused.model.mri_fusion["per_side"]["R"]["hip_centre"]
    assert 0.5 < entry["mri_weight"] < 1.0                  # the MRI is the more certain source here
    for name in ("femur_length", "tibia_length"):
        assert getattr(fused.model.legs["R"], name) == pytest.approx(
            fused.model.mri_fusion["per_side"]["R"][name]["fused_m"], abs=1e-6)
    # the MRI shank length (knee condyle centre to ankle cylinder centre) and the fused one lie nearer the truth
    # than the motion's median knee-ankle distance, which the knee marker's sliding shortens
    true_tibia = session.subject.tibia_length[1]
    tibia = fused.model.mri_fusion["per_side"]["R"]["tibia_length"]
    assert abs(tibia["mri_m"] - true_tibia) < 0.003
    assert abs(tibia["fused_m"] - true_tibia) < abs(tibia["motion_m"] - true_tibia)


def test_tibial_torsion_fusion_brings_the_axes_nearer_the_truth(phantom_case, flexed_case):
    """The MRI's tibial torsion (condyle axis against talar axis about the tibia-marker line) fused with the
    markers' knee and ankle axis turns: both turns move towards the truth."""
    from dataclasses import replace

    from mobilebody.kinematics.footup import footup
    from mobilebody.kinematics.frames import rotation_angle
    from mobilebody.mri.fusion import footup_with_mri, mri_model, tibial_torsion
    from mobilebody.mri.landmarks import orientation_matrix
    from mobilebody.mri.registration import knee_coupling
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION
    from mobilebody.validation.mri_study import axis_turn_errors

    session, phantom, segmentation, landmarks, parameters = phantom_case
    model = mri_model(landmarks, session.static, parameters, "R", PHANTOM_ORIENTATION)
    plain = footup(session.walk, parameters, static=session.static)
    d_knee, d_ankle = plain.model.legs["R"].d_knee, plain.model.legs["R"].d_ankle
    M, truth = orientation_matrix(PHANTOM_ORIENTATION), phantom.landmarks
    true_torsion = tibial_torsion(M @ truth["RKJC"], M @ truth["knee_axis"], M @ truth["RAJC"],
                                  M @ truth["ankle_axis"], d_knee, d_ankle)
    axes = model.shank_axes["R"]
    mri_torsion = tibial_torsion(axes["knee_centre"], axes["knee_axis"], axes["ankle_centre"], axes["ankle_axis"],
                                 d_knee, d_ankle)
    # within twice its stated σ (3.1°: the knee axis's 1.5° floor and the ankle's 2.7°); measured 0.03° on this
    # subject (3.4° while the talar dome's cylinder took the slices' in-plane edges too)
    assert abs(mri_torsion - true_torsion) < 2 * axes["sd"]
    coupling = knee_coupling(segmentation.surfaces, flexed_case[1], landmarks, "R", PHANTOM_ORIENTATION)
    error_plain = np.hypot(*axis_turn_errors(plain, session))                              # 2.1 / −2.0°
    errors, tibia = [], []
    for mri in (model, replace(model, knee_coupling={"R": coupling})):
        fused = footup_with_mri(session.walk, parameters, mri, static=session.static, plain=plain)
        turns = fused.model.mri_fusion["per_side"]["R"]["axis_turns"]
        np.testing.assert_allclose(np.degrees(fused.model.legs["R"].axis_turns.offsets),
                                   np.subtract(turns["fused_deg"], turns["motion_deg"]), atol=1e-9)
        errors.append(np.hypot(*axis_turn_errors(fused, session)))
        tibia.append(np.sqrt(np.mean(rotation_angle(fused.frames["R tibia_untorsioned"], session.truth["R_tibia_R"])
                                     ** 2)))
    assert turns["pose_change_deg"] > 0.5         # the tibia rotates internally as the knee flexes (1.9°)
    # the extended scan's torsion brings the turns nearer the truth (2.72 -> 1.78°: the fusion weighs the scan's
    # torsion, 3.1°, against the markers' turns; with the torsion 3.4° off it came to 0.44° by a lucky sign); the
    # flexed scan's coupling keeps them nearer than the markers alone
    assert errors[0] < error_plain and errors[1] < error_plain
    assert np.degrees(max(tibia)) < 3.0


def test_bone_poses_carry_the_mri_bones_with_the_segment_frames(phantom_case):
    """Registered onto the true segment frames and joint centres, the MRI femur and tibia move as the phantom's
    bones do: their landmarks land on the true joint centres and their orientation is the true one, both up to
    the landmarks' own errors; with a fitted model they follow its frames."""
    from types import SimpleNamespace

    from mobilebody.kinematics.footup import footup
    from mobilebody.kinematics.frames import rotation_angle
    from mobilebody.mri.registration import bone_poses
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION

    session, phantom, _, landmarks, parameters = phantom_case
    truth, static = session.truth, session.static_truth
    true_fit = SimpleNamespace(frames={"R femur": truth["R_femur_R"], "R tibia": truth["R_tibia_R"]},
                               joint_centres={"RKJC": truth["RKJC"], "RAJC": truth["RAJC"]})
    poses = bone_poses(landmarks, true_fit, "R", PHANTOM_ORIENTATION)
    T = phantom.T_lab_mri
    # the far joint centre of each bone (the near one is the anchor): femoral head 0.3 mm, tibial condyles 1.7 mm
    for bone, owner, name, centre, tolerance in (("femur", "femur", "femoral_head_centre", "RHJC", 0.002),
                                                 ("tibia", "femur", "condyle_centre", "RKJC", 0.003)):
        R, t = poses[bone]
        assert R.shape == (session.walk.n_frames, 3, 3) and t.shape == (session.walk.n_frames, 3)
        lab = np.einsum("tij,j->ti", R, landmarks[owner].landmarks[name].value) + t
        assert np.max(np.linalg.norm(lab - truth[centre], axis=1)) < tolerance, bone
        # the phantom's bone: placed in the scanner from the static trial's first frame, moving with its segment
        R_static = static[f"R_{bone}_R"][0]
        R_true = np.einsum("tij,kj,kl->til", truth[f"R_{bone}_R"], R_static, T[:3, :3])
        assert np.degrees(np.max(rotation_angle(R, R_true))) < 3.0, bone                    # 0.9°, 0.7°
    fit = footup(session.walk, parameters, static=session.static)
    R, t = bone_poses(landmarks, fit, "R", PHANTOM_ORIENTATION)["femur"]
    knee = np.einsum("tij,j->ti", R, landmarks["femur"].landmarks["condyle_centre"].value) + t
    np.testing.assert_allclose(knee, fit.joint_centres["RKJC"], atol=1e-9)


def test_axis_turn_fusion_is_the_weighted_least_squares_solution():
    from mobilebody.mri.fusion import fuse_axis_turns

    rng = np.random.default_rng(4)
    for _ in range(5):
        turns, sd, torsion, torsion_sd = rng.normal(0, 0.1, 2), rng.uniform(0.02, 0.08, 2), rng.normal(0, 0.2), \
            rng.uniform(0.01, 0.08)
        fused, fused_sd = fuse_axis_turns(turns, sd, torsion, torsion_sd)
        # the three measurements k, a and a − k, each divided by its σ, solved by numpy's least squares
        A = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 1.0]]) / np.array([sd[0], sd[1], torsion_sd])[:, None]
        b = np.array([turns[0], turns[1], torsion]) / np.array([sd[0], sd[1], torsion_sd])
        np.testing.assert_allclose(fused, np.linalg.lstsq(A, b, rcond=None)[0], atol=1e-12)
        np.testing.assert_allclose(fused_sd, np.sqrt(np.diag(np.linalg.inv(A.T @ A))), atol=1e-12)


def test_torsion_pose_change_follows_the_knee_rotation():
    """The knee's coupled rotation turns the femur's (knee) axis against the tibia's (ankle) one: the torsion
    measured in the lab about a tibia-marker line 3° off the tibia's long axis, at two knee flexions."""
    from mobilebody.kinematics.frames import angle_about, rot_x, rot_y, rot_z
    from mobilebody.kinematics.pig import clinical_to_rotation
    from mobilebody.mri.fusion import tibial_torsion, torsion_pose_change
    from mobilebody.mri.registration import KneeCoupling

    for side, slope in (("R", 0.2), ("L", -0.15)):
        coupling = KneeCoupling(side, np.array([0.05, 0.02, -0.06]), np.array([0.7, 0.0, 0.0]),
                                np.array([-0.08, slope]))
        R_tibia = rot_z(0.4) @ rot_x(0.1) @ rot_y(-0.2)
        ankle_axis = R_tibia @ rot_x(0.08) @ rot_z(0.35) @ np.array([0.0, 1.0, 0.0])
        line = R_tibia @ rot_x(np.radians(3.0)) @ np.array([0.0, 0.0, 1.0])
        torsion = []
        for flexion in (0.07, 0.45):
            knee = clinical_to_rotation(np.array([flexion, *coupling(np.array(flexion))]), "Knee", side)
            femur_y = (R_tibia @ knee.T)[:, 1]                                  # R_femur = R_tibia Kᵀ
            torsion.append(float(angle_about(femur_y, ankle_axis, line)))
        change = torsion_pose_change(coupling, 0.07, 0.45, side)
        assert abs(change) > np.radians(3.0)
        assert np.degrees(change) == pytest.approx(np.degrees(torsion[1] - torsion[0]), abs=0.1)
    # tibial_torsion: a knee axis and an ankle axis 20° apart about the shank, the marker line through both
    ankle_axis = rot_z(np.radians(20.0)) @ np.array([0.0, -1.0, 0.0])
    torsion = tibial_torsion(np.array([0.0, 0.0, 0.4]), np.array([0.0, -1.0, 0.0]), np.zeros(3), ankle_axis,
                             0.05, 0.05)
    assert np.degrees(torsion) == pytest.approx(20.0, abs=0.5)


def test_gaussian_fusion_is_the_inverse_variance_mean():
    from mobilebody.mri.fusion import gaussian_fusion

    x, sd = gaussian_fusion([1.0, 2.0], 1.0, [3.0, 6.0], 2.0)
    np.testing.assert_allclose(x, [(1 / 1 + 3 / 4) / 1.25, (2 + 6 / 4) / 1.25])
    assert sd == pytest.approx(np.sqrt(1 / 1.25))
    # Monte-Carlo check: the fused estimate of two noisy measurements has the predicted spread
    rng = np.random.default_rng(1)
    a, b = rng.normal(0, 1.0, 20000), rng.normal(0, 3.0, 20000)
    fused, predicted = gaussian_fusion(a, 1.0, b, 3.0)
    assert np.std(fused) == pytest.approx(predicted, rel=0.03)


def test_landmarks_json_round_trip_and_cli(tmp_path, phantom_case):
    import json

    from mobilebody.cli import main
    from mobilebody.mri.fusion import read_landmarks_json
    from mobilebody.synthetic.mri import write_phantom

    _, phantom, _, landmarks, _ = phantom_case
    source = write_phantom(phantom, tmp_path / "mri")
    assert main(["mri", "landmarks", str(source), "--out", str(tmp_path / "lm")]) == 0
    document = json.loads((tmp_path / "lm" / "landmarks.json").read_text())
    assert document["orientation"] == "ALS"
    head = np.array(document["bones"]["femur"]["landmarks"]["femoral_head_centre"]["value"]) / 1000
    np.testing.assert_allclose(head, landmarks["femur"].landmarks["femoral_head_centre"].value, atol=1e-9)
    assert (tmp_path / "lm" / "femoral_head_fit.png").stat().st_size > 10000
    back, orientation = read_landmarks_json(tmp_path / "lm" / "landmarks.json")
    assert orientation == "ALS"
    np.testing.assert_allclose(back["pelvis"].landmarks["RASIS"].value, landmarks["pelvis"].landmarks["RASIS"].value,
                               atol=1e-12)
    # bad input: a missing source, a C3D file, a wrong orientation code — one line, exit 1
    assert main(["mri", "landmarks", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "x")]) == 1
    assert main(["mri", "landmarks", str(source), "--orientation", "RAX", "--out", str(tmp_path / "x")]) == 1
    assert main(["mri", "landmarks", str(source), "--orientation", "RAS", "--out", str(tmp_path / "x")]) == 1


def test_kinematics_with_mri_fusion(tmp_path, phantom_case, flexed_case, capsys):
    import json

    from mobilebody.cli import main
    from mobilebody.synthetic.lab import write_session
    from mobilebody.synthetic.mri import write_phantom

    session, phantom, _, _, _ = phantom_case
    write_session(session, tmp_path)
    source = write_phantom(phantom, tmp_path / "mri")
    args = ["kinematics", str(tmp_path / "walk.c3d"), "--static", str(tmp_path / "static.c3d"), "--subject",
            str(tmp_path / "subject.json"), "--model", "mobilebody", "--no-kinetics", "--mri", str(source),
            "--out", str(tmp_path / "out")]
    assert main(args) == 0
    assert "R knee/ankle axes: MRI tibial torsion" in capsys.readouterr().out
    model = json.loads((tmp_path / "out" / "model.json").read_text())
    assert model["mri_fusion"]["per_side"]["R"]["axis_turns"]["pose_change_deg"] == 0.0     # no flexed scan
    fused = np.array(model["RHJC_pelvis"])
    assert np.linalg.norm(fused - session.subject.hip_centre[1]) < 0.005
    assert model["RHJC_source"] == "given (MRI fusion)"
    assert main(args[:-5] + ["--out", str(tmp_path / "out2")]) == 0          # without --mri: no fusion
    assert main([a if a != "mobilebody" else "pig" for a in args]) == 1        # Plug-in-Gait takes no MRI
    # a flexed-knee scan adds the knee coupling; the knee angles then carry ab/adduction and rotation
    flexed = write_phantom(flexed_case[0], tmp_path / "mri_flexed")
    capsys.readouterr()
    assert main(args[:-2] + ["--mri-flexed", str(flexed), "--out", str(tmp_path / "out3")]) == 0
    printed = capsys.readouterr().out
    scan_flexion = re.search(r"R knee coupling \(flexed-knee scan, ([-\d.]+) deg\)", printed)
    assert scan_flexion and "carried to the walk's knee pose" in printed
    true_flexion = np.degrees(flexed_case[0].landmarks["knee_angles"][0])
    assert float(scan_flexion.group(1)) == pytest.approx(true_flexion, abs=1.0)
    model = json.loads((tmp_path / "out3" / "model.json").read_text())
    slope = model["mri_fusion"]["knee_coupling"]["R"]["slope_deg_per_deg"]
    c = session.model["coupling"]["R"]
    np.testing.assert_allclose(slope, [c[1], c[3]], atol=0.03)
    assert main(["mri", "landmarks", str(source), "--out", str(tmp_path / "lm")]) == 0
    landmarks_json = tmp_path / "lm" / "landmarks.json"
    assert main(args[:-3] + [str(landmarks_json), "--mri-flexed", str(flexed), "--out", str(tmp_path / "o4")]) == 1
    assert "not only its landmarks" in capsys.readouterr().err
    assert main(args[:-3] + [str(source), "--mri-flexed", str(source), "--out", str(tmp_path / "o5")]) == 1
    assert "at least 15 deg" in capsys.readouterr().err


def test_bad_inputs_raise_clear_errors():
    from mobilebody.mri.landmarks import femur_landmarks, orientation_matrix
    from mobilebody.mri.segmentation import segment_bones

    with pytest.raises(MobileBodyError, match="three letters"):
        orientation_matrix("RAA")
    np.testing.assert_array_equal(orientation_matrix("ALS"), np.eye(3))
    with pytest.raises(MobileBodyError, match="only 10 points"):
        femur_landmarks(np.zeros((10, 3)))
    with pytest.raises(MobileBodyError, match="constant intensity"):
        segment_bones(np.zeros((4, 8, 8)), (0.001, 0.001, 0.001), np.zeros(3))
    with pytest.raises(MobileBodyError, match="3-D"):
        segment_bones(np.zeros((8, 8)), (0.001, 0.001, 0.001), np.zeros(3))
    with pytest.raises(MobileBodyError, match="spacing"):
        segment_bones(np.ones((4, 8, 8)), (0.001, -1.0, 0.001), np.zeros(3))
    # a surface that is not a whole femur (a sphere) is refused, not fitted into nonsense
    rng = np.random.default_rng(0)
    sphere = rng.normal(size=(2000, 3))
    sphere = 0.03 * sphere / np.linalg.norm(sphere, axis=1)[:, None]
    with pytest.raises(MobileBodyError, match="not a whole femur"):
        femur_landmarks(sphere)
    assert InputFileError  # the source errors are InputFileErrors (see the CLI test)


def test_icp_recovers_a_rigid_motion_of_a_partial_noisy_surface():
    """Trimmed ICP against an analytic motion: the ICL distal femur turned by 6 deg about an oblique axis and moved
    by 4 mm, 15 % of it cut away and 0.2 mm of noise added, is brought back within 0.1 deg and 0.3 mm."""
    from mobilebody.kinematics.frames import unit
    from mobilebody.mri.registration import icp
    from mobilebody.synthetic.lab import _axis_rotation
    from mobilebody.synthetic.mri import load_icl_bone

    vertices, _ = load_icl_bone("femur_r")
    target = vertices[vertices[:, 2] < np.percentile(vertices[:, 2], 30)]
    R = _axis_rotation(unit(np.array([0.3, 1.0, 0.2])), np.array([np.radians(6.0)]))[0]
    t = np.array([0.004, -0.002, 0.001])
    rng = np.random.default_rng(2)
    source = (target - target.mean(axis=0)) @ R.T + target.mean(axis=0) + t
    source = source[source[:, 0] > np.percentile(source[:, 0], 15)]
    source = source + rng.normal(scale=0.0002, size=source.shape)
    fit = icp(source, target)
    moved = source @ fit.R.T + fit.t
    residual_rotation = fit.R @ R
    angle = np.degrees(np.arccos(np.clip((np.trace(residual_rotation) - 1) / 2, -1, 1)))
    assert angle < 0.1
    centre = target.mean(axis=0)
    expected = (source - t - centre) @ R + centre                   # the exact inverse of the applied motion
    assert np.sqrt(np.mean(np.sum((moved - expected) ** 2, axis=1))) < 0.0003


@pytest.fixture(scope="module")
def flexed_case(phantom_case):
    from mobilebody.mri.segmentation import segment_bones
    from mobilebody.synthetic.mri import KNEE_SCAN_BONES, mri_phantom

    flexed = mri_phantom(phantom_case[0], knee_flexion=np.radians(40.0), bones=KNEE_SCAN_BONES)
    return flexed, segment_bones(flexed.image, flexed.spacing, flexed.origin).surfaces


def test_knee_coupling_from_an_extended_and_a_flexed_scan(phantom_case, flexed_case):
    """A second phantom scan with the knee flexed to 40 deg (the subject's true coupled pose): the knee angles at the
    extended scan and the secondary angles' change per degree of flexion match truth, and the fused MobileBody
    model with that coupling has lower knee ab/adduction and rotation errors than without it."""
    from mobilebody.mri.fusion import footup_with_mri, mri_model
    from mobilebody.mri.registration import knee_coupling
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION

    session, phantom, segmentation, landmarks, parameters = phantom_case
    flexed, flexed_surfaces = flexed_case
    coupling = knee_coupling(segmentation.surfaces, flexed_surfaces, landmarks, "R", PHANTOM_ORIENTATION)
    ext, flex = phantom.landmarks["knee_angles"], flexed.landmarks["knee_angles"]
    assert np.degrees(abs(coupling.extended[0] - ext[0])) < 0.5
    assert np.degrees(abs(coupling.extended[1] - ext[1])) < 0.5           # measured 0.16 deg
    assert np.degrees(abs(coupling.extended[2] - ext[2])) < 2.5           # 1.6 deg (tibial plateau axis)
    # measured 0.018 / 0.021: the condyle axis's 2.2 deg error (femur Y) mixes flexion into the secondary angles
    np.testing.assert_allclose(coupling.slope, (flex[1:] - ext[1:]) / (flex[0] - ext[0]), atol=0.03)
    assert coupling.registration_rms_m["femur"] < 0.001 and coupling.registration_rms_m["tibia"] < 0.002
    model = mri_model(landmarks, session.static, parameters, "R", PHANTOM_ORIENTATION)
    revolute = footup_with_mri(session.walk, parameters, model, static=session.static, planar=True)
    fused = footup_with_mri(session.walk, parameters, model, static=session.static)
    model.knee_coupling["R"] = coupling
    coupled = footup_with_mri(session.walk, parameters, model, static=session.static)
    truth = session.truth["angle_RKneeAngles"]
    error = {name: np.degrees(np.sqrt(np.mean((r.angles["RKneeAngles"] - truth) ** 2, axis=0)))
             for name, r in (("revolute", revolute), ("fused", fused), ("coupled", coupled))}
    # against the revolute knee (secondary angles 0) and against the femur aimed at the 3-D hip centre
    assert np.all(error["coupled"][1:] < 0.6 * error["revolute"][1:]), error
    assert np.all(error["coupled"][1:] < 0.8 * error["fused"][1:]), error
    assert coupled.model.mri_fusion["knee_coupling"]["R"]["slope_deg_per_deg"] == pytest.approx(
        coupling.slope.tolist())
    # two scans of one pose carry no coupling
    with pytest.raises(MobileBodyError, match="at least 15 deg"):
        knee_coupling(segmentation.surfaces, segmentation.surfaces, landmarks, "R", PHANTOM_ORIENTATION)
    with pytest.raises(MobileBodyError, match="no single tibia surface of side R in the flexed scan"):
        knee_coupling(segmentation.surfaces, {"femur": flexed_surfaces["femur"]}, landmarks, "R",
                      PHANTOM_ORIENTATION)


def test_label_bones_finds_an_oblique_tibia():
    """A flexed knee's tibia spans less than 25 cm vertically (0.2 m at 60 deg) but is long and slender along its
    principal axis: it is still the tibia, and the wide pelvis is not taken for a long bone."""
    from mobilebody.mri.segmentation import label_bones

    components = [dict(label=1, volume=3e-4, z_min=0.05, z_max=0.45, length=0.42, elongation=7.0),     # femur
                  dict(label=2, volume=4e-4, z_min=0.38, z_max=0.60, length=0.27, elongation=1.4),     # pelvis
                  dict(label=3, volume=2e-4, z_min=-0.17, z_max=0.04, length=0.38, elongation=6.5),    # tibia
                  dict(label=4, volume=2e-5, z_min=-0.20, z_max=-0.14, length=0.05, elongation=1.3)]   # talus
    names = label_bones(components)
    assert names["femur"] == [1] and names["pelvis"] == [2] and names["tibia"] == [3] and names["talus"] == [4]
    # without the shape entries the vertical extent decides, and the oblique tibia is not a long bone
    plain = [{k: v for k, v in d.items() if k not in ("length", "elongation")} for d in components]
    assert "tibia" not in label_bones(plain)
    # a small subject's hemipelvis reaches below the femoral shaft's upper fifth (phantom subject 11: its ischium 1
    # mm below): it is still pelvis, as it rises above the femoral head; a shank bone beside the tibia is not
    hemipelvis = dict(label=5, volume=1.6e-4, z_min=0.36, z_max=0.58, length=0.24, elongation=1.5)
    fibula = dict(label=6, volume=2.5e-5, z_min=-0.16, z_max=0.03, length=0.19, elongation=9.0)
    names = label_bones(components + [hemipelvis, fibula])
    assert names["pelvis"] == [2, 5] and names["other"] == [6]


def test_knee_coupling_of_a_mirrored_leg_is_the_same(phantom_case, flexed_case):
    """The phantom's right leg mirrored through the mid-sagittal plane is a left leg with the same knee motion;
    Vicon's sign conventions make its knee angles equal, so the left-side coupling matches the right one."""
    from mobilebody.mri.landmarks import extract_landmarks
    from mobilebody.mri.registration import knee_coupling
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION

    _, _, segmentation, landmarks, _ = phantom_case
    flexed_surfaces = flexed_case[1]
    mirror = np.array([1.0, -1.0, 1.0])                          # scanner Y points left
    bones = ("femur", "tibia", "talus", "calcaneus")
    extended_l = {b: segmentation.surfaces[b] * mirror for b in bones}
    flexed_l = {b: flexed_surfaces[b] * mirror for b in ("femur", "tibia")}          # a knee scan
    right = knee_coupling(segmentation.surfaces, flexed_surfaces, landmarks, "R", PHANTOM_ORIENTATION)
    left = knee_coupling(extended_l, flexed_l, extract_landmarks(extended_l, "L", PHANTOM_ORIENTATION), "L",
                         PHANTOM_ORIENTATION)
    np.testing.assert_allclose(left.extended, right.extended, atol=np.radians(0.3))
    np.testing.assert_allclose(left.slope, right.slope, atol=0.01)


def test_foot_landmarks_of_a_mirrored_foot_are_mirrored(phantom_case):
    """The phantom's right foot mirrored through the mid-sagittal plane is a left foot: its ankle cylinder,
    Chopart joint line and contact points are the mirrored right ones, the axes still pointing laterally."""
    from mobilebody.mri.landmarks import foot_landmarks, slice_faces
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION

    _, _, segmentation, landmarks, _ = phantom_case
    mirror = np.array([1.0, -1.0, 1.0])                          # scanner Y points left
    bones = [segmentation.surfaces[b] for b in ("talus", "calcaneus", "forefoot")]
    trochlea = bones[0][slice_faces(segmentation.normals["talus"])]
    left = foot_landmarks(*(b * mirror for b in bones[:2]), "L", PHANTOM_ORIENTATION, bones[2] * mirror,
                          trochlea * mirror).landmarks
    right = landmarks["foot"].landmarks
    for name in ("ankle_centre", "talonavicular_centre", "calcaneocuboid_centre", "hindfoot_contact",
                 "forefoot_medial_contact", "forefoot_lateral_contact"):
        np.testing.assert_allclose(left[name].value, right[name].value * mirror, atol=2e-4, err_msg=name)
    for name in ("ankle_axis", "chopart_axis"):
        np.testing.assert_allclose(left[name].value, right[name].value * mirror, atol=5e-3, err_msg=name)
        assert left[name].value[1] > 0 > right[name].value[1]                     # lateral: +Y left, −Y right


def test_a_talus_cut_off_at_the_head_keeps_the_foot_without_a_chopart_line(phantom_case, tmp_path):
    """A scan that ends in the talar neck: no sphere of a talar head's size fits its front, so the Chopart
    landmarks are left out with a note (in landmarks.json too), and the ankle cylinder and contacts remain."""
    import json

    from mobilebody.mri.fusion import landmarks_to_json
    from mobilebody.mri.landmarks import foot_landmarks
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION

    _, _, segmentation, landmarks, _ = phantom_case
    talus = segmentation.surfaces["talus"]
    cut = talus[talus[:, 0] < talus[:, 0].max() - 0.015]               # scanner X is anterior
    foot = foot_landmarks(cut, segmentation.surfaces["calcaneus"], "R", PHANTOM_ORIENTATION,
                          segmentation.surfaces["forefoot"])
    assert not {"chopart_axis", "talonavicular_centre", "talar_head_centre"} & set(foot.landmarks)
    assert "no sphere of plausible radius" in foot.extra["notes"][0]
    assert np.linalg.norm(foot.landmarks["ankle_centre"].value - landmarks["foot"].landmarks["ankle_centre"].value) \
        < 0.002 and "forefoot_medial_contact" in foot.landmarks
    document = json.loads(json.dumps(landmarks_to_json({"foot": foot}, "cut", PHANTOM_ORIENTATION)))
    assert document["bones"]["foot"]["notes"] == foot.extra["notes"]
    assert "notes" not in landmarks_to_json(landmarks, "whole", PHANTOM_ORIENTATION)["bones"]["foot"]


def test_a_tibia_alone_leaves_the_ankle_out_with_a_note(tmp_path, flexed_case, capsys):
    """A knee scan (femur and tibia, no talus): the plafond's shallow arc gave a cylinder 22 mm off the tibia's axis
    on the ICL tibia (35 mm from STAPLE's ankle centre) and too few points on the phantom's, which failed the whole
    scan; now the tibia's other landmarks stay and the note says why the ankle is missing."""
    import json

    from mobilebody.cli import main
    from mobilebody.mri.landmarks import extract_landmarks, orientation_matrix, tibia_landmarks
    from mobilebody.mri.registration import _scan_frames
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION, load_icl_bone, write_phantom

    icl = tibia_landmarks(load_icl_bone("tibia_r")[0], "R", "RAS")
    assert {"tibia_axis", "knee_axis"} <= set(icl.landmarks) and "ankle_centre" not in icl.landmarks
    assert "off the tibia's axis" in icl.extra["notes"][0]
    knee_scan = extract_landmarks(flexed_case[1], "R", PHANTOM_ORIENTATION)
    assert set(knee_scan) == {"femur", "tibia"} and "ankle_centre" not in knee_scan["tibia"].landmarks
    with pytest.raises(MobileBodyError, match="needs the scan's ankle centre"):
        _scan_frames(knee_scan, "R", orientation_matrix(PHANTOM_ORIENTATION), "knee coupling (extended scan)")
    source = write_phantom(flexed_case[0], tmp_path / "knee_scan")
    capsys.readouterr()
    assert main(["mri", "landmarks", str(source), "--out", str(tmp_path / "lm")]) == 0
    assert "no ankle cylinder from the tibia alone" in capsys.readouterr().out
    document = json.loads((tmp_path / "lm" / "landmarks.json").read_text())
    assert "knee_axis" in document["bones"]["tibia"]["landmarks"] and document["bones"]["tibia"]["notes"]


def test_pelvis_alone_finds_both_acetabula():
    """A pelvis-only scan has no femoral head to seed the acetabulum search; the regression's seed lay 28 mm from
    the right cup of this subject at 2 × 2 × 2 mm, and the search settled on a wall 27.7 mm off.  The left cup,
    mirrored, seeds a second search."""
    from mobilebody.mri.landmarks import pelvis_landmarks
    from mobilebody.mri.segmentation import segment_bones
    from mobilebody.synthetic import generate
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION, mri_phantom

    phantom = mri_phantom(generate(2, strides=4), spacing=(0.002, 0.002, 0.002), bones=("pelvis",))
    surfaces = segment_bones(phantom.image, phantom.spacing, phantom.origin, names=False).surfaces
    pelvis = pelvis_landmarks(np.vstack(list(surfaces.values())), PHANTOM_ORIENTATION).landmarks
    for side in "LR":
        assert np.linalg.norm(pelvis[side + "HJC"].value - phantom.landmarks[side + "HJC"]) < 0.0015, side


def test_the_phantom_as_a_dicom_series_gives_the_npz_landmarks(tmp_path, phantom_case):
    """The phantom written as an axial LPS DICOM series (its true geometry, files in shuffled order) and read back:
    the femoral head centre, head radius and femur length equal the scanner-frame image's within 0.1 mm once both
    are in one frame (measured: 1e-8 mm, the same voxels on permuted axes)."""
    pytest.importorskip("pydicom")
    from mobilebody.mri.landmarks import orientation_matrix
    from mobilebody.mri.sources import load_mri_source
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION, write_phantom_dicom

    _, phantom, _, landmarks, _ = phantom_case
    n = phantom.image.shape[0]
    names = [f"slice_{k:04d}.dcm" for k in np.random.default_rng(0).permutation(n)]
    write_phantom_dicom(phantom, tmp_path / "dicom", names=names)
    source = load_mri_source(tmp_path / "dicom")
    assert source.kind == "DICOM series" and source.orientation == "LPS"
    to_patient = {"npz": orientation_matrix(PHANTOM_ORIENTATION), "dicom": orientation_matrix("LPS")}
    npz, dicom = landmarks["femur"].landmarks, source.landmarks["femur"].landmarks
    head = to_patient["npz"] @ npz["femoral_head_centre"].value
    assert np.linalg.norm(to_patient["dicom"] @ dicom["femoral_head_centre"].value - head) < 1e-4
    for name in ("femoral_head_radius", "femur_length"):
        assert abs(float(dicom[name].value) - float(npz[name].value)) < 1e-4, name
    pelvis = source.landmarks["pelvis"].landmarks
    np.testing.assert_allclose(to_patient["dicom"] @ pelvis["RASIS"].value,
                               to_patient["npz"] @ landmarks["pelvis"].landmarks["RASIS"].value, atol=1e-4)
