"""The femoral head's fit chosen by the halves rule, and the foot's contact circles (paper §4.2, §4.4) against
analytic surfaces and the phantom's truth."""

from __future__ import annotations

import numpy as np
import pytest

from mobilebody.errors import MobileBodyError

MM = 0.001
ICL_HIP = np.array([80.24, -26.64, 18.37]) * MM       # data/staple-icl-mri/README.md (STAPLE, MRI frame)
CONTACTS = ("hindfoot_contact", "forefoot_medial_contact", "forefoot_lateral_contact")


def _ellipsoid_cap(rng, centre, semi_axes, pole, n, noise, max_polar_deg=110.0):
    """``n`` points on an ellipsoid (semi-axes along x, y, z of a frame whose z is ``pole``) within ``max_polar_deg``
    of the pole, moved along the surface normal by Gaussian ``noise`` (m)."""
    from scipy.spatial.transform import Rotation

    cos_polar = rng.uniform(np.cos(np.radians(max_polar_deg)), 1.0, n)
    azimuth = rng.uniform(0.0, 2 * np.pi, n)
    sin_polar = np.sqrt(1.0 - cos_polar ** 2)
    local = np.column_stack([sin_polar * np.cos(azimuth), sin_polar * np.sin(azimuth), cos_polar]) * semi_axes
    normal = local / semi_axes ** 2
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    local += rng.normal(scale=noise, size=n)[:, None] * normal
    R = Rotation.align_vectors([pole], [[0.0, 0.0, 1.0]])[0].as_matrix()
    return centre + local @ R.T


def test_head_fit_rule_on_the_icl_femur():
    from mobilebody.datasets import data_dir
    from mobilebody.io.surfaces import read_bone_folder
    from mobilebody.mri.landmarks import HEAD_HALVES_AGREE, femur_landmarks

    femur = femur_landmarks(read_bone_folder(data_dir() / "staple-icl-mri" / "npz")["femur_r"].points, "R", "RAS")
    record, marks = femur.extra["head_fit"], femur.landmarks
    assert record["chosen"] in ("sphere", "superquadric")
    chosen = marks[f"femoral_head_centre_{record['chosen']}"]
    np.testing.assert_array_equal(marks["femoral_head_centre"].value, chosen.value)
    assert marks["femoral_head_centre"].method.startswith(record["chosen"] + " (halves agree to")
    assert np.linalg.norm(marks["femoral_head_centre"].value - ICL_HIP) < 0.001      # measured 0.42 mm (sphere)
    for model in ("sphere", "superquadric"):
        assert np.isfinite(record[f"{model}_disagreement_sigma"]) and record[f"{model}_disagreement_sigma"] > 0
        assert record[f"{model}_supported_sd"] >= marks[f"femoral_head_centre_{model}"].uncertainty
    assert record[f"{record['chosen']}_disagreement_sigma"] <= HEAD_HALVES_AGREE
    # the femur frame and length start at the chosen centre
    np.testing.assert_allclose(femur.origin, marks["femoral_head_centre"].value, atol=1e-12)


def test_head_fit_rule_on_a_sphere_cap_and_an_ellipsoid_cap():
    """A noisy sphere cap supports the sphere; on an ellipsoidal cap (24/24/30 mm, long axis along the opening) the
    sphere's halves disagree by many σ, and the superquadric is chosen and lies nearer the true centre."""
    from mobilebody.mri.fitting import fit_sphere
    from mobilebody.mri.landmarks import HEAD_HALVES_AGREE, _femoral_head

    centre, pole = np.array([0.01, 0.08, 0.90]), np.array([0.1, 0.6, 0.75]) / np.linalg.norm([0.1, 0.6, 0.75])
    sphere = _ellipsoid_cap(np.random.default_rng(1), centre, np.full(3, 24.0 * MM), pole, 1200, 0.3 * MM)
    marks, record = _femoral_head(sphere, fit_sphere(sphere))
    assert record["sphere_disagreement_sigma"] < 1.0                                  # seeds 0–9: 0.07–0.21σ
    assert record["chosen"] == "sphere" and marks["femoral_head_centre"].method.startswith("sphere")
    assert np.linalg.norm(marks["femoral_head_centre"].value - centre) < 0.2 * MM
    # seeds 0–9: the sphere's halves 8.1–8.9σ apart; the superquadric's 0.5–1.7σ, once 3.4σ (seed 8: the sphere
    # is kept, 3.3 mm off, as neither fit is supported)
    ellipsoid = _ellipsoid_cap(np.random.default_rng(1), centre, np.array([24.0, 24.0, 30.0]) * MM, pole, 1200,
                               0.3 * MM)
    marks, record = _femoral_head(ellipsoid, fit_sphere(ellipsoid))
    assert record["sphere_disagreement_sigma"] > 2 * HEAD_HALVES_AGREE
    assert record["superquadric_disagreement_sigma"] <= HEAD_HALVES_AGREE
    assert record["chosen"] == "superquadric"
    errors = {m: np.linalg.norm(marks[f"femoral_head_centre_{m}"].value - centre) for m in ("sphere", "superquadric")}
    assert errors["superquadric"] < 0.5 * MM < 2 * MM < errors["sphere"], errors     # measured 0.1 / 3.7 mm
    assert "sphere" in marks["femoral_head_centre"].method.split(";")[-1]            # the other fit's figure


