"""The fast Plug-in-Gait (issue 30: component-first arrays, windows of frames, outputs written in place) against a
time-first reference written with the shared conventions (``conventions``, ``frames``) the way the model was
written before: every output the same to 1e-12 on the bundled trials and on the edge cases (NaN gaps, a window
boundary, the mid-PSIS pelvis, non-zero offsets, one frame, wrapping angles), and the same errors."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import DATA

from mobilebody.errors import MissingMarkersError
from mobilebody.io import read_c3d, read_subject
from mobilebody.kinematics import PigParameters, calibrate, pig, plug_in_gait
from mobilebody.kinematics.conventions import (
    MIRROR,
    SIDES,
    bone_points,
    flat_heel,
    leg_angles,
    leg_bones,
    model_markers,
    pelvis_frame,
    sacrum_marker,
)
from mobilebody.kinematics.frames import (
    axes,
    cardan_yxz,
    chord,
    long_axis_frame,
    relative,
    rot_x,
    rot_y,
    rot_z,
    to_lab,
    unit,
    unwrap_angles,
    unwrap_angles_in_place,
)

ATOL = 1e-12
NEEDED = pig.REQUIRED_MARKERS + ("LHEE", "RHEE")


# ------------------------------------------------------------------------------------------ the reference
def _reference_legs(m, R_pelvis, origin, p, depth):
    legs = {}
    for i, side in enumerate(SIDES):
        hjc = to_lab(R_pelvis, origin, pig.hip_joint_centre_local(p, side, depth))
        mirror = MIRROR[side]
        kjc = chord(m[side + "KNE"], hjc, m[side + "THI"], (p.knee_width[i] + p.marker_diameter) / 2,
                    -mirror * p.thigh_rotation[i])
        ajc = chord(m[side + "ANK"], kjc, m[side + "TIB"], (p.ankle_width[i] + p.marker_diameter) / 2,
                    -mirror * p.shank_rotation[i])
        frames = []
        for top, bottom, marker in ((hjc, kjc, m[side + "KNE"]), (kjc, ajc, m[side + "ANK"])):
            z = unit(top - bottom)
            normal = np.cross(marker - top, z)
            x = unit(normal if side == "L" else -normal)
            frames.append(axes(x, np.cross(z, x), z))
        femur, tibia = frames
        legs[side] = dict(hjc=hjc, kjc=kjc, ajc=ajc, femur=femur, tibia=tibia,
                          untorsioned=tibia @ rot_z(mirror * p.tibial_torsion[i]))
    return legs


def _reference_progression(trial, origin, sacrum):
    lasi = trial.marker("LASI")
    ok = np.flatnonzero(np.isfinite(lasi).all(axis=1))
    direction = None
    if ok.size >= 2 and np.linalg.norm(lasi[ok[-1]] - lasi[ok[0]]) > 0.8:
        direction = lasi[ok[-1]] - lasi[ok[0]]
    if direction is None:
        T = trial.n_frames
        half = max(int(round(0.05 * T)), 1)
        middle = slice(max(T // 2 - half, 0), min(T // 2 + half, T))
        direction = np.nanmean(origin[middle] - sacrum[middle], axis=0)
    k = int(np.argmax(np.abs(direction[:2])))
    x = np.zeros(3)
    x[k] = np.sign(direction[k]) or 1.0
    z = np.array([0.0, 0.0, 1.0])
    return axes(x, np.cross(z, x), z)


def reference_plug_in_gait(trial, p, static=False):
    """Plug-in-Gait as it was written before issue 30: time-first, one side at a time."""
    p = replace(p, asis_trochanter=tuple(p.asis_trochanter[i] or pig.asis_trochanter_distance(p.leg_length[i])
                                         for i in range(2)))
    m = model_markers(trial, NEEDED)
    sacrum = sacrum_marker(trial)
    R_pelvis, origin = pelvis_frame(m["LASI"], m["RASI"], sacrum)
    depth = float(np.nanmean(np.linalg.norm(origin - sacrum, axis=1))) if p.hjc == "harrington" else None
    legs = _reference_legs(m, R_pelvis, origin, p, depth)
    R_prog = _reference_progression(trial, origin, sacrum)
    prog = np.broadcast_to(R_prog, (trial.n_frames, 3, 3))
    angles, frames, centres, points = {}, {"pelvis": R_pelvis}, {}, {}
    hjc_l, hjc_r = legs["L"]["hjc"], legs["R"]["hjc"]
    bone_points(points, "PEL", 0.5 * (hjc_l + hjc_r), R_pelvis, np.linalg.norm(hjc_l - hjc_r, axis=1)[:, None])
    for i, side in enumerate(SIDES):
        leg, toe = legs[side], m[side + "TOE"]
        uncorrected = long_axis_frame(leg["ajc"] - toe, leg["untorsioned"][..., 1])
        if static:
            heel = flat_heel(m[side + "HEE"], toe, p.sole_delta[i]) if p.flat_foot[i] else m[side + "HEE"]
            foot = long_axis_frame(heel - toe, leg["untorsioned"][..., 1])
        else:
            foot = uncorrected @ rot_y(-p.static_plantar_flexion[i]) @ rot_x(
                -MIRROR[side] * p.static_rotation_offset[i])
        frames.update({f"{side} femur": leg["femur"], f"{side} tibia": leg["tibia"],
                       f"{side} tibia_untorsioned": leg["untorsioned"], f"{side} foot": foot,
                       f"{side} foot_uncorrected": uncorrected})
        centres.update({side + "HJC": leg["hjc"], side + "KJC": leg["kjc"], side + "AJC": leg["ajc"]})
        angles.update(leg_angles(prog, R_pelvis, leg["femur"], leg["untorsioned"], leg["tibia"], foot, side))
        leg_bones(points, side, leg["hjc"], leg["kjc"], leg["ajc"], leg["femur"], leg["tibia"], foot,
                  m[side + "HEE"], toe, p.knee_width[i], p.marker_diameter)
    return dict(angles={name: angles[name] for name in pig.ANGLE_NAMES}, segment_points=points,
                joint_centres=centres, frames=frames, progression=R_prog, parameters=p)


def reference_static_offsets(static, p):
    """(StaticPlantFlex, StaticRotOff) per side as the calibration computed them before issue 30."""
    m = model_markers(static, NEEDED)
    sacrum = sacrum_marker(static)
    R_pelvis, origin = pelvis_frame(m["LASI"], m["RASI"], sacrum)
    legs = _reference_legs(m, R_pelvis, origin, p, float(np.nanmean(np.linalg.norm(origin - sacrum, axis=1))))
    plantar, rotation = [], []
    for i, side in enumerate(SIDES):
        y, toe = legs[side]["untorsioned"][..., 1], m[side + "TOE"]
        heel = flat_heel(m[side + "HEE"], toe, p.sole_delta[i]) if p.flat_foot[i] else m[side + "HEE"]
        e = np.nanmean(cardan_yxz(relative(long_axis_frame(legs[side]["ajc"] - toe, y),
                                           long_axis_frame(heel - toe, y))), axis=0)
        plantar.append(-e[0])
        rotation.append(-MIRROR[side] * e[1])
    return plantar, rotation


def assert_same_outputs(fast, reference):
    """Every output of the fast model equals the reference's to ATOL, in the same order and NaN pattern, each a
    C-contiguous array of its own (FEO and TIO are the knee and ankle centres, as before)."""
    for group in ("angles", "segment_points", "joint_centres", "frames"):
        ours, theirs = getattr(fast, group), reference[group]
        assert list(ours) == list(theirs), group
        for name, expected in theirs.items():
            value = ours[name]
            assert value.shape == expected.shape and value.flags.c_contiguous, (group, name)
            assert (np.isnan(value) == np.isnan(expected)).all(), (group, name)
            np.testing.assert_allclose(value, expected, rtol=0, atol=ATOL, err_msg=f"{group} {name}")
    assert fast.segment_points["LFEO"] is fast.joint_centres["LKJC"]
    assert fast.segment_points["RTIO"] is fast.joint_centres["RAJC"]
    assert not np.shares_memory(fast.angles["LHipAngles"], fast.angles["RHipAngles"])
    np.testing.assert_array_equal(fast.progression, reference["progression"])
    assert fast.parameters == reference["parameters"]


# ----------------------------------------------------------------------------------------------- cases
CASES = {   # name: motion, static, subject file, marker diameter, flat foot
    "pycgm": ("pycgm/Movement_trial.c3d", "pycgm/Static_trial.c3d", "pycgm/Test.vsk", None, False),
    "btk-A": ("btkdata/PiG_Motion-FlatFoot-Full.c3d", "btkdata/PiG_Calibration-FlatFoot-Full.c3d", None, 0.016, True),
    "btk-B-FF": ("btkdata/PiG_Motion3_FF.c3d", "btkdata/PiG_Calibration3_FF.c3d", None, None, True),
    "btk-B-noFF": ("btkdata/PiG_Motion3_noFF.c3d", "btkdata/PiG_Calibration3_noFF.c3d", None, None, False),
    "btk-C": ("btkdata/FunctionalWalk.c3d", "btkdata/FunctionalStatic.c3d", None, None, True),
}


def _case(name):
    motion_file, static_file, subject_file, diameter, flat = CASES[name]
    motion, static = read_c3d(DATA / motion_file, force_plates=False), read_c3d(DATA / static_file, force_plates=False)
    subject = read_subject(DATA / subject_file) if subject_file else static.subject or motion.subject
    return motion, static, PigParameters.from_subject(subject, marker_diameter=diameter, flat_foot=flat)


@pytest.mark.parametrize("name", list(CASES))
def test_bundled_trials_and_their_calibration_equal_the_reference(name):
    motion, static, p = _case(name)
    calibrated = calibrate(static, p)
    plantar, rotation = reference_static_offsets(static, replace(calibrated, static_plantar_flexion=(0, 0),
                                                                 static_rotation_offset=(0, 0)))
    np.testing.assert_allclose(calibrated.static_plantar_flexion, plantar, rtol=0, atol=ATOL)
    np.testing.assert_allclose(calibrated.static_rotation_offset, rotation, rtol=0, atol=ATOL)
    for trial, on_static in ((motion, False), (static, True)):
        assert_same_outputs(plug_in_gait(trial, calibrated, static=on_static),
                            reference_plug_in_gait(trial, calibrated, static=on_static))
    harrington = replace(calibrated, hjc="harrington", thigh_rotation=(0.1, -0.2), shank_rotation=(0.05, 0.07),
                         tibial_torsion=(0.3, -0.25))
    assert_same_outputs(plug_in_gait(motion, harrington), reference_plug_in_gait(motion, harrington))


def test_long_trial_with_gaps_across_windows_equals_the_reference():
    motion, static, p = _case("pycgm")
    p = calibrate(static, p)
    n = 2 * pig._WINDOW + 17
    markers = np.tile(motion.markers, (n // motion.n_frames + 1, 1, 1))[:n].copy()
    rng = np.random.default_rng(30)
    for j in range(markers.shape[1]):
        start = rng.integers(0, n - 40)
        markers[start:start + rng.integers(1, 40), j] = np.nan
    markers[pig._WINDOW - 3:pig._WINDOW + 4] = np.nan                 # a gap over a window boundary
    long = replace(motion, markers=markers)
    for parameters in (p, replace(p, hjc="harrington", tibial_torsion=(0.2, 0.1))):
        for on_static in (False, True):
            assert_same_outputs(plug_in_gait(long, parameters, static=on_static),
                                reference_plug_in_gait(long, parameters, static=on_static))


def test_wrapping_angles_are_unwrapped_as_before():
    """The lab turned six times about the vertical over the trial: the pelvis and foot progression angles wrap."""
    motion, static, p = _case("pycgm")
    p = calibrate(static, p)
    n = pig._WINDOW + 500
    markers = np.tile(motion.markers, (n // motion.n_frames + 1, 1, 1))[:n]
    yaw = np.linspace(0.0, 12 * np.pi, n)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    turned = np.stack([c * markers[..., 0] - s * markers[..., 1], s * markers[..., 0] + c * markers[..., 1],
                       markers[..., 2]], axis=-1)
    fast = plug_in_gait(replace(motion, markers=turned), p)
    assert np.nanmax(np.abs(fast.angles["LPelvisAngles"][:, 2])) > 4 * np.pi
    assert_same_outputs(fast, reference_plug_in_gait(replace(motion, markers=turned), p))


def test_mid_psis_pelvis_short_trials_and_non_zero_offsets_equal_the_reference():
    motion, static, p = _case("btk-C")                               # has SACR, LPSI and RPSI
    p = calibrate(static, p)
    no_sacrum = replace(motion, labels=tuple("XSACR" if name == "SACR" else name for name in motion.labels))
    empty_sacrum = motion.markers.copy()
    empty_sacrum[:, motion.labels.index("SACR")] = np.nan
    sample09 = read_c3d(DATA / "c3d-org/sample09/VER4C3D.c3d", force_plates=False)
    p09 = replace(PigParameters.from_subject(read_subject(DATA / "c3d-org/sample09/42798.mp")), inter_asis=0.25,
                  thigh_rotation=(0.1, -0.2), tibial_torsion=(0.2, 0.3), flat_foot=(True, False), sole_delta=(0.01, 0))
    for trial, parameters in ((no_sacrum, p), (replace(motion, markers=empty_sacrum), p),
                              (replace(motion, markers=motion.markers[50:51]), p),
                              (replace(motion, markers=motion.markers[50:52]), p), (sample09, p09)):
        for on_static in (False, True):
            assert_same_outputs(plug_in_gait(trial, parameters, static=on_static),
                                reference_plug_in_gait(trial, parameters, static=on_static))


def _error(call):
    with pytest.raises(MissingMarkersError) as info:
        call()
    return type(info.value), str(info.value), info.value.missing, info.value.empty


def _renamed(trial, names):
    return replace(trial, labels=tuple("X" + name if name in names else name for name in trial.labels))


def _blanked(trial, names):
    markers = trial.markers.copy()
    markers[:, [trial.labels.index(name) for name in names]] = np.nan
    return replace(trial, markers=markers)


def test_missing_and_empty_markers_raise_as_trial_require():
    motion, _, p = _case("btk-C")
    p = replace(p, inter_asis=0.25)
    pelvis = "the Plug-in-Gait pelvis (SACR or LPSI and RPSI)"
    for damaged, needed, purpose in (
            (_renamed(motion, {"LKNE", "RTOE"}), NEEDED, "Plug-in-Gait"),
            (_blanked(_renamed(motion, {"RTHI"}), ["LANK"]), NEEDED, "Plug-in-Gait"),
            (_blanked(motion, ["LHEE"]), NEEDED, "Plug-in-Gait"),
            (replace(motion, markers=motion.markers[:0]), NEEDED, "Plug-in-Gait"),
            (_renamed(motion, {"SACR", "LPSI"}), ["LPSI", "RPSI"], pelvis),
            (_blanked(motion, ["SACR", "RPSI"]), ["LPSI", "RPSI"], pelvis)):
        expected = _error(lambda: damaged.require(needed, purpose=purpose))
        assert _error(lambda: plug_in_gait(damaged, p)) == expected
        assert _error(lambda: calibrate(damaged, p)) == expected


def test_unwrap_in_place_equals_unwrap_angles():
    rng = np.random.default_rng(3)
    for shape, nan_share in (((500, 3), 0.0), ((500, 3), 0.1), ((9000, 4, 3), 0.02), ((1, 3), 0.0), ((2, 3), 0.5)):
        angles = np.cumsum(rng.normal(0, 1.2, shape), axis=0)
        angles = np.angle(np.exp(1j * angles))                       # wrapped into (-π, π]
        angles[rng.random(shape) < nan_share] = np.nan
        np.testing.assert_array_equal(unwrap_angles_in_place(angles.copy()), unwrap_angles(angles))
