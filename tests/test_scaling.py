"""``mobilebody.model.muscles.scaling.scale_model`` against OpenSim 4.6's ScaleTool on the generic Gait2392 model.

The fixture, ``gait2392_scaling.npz``, is written by ``data/opensim-models/reference/make_scaling_reference.py``
(its docstring explains every array): two ScaleTool runs (uniform factors as the C3D route gives them, and
non-uniform factors on five bodies), manual scales, preserved mass distribution, subject mass 72.3 kg.  Each
tolerance below is the largest error seen, rounded up by a wide margin, with its cause: the scaled model's
numbers agree with OpenSim's to round-off (≤ 6e-16 relative, ≤ 1.1e-15 m); the moment arms agree to ≤ 2e-15 m
with ``MusclePaths.moment_arms`` analytic and to ≤ 7e-10 m with its earlier central differences (the same errors
as on OpenSim's own scaled file read back), so their tolerance allows either.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mobilebody.io.osim import read_osim
from mobilebody.model.muscles.paths import muscle_paths
from mobilebody.model.muscles.scaling import scale_model

ROOT = Path(__file__).parents[1]
FIXTURE = ROOT / "data/opensim-models/reference/gait2392_scaling.npz"
MODEL = ROOT / "mobilebody/io/opensim_models/gait2392_thelen2003muscle.osim"
RUNS = ("uniform", "nonuniform")
RTOL_ROUNDOFF = 1e-12       # masses, inertias: relative to each body's largest value (seen 6e-16)
ATOL_ROUNDOFF_M = 1e-12     # mass centres, joint frames, l_opt, l_ts, path lengths, body origins, m (seen 1.1e-15)
ATOL_MOMENT_ARM_M = 5e-9    # moment arms vs OpenSim's computeMomentArm, m (seen 1.9e-15; 6.6e-10 by differences)


@pytest.fixture(scope="module")
def ref():
    with np.load(FIXTURE) as data:
        return {key: data[key] for key in data.files}


@pytest.fixture(scope="module")
def generic():
    return read_osim(MODEL)


@pytest.fixture(scope="module")
def scaled(ref, generic):
    names = list(ref["body_names"])
    assert names == [b.name for b in generic.bodies]
    return {run: scale_model(generic, {n: tuple(f) for n, f in zip(names, ref[f"{run}_factors"])},
                             float(ref["subject_mass"])) for run in RUNS}


def _relative(ours: np.ndarray, theirs: np.ndarray) -> float:
    """Largest |difference| of each body's values over that body's largest |value|."""
    axes = tuple(range(1, theirs.ndim))
    if not axes:
        return float((np.abs(ours - theirs) / np.abs(theirs)).max())
    return float((np.abs(ours - theirs).max(axis=axes) / np.abs(theirs).max(axis=axes)).max())


def test_fixture_matches_the_model(ref, generic):
    assert list(ref["joint_names"]) == [j.name for j in generic.joints]
    assert list(ref["coordinate_names"]) == list(generic.coordinate_names)
    assert list(ref["muscle_names"]) == list(generic.muscle_names)
    np.testing.assert_array_equal(ref["generic_mass"], [b.mass for b in generic.bodies])


@pytest.mark.parametrize("run", RUNS)
def test_inertial_properties(ref, scaled, run):
    bodies = scaled[run].bodies
    mass = np.array([b.mass for b in bodies])
    assert _relative(mass, ref[f"{run}_mass"]) <= RTOL_ROUNDOFF
    assert abs(mass.sum() - float(ref["subject_mass"])) <= 1e-12 * float(ref["subject_mass"])
    centres = np.array([b.mass_center for b in bodies])
    assert np.abs(centres - ref[f"{run}_mass_center"]).max() <= ATOL_ROUNDOFF_M
    assert _relative(np.array([b.inertia for b in bodies]), ref[f"{run}_inertia"]) <= RTOL_ROUNDOFF


@pytest.mark.parametrize("run", RUNS)
def test_joint_frames(ref, scaled, run):
    joints = scaled[run].joints
    parent = np.array([j.parent_frame.translation for j in joints])
    child = np.array([j.child_frame.translation for j in joints])
    assert np.abs(parent - ref[f"{run}_parent_translation"]).max() <= ATOL_ROUNDOFF_M
    assert np.abs(child - ref[f"{run}_child_translation"]).max() <= ATOL_ROUNDOFF_M


@pytest.mark.parametrize("run", RUNS)
def test_muscle_length_properties(ref, scaled, run):
    muscles = scaled[run].muscles
    for key in ("optimal_fiber_length", "tendon_slack_length"):
        ours = np.array([m.properties[key] for m in muscles])
        assert np.abs(ours - ref[f"{run}_{key}"]).max() <= ATOL_ROUNDOFF_M, key


@pytest.mark.parametrize("run", RUNS)
def test_paths_at_random_poses(ref, scaled, run):
    paths = muscle_paths(scaled[run])
    q = ref["q"]
    assert np.abs(paths.lengths(q) - ref[f"{run}_lengths"]).max() <= ATOL_ROUNDOFF_M
    columns = [paths.skeleton.coordinates.index(c) for c in ref["moment_arm_coordinates"]]
    arms = paths.moment_arms(q)[:, :, columns]
    assert np.abs(arms - ref[f"{run}_moment_arms"]).max() <= ATOL_MOMENT_ARM_M
    origins = paths.skeleton.poses(q).origin[:, 1:]          # body 0 is ground
    assert np.abs(origins - ref[f"{run}_body_origins"]).max() <= ATOL_ROUNDOFF_M


def test_unit_factors_change_nothing(generic):
    same = scale_model(generic, {b.name: 1.0 for b in generic.bodies})
    for ours, theirs in zip(same.bodies, generic.bodies):
        assert ours.mass == theirs.mass
        np.testing.assert_array_equal(ours.mass_center, theirs.mass_center)
        np.testing.assert_array_equal(ours.inertia, theirs.inertia)
    for ours, theirs in zip(same.joints, generic.joints):
        np.testing.assert_array_equal(ours.parent_frame.translation, theirs.parent_frame.translation)
        np.testing.assert_array_equal(ours.child_frame.translation, theirs.child_frame.translation)
    for ours, theirs in zip(same.muscles, generic.muscles):
        assert ours.properties == theirs.properties
    q = np.array([[c.default for c in generic.coordinates]])
    q = np.vstack([q, q + 0.3])
    np.testing.assert_array_equal(muscle_paths(same).lengths(q), muscle_paths(generic).lengths(q))


def test_without_mass_keeps_masses_and_leaves_the_input_alone(generic):
    before = [(b.mass, b.mass_center.copy(), b.inertia.copy()) for b in generic.bodies]
    scaled = scale_model(generic, {"femur_r": 1.1, "tibia_r": (0.9, 1.1, 1.0)})
    femur = [b.name for b in generic.bodies].index("femur_r")
    assert [b.mass for b in scaled.bodies] == [b.mass for b in generic.bodies]
    np.testing.assert_allclose(scaled.bodies[femur].inertia, 1.21 * generic.bodies[femur].inertia, rtol=1e-15)
    for body, (mass, centre, inertia) in zip(generic.bodies, before):
        assert body.mass == mass
        np.testing.assert_array_equal(body.mass_center, centre)
        np.testing.assert_array_equal(body.inertia, inertia)


def test_unknown_body_is_named(generic):
    with pytest.raises(ValueError, match="femur_x"):
        scale_model(generic, {"femur_r": 1.0, "femur_x": 1.1})
    with pytest.raises(ValueError, match="ground"):
        scale_model(generic, {"ground": 1.1})


@pytest.mark.parametrize("factor", [0.0, -1.0, (1.0, 0.0, 1.0), (1.0, -0.5, 1.0), float("nan"), float("inf")])
def test_non_positive_factor_is_refused(generic, factor):
    with pytest.raises(ValueError, match="tibia_l"):
        scale_model(generic, {"tibia_l": factor})


def test_bad_factor_shape_and_mass_are_refused(generic):
    with pytest.raises(ValueError, match="three"):
        scale_model(generic, {"tibia_l": (1.0, 1.0)})
    with pytest.raises(ValueError, match="mass"):
        scale_model(generic, {"tibia_l": 1.0}, mass=0.0)