def test_contact_circle_on_a_cylinder_and_a_sphere():
    """The lower outline of a cylinder (axis across the foot, 12 mm) and of a sphere (20 mm), the foot's forward
    direction oblique to the axes: radius and centre within 0.5 mm; a flat sole has no circle."""
    from mobilebody.mri.landmarks import _contact_circle

    rng = np.random.default_rng(3)
    forward = np.array([np.cos(0.4), np.sin(0.4), 0.0])
    across = np.cross([0.0, 0.0, 1.0], forward)
    centre = np.array([0.05, -0.02, 0.03])
    angle = rng.uniform(0, 2 * np.pi, 6000)
    width = rng.uniform(-0.015, 0.015, 6000)
    cylinder = centre + 0.012 * (np.cos(angle)[:, None] * forward + np.sin(angle)[:, None] * [0.0, 0.0, 1.0]) \
        + width[:, None] * across
    direction = rng.normal(size=(20000, 3))
    sphere = centre + 0.020 * direction / np.linalg.norm(direction, axis=1)[:, None]
    for points, radius in ((cylinder, 0.012), (sphere, 0.020)):
        points = points + rng.normal(scale=0.05 * MM, size=points.shape)
        contact = points[np.argmin(points[:, 2])]
        circle = _contact_circle(points, contact, forward, "heel")
        assert float(circle["heel_radius"].value) == pytest.approx(radius, abs=0.5 * MM)
        # the circle lies in the sagittal plane through the contact point: its centre right above it
        assert np.linalg.norm(circle["heel_circle"].value - contact - [0.0, 0.0, radius]) < 0.5 * MM
        assert circle["heel_radius"].kind == "length" and circle["heel_circle"].kind == "point"
        assert 0 < circle["heel_radius"].uncertainty < 2 * MM
    flat = np.column_stack([rng.uniform(-0.03, 0.03, (3000, 2)), rng.normal(scale=0.05 * MM, size=3000)])
    with pytest.raises(MobileBodyError, match="no circle"):
        _contact_circle(flat, flat[np.argmin(flat[:, 2])], forward)


@pytest.fixture(scope="module")
def foot_phantom():
    """A phantom of the foot bones alone (voxelises in a few seconds) with its truth."""
    from mobilebody.mri.sources import split_calcaneus
    from mobilebody.synthetic import generate
    from mobilebody.synthetic.mri import mri_phantom

    phantom = mri_phantom(generate(0, strides=2), bones=("talus_r", "calcn_r"))
    calcaneus, others = split_calcaneus(*phantom.meshes["calcn_r"], phantom.meshes["talus_r"][0])
    return phantom, {"talus": phantom.meshes["talus_r"], "calcaneus": calcaneus, "forefoot": others}


def test_phantom_contact_truth_against_the_placed_meshes(foot_phantom):
    """The truth of the contacts and their circles is extract_landmarks's definition on the placed meshes, in the
    frame extract_landmarks returns (the scanner's): resampled surfaces give it again."""
    from mobilebody.io.surfaces import sample_surface
    from mobilebody.mri.landmarks import extract_landmarks
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION

    phantom, bones = foot_phantom
    truth = phantom.landmarks
    surfaces = {"talus": sample_surface(*bones["talus"], spacing=0.0005, seed=1),
                "calcaneus": sample_surface(*bones["calcaneus"], spacing=0.0005, seed=1),
                "forefoot": np.vstack([sample_surface(*shell, spacing=0.0005, seed=1) for shell in bones["forefoot"]])}
    foot = extract_landmarks(surfaces, "R", PHANTOM_ORIENTATION)["foot"].landmarks
    for name in CONTACTS:
        assert np.linalg.norm(foot[name].value - truth[name]) < 0.001, name                  # 0.1–0.6 mm
    for name in CONTACTS[:2]:
        assert float(foot[name + "_radius"].value) == pytest.approx(truth[name + "_radius"], abs=0.001)  # < 0.4 mm
        assert np.linalg.norm(foot[name + "_circle"].value - truth[name + "_circle"]) < 0.001, name
        assert 0.005 < truth[name + "_radius"] < 0.025                                      # 10–15 mm
        assert truth[name + "_circle"][2] > truth[name][2] + 0.5 * truth[name + "_radius"]
    # the ICL scan cuts the fore foot off flat under the fifth metatarsal: no circle there
    assert "forefoot_lateral_contact_radius" not in truth and "forefoot_lateral_contact_radius" not in foot


