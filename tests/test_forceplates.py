"""Force plates: against ezc3d's independent implementation, quiet standing, COP inside the plates."""

from __future__ import annotations

import ezc3d
import numpy as np
import pytest
from conftest import DATA, all_c3d_files

from mobilebody.io import read_c3d
from mobilebody.trial import _centred_decimate

PLATE_FILES = [f for f in all_c3d_files() if read_c3d(f, force_plates=True).force_plates is not None]


@pytest.mark.parametrize("path", [f for f in PLATE_FILES if set(read_c3d(f).force_plates.types) <= {2, 4}],
                         ids=lambda p: p.name)
def test_type2_type4_equal_ezc3d(path):
    """ezc3d's C++ ForcePlatform module is a second implementation of TYPE 2 and 4 (CAL_MATRIX)."""
    trial = read_c3d(path)
    plates = trial.force_plates
    raw = ezc3d.c3d(str(path), extract_forceplat_data=True)
    for p, reference in enumerate(raw["data"]["platform"]):
        length = {"mm": 1e-3, "m": 1.0}[reference["unit_position"]]
        np.testing.assert_allclose(plates.force[:, p], reference["force"].T, rtol=0, atol=1e-9)
        np.testing.assert_allclose(plates.moment[:, p], reference["moment"].T * length, rtol=0, atol=1e-9)
        loaded = np.abs(plates.vertical_force[:, p]) > 50
        np.testing.assert_allclose(plates.cop[loaded, p], reference["center_of_pressure"].T[loaded] * length,
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(plates.corners[p], reference["corners"].T * length, rtol=0, atol=1e-12)


def test_type4_calibration_matrix_is_applied():
    path = DATA / "c3d-org/sample00-innovative-sports-training/Gait_with_EMG.c3d"
    trial = read_c3d(path)
    assert trial.force_plates.types == (4, 4)
    # README: Fz ~ 714 N peak after the calibration matrix; the raw amplifier channels are not newtons
    peak = np.nanmax(trial.force_plates.vertical_force, axis=0)
    assert peak == pytest.approx([714, 713], abs=5)
    raw_fz = trial.analog[:, trial.analog_labels.index("F1Z")]
    assert np.abs(raw_fz).max() < 0.5 * peak[0]


@pytest.mark.parametrize("name, mass_from_file", [("btkdata/FunctionalStatic.c3d", True),
                                                  ("btkdata/PiG_Calibration-FlatFoot-Full.c3d", True)])
def test_quiet_standing_weighs_the_subject(name, mass_from_file):
    trial = read_c3d(DATA / name)
    weight = trial.subject["Bodymass"] * 9.81
    total = trial.force_plates.vertical_force.sum(axis=1)
    assert total.mean() == pytest.approx(weight, rel=0.03)
    # horizontal forces are small while standing
    assert np.abs(trial.force_plates.force[..., :2].sum(axis=1)).mean() < 0.05 * weight


# The pycgm trial is a stair descent: the steps stand on the plates, so the contact surface lies above the
# plate plane and the COP computed on that plane may leave the plate outline (by up to 40 mm there).
LEVEL_PLATE_FILES = [f for f in PLATE_FILES if f.name != "Movement_trial.c3d"
                     and (read_c3d(f).force_plates.vertical_force > 100).any()]


@pytest.mark.parametrize("path", LEVEL_PLATE_FILES, ids=lambda p: p.name)
def test_cop_within_plate_during_stance(path):
    plates = read_c3d(path).force_plates
    margin = 0.02  # m; COP noise at the edges of the contact
    stance = 0
    for p in range(plates.n_plates):
        loaded = plates.vertical_force[:, p] > 100
        if not loaded.any():
            continue
        stance += loaded.sum()
        local = np.einsum("ji,tj->ti", plates.rotation[p], plates.cop[loaded, p] - plates.centre[p])
        corners = np.einsum("ji,cj->ci", plates.rotation[p], plates.corners[p] - plates.centre[p])
        half = np.abs(corners).max(axis=0)
        assert (np.abs(local[:, :2]) <= half[:2] + margin).all(), f"plate {p + 1}"
        np.testing.assert_allclose(local[:, 2], 0, atol=1e-9)   # on the surface plane
    assert stance > 0


def test_kistler_type3_cop_under_the_stance_foot():
    """Independent physical check of the TYPE 3 decoding: the COP lies under the foot on the plate."""
    trial = read_c3d(DATA / "c3d-org/sample26-qualisys/Walking_Hybrid_1_1.c3d")
    plates = trial.force_plates_at_marker_rate()
    assert plates.types == (3, 3)
    assert np.nanmax(plates.vertical_force) == pytest.approx(1030, abs=15)   # README: peak ~ 1030 N
    for p in range(2):
        stance = plates.vertical_force[:, p] > 200
        distances = []
        for side in "LR":
            foot = np.nanmean([trial.marker(f"{side}_{m}")[stance] for m in ("HEEL", "MT_1", "MT_5")], axis=0)
            distances.append(np.nanmean(np.linalg.norm((plates.cop[stance, p] - foot)[:, :2], axis=1)))
        assert min(distances) < 0.10       # the stance foot: within 10 cm of the heel/MT centroid on average
        assert max(distances) > 0.30       # the other foot is far away


def test_free_moment_is_normal_to_the_plate():
    plates = read_c3d(DATA / "pycgm/Movement_trial.c3d").force_plates
    for p in range(plates.n_plates):
        loaded = plates.vertical_force[:, p] > 100
        local = np.einsum("ji,tj->ti", plates.rotation[p], plates.free_moment[loaded, p])
        np.testing.assert_allclose(local[:, :2], 0, atol=1e-9)
        # the wrench about the centre equals the wrench at the COP
        arm = plates.cop[loaded, p] - plates.centre[p]
        np.testing.assert_allclose(plates.moment[loaded, p],
                                   np.cross(arm, plates.force[loaded, p]) + plates.free_moment[loaded, p], atol=1e-9)


def test_marker_rate_resampling_is_centred_mean():
    trial = read_c3d(DATA / "btkdata/PiG_Motion-FlatFoot-Full.c3d")
    at_analog, at_markers = trial.force_plates, trial.force_plates_at_marker_rate()
    n = trial.analog_per_frame
    assert n == 10 and at_markers.n_samples == trial.n_frames and at_markers.rate == trial.rate
    i = 150
    window = at_analog.force[i * n - n // 2: i * n - n // 2 + n]
    np.testing.assert_allclose(at_markers.force[i], window.mean(axis=0), rtol=1e-12)
    # naive loop as the reference for the vectorised version, including truncated end windows
    x = np.random.default_rng(3).normal(size=(95, 2, 3))
    reference = np.array([x[max(k * 10 - 5, 0): k * 10 + 5].mean(axis=0) for k in range(10)])
    np.testing.assert_allclose(_centred_decimate(x, 10, 10), reference, rtol=1e-12)


def test_cop_undefined_below_threshold():
    trial = read_c3d(DATA / "c3d-org/sample09/VER4C3D.c3d", cop_threshold=30.0)
    plates = trial.force_plates
    light = np.abs(plates.vertical_force) < 30.0
    assert light.any() and np.isnan(plates.cop[light]).all()
    assert np.isfinite(plates.cop[~light]).all()