def test_phantom_contact_circles_from_the_voxelised_foot(foot_phantom):
    """The segmentation route on the voxelised foot (2 × 2 × 4 mm): contact points within 3 mm of the truth, the
    heel's radius within 2 mm, the first metatarsal head's within 1.5 mm (measured 1.7 / 2.3 mm, +0.3 / −0.5 mm;
    on the whole phantoms of seeds 0–3 the points 0.2–2.6 mm, the radii −1.3 to +1.4 and −0.6 to −0.2 mm)."""
    from scipy.spatial import cKDTree

    from mobilebody.mri.landmarks import foot_landmarks
    from mobilebody.mri.segmentation import segment_bones
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION

    phantom, bones = foot_phantom
    truth = phantom.landmarks
    # without the long bones label_bones names no foot bone: each component goes to the mesh it lies on
    segmentation = segment_bones(phantom.image, phantom.spacing, phantom.origin, names=False)
    trees = {bone: cKDTree(np.vstack([v for v, _ in (m if bone == "forefoot" else [m])]))
             for bone, m in bones.items()}
    parts = {bone: [] for bone in bones}
    for points in segmentation.surfaces.values():
        parts[min(trees, key=lambda bone: np.median(trees[bone].query(points)[0]))].append(points)
    foot = foot_landmarks(*(np.vstack(parts[b]) for b in ("talus", "calcaneus")), "R", PHANTOM_ORIENTATION,
                          np.vstack(parts["forefoot"])).landmarks
    for name, tolerance in (("hindfoot_contact", 0.002), ("forefoot_medial_contact", 0.0015)):
        assert np.linalg.norm(foot[name].value - truth[name]) < 0.003, name
        assert float(foot[name + "_radius"].value) == pytest.approx(truth[name + "_radius"], abs=tolerance), name
        assert np.linalg.norm(foot[name + "_circle"].value - truth[name + "_circle"]) < 0.004, name


def test_metatarsal_contacts_ignore_uneven_sampling(foot_phantom):
    """The first and fifth metatarsal heads are taken from the fore foot's medial and lateral thirds of its area,
    not of its points: sampling the lateral half four times as densely (as a segmentation's slices and faces
    sample unevenly) leaves the first metatarsal contact where the even sampling puts it."""
    from mobilebody.io.surfaces import sample_surface
    from mobilebody.mri.landmarks import foot_landmarks
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION

    _, bones = foot_phantom
    talus, calcaneus = (sample_surface(*bones[b], spacing=0.001, seed=2) for b in ("talus", "calcaneus"))
    forefoot = np.vstack([sample_surface(*shell, spacing=0.001, seed=2) for shell in bones["forefoot"]])
    even = foot_landmarks(talus, calcaneus, "R", PHANTOM_ORIENTATION, forefoot).landmarks
    # the phantom's right foot: lateral is −y in the scanner (PHANTOM_ORIENTATION), the heads lie in front
    lateral_half = forefoot[forefoot[:, 1] < np.median(forefoot[:, 1])]
    rng = np.random.default_rng(5)
    dense = np.vstack([forefoot] + [lateral_half + rng.normal(scale=0.0003, size=lateral_half.shape)
                                    for _ in range(3)])
    uneven = foot_landmarks(talus, calcaneus, "R", PHANTOM_ORIENTATION, dense).landmarks
    medial = "forefoot_medial_contact"
    assert np.linalg.norm(uneven[medial].value - even[medial].value) < 0.001
    assert np.linalg.norm(uneven[medial + "_circle"].value - even[medial + "_circle"].value) < 0.001


def test_too_few_dome_faces_fall_back_to_the_whole_talus(foot_phantom):
    """A small talus in thick slices can leave fewer faces between slices than a cylinder needs (195 on phantom
    20): the ankle axis then comes from all the talus's points, with a note, instead of an error."""
    from mobilebody.io.surfaces import sample_surface
    from mobilebody.mri.landmarks import MIN_SURFACE_POINTS, foot_landmarks
    from mobilebody.synthetic.mri import PHANTOM_ORIENTATION

    _, bones = foot_phantom
    talus, calcaneus = (sample_surface(*bones[b], spacing=0.001, seed=3) for b in ("talus", "calcaneus"))
    plain = foot_landmarks(talus, calcaneus, "R", PHANTOM_ORIENTATION)
    few = foot_landmarks(talus, calcaneus, "R", PHANTOM_ORIENTATION, trochlea=talus[:MIN_SURFACE_POINTS - 5])
    np.testing.assert_allclose(few.landmarks["ankle_axis"].value, plain.landmarks["ankle_axis"].value)
    assert any("too few for the ankle axis" in note for note in few.extra["notes"])
