"""Plug-in-Gait against Vicon Nexus outputs stored in the bundled trials, frame by frame."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from conftest import DATA

from mobilebody.cli import main
from mobilebody.errors import MissingMarkersError, SubjectParameterError
from mobilebody.io import read_c3d, read_subject
from mobilebody.kinematics import PigParameters, calibrate, plug_in_gait
from mobilebody.kinematics.pig import ANGLE_NAMES, hip_joint_centre_local
from mobilebody.subject import Subject

# (name, motion, static, subject file, marker diameter m, flat foot, suffix of Vicon's angle labels)
CASES = [
    ("pycgm", "pycgm/Movement_trial.c3d", "pycgm/Static_trial.c3d", "pycgm/Test.vsk", None, False, ""),
    # set A needs a 16 mm marker diameter (data README); its static was processed with the flat-foot option
    ("btk-A", "btkdata/PiG_Motion-FlatFoot-Full.c3d", "btkdata/PiG_Calibration-FlatFoot-Full.c3d", None, 0.016,
     True, ""),
    ("btk-B-FF", "btkdata/PiG_Motion3_FF.c3d", "btkdata/PiG_Calibration3_FF.c3d", None, None, True, "V"),
    ("btk-B-noFF", "btkdata/PiG_Motion3_noFF.c3d", "btkdata/PiG_Calibration3_noFF.c3d", None, None, False, "V"),
]
TOLERANCE_DEG = {"Hip": 0.01, "Knee": 0.01, "Ankle": 0.01, "Pelvis": 0.05, "FootProgress": 0.05}
ORIGINS = ["PELO"] + [f"{s}{seg}O" for s in "LR" for seg in ("FE", "TI", "FO", "TO")]


def _run(case, on_static=False):
    _, motion, static, subject_file, diameter, flat, _ = case
    static_trial = read_c3d(DATA / static)
    trial = static_trial if on_static else read_c3d(DATA / motion)
    subject = read_subject(DATA / subject_file) if subject_file else read_c3d(DATA / motion).subject
    parameters = PigParameters.from_subject(subject, marker_diameter=diameter, flat_foot=flat)
    # forget the stored static results: they must come out of our own calibration
    parameters = replace(parameters, static_plantar_flexion=(0.0, 0.0), static_rotation_offset=(0.0, 0.0))
    if subject_file is None:
        parameters = replace(parameters, inter_asis=static_trial.subject.get("InterAsisDistance") or 0.0,
                             asis_trochanter=(static_trial.subject.get("LeftAsisTrocanterDistance") or 0.0,
                                              static_trial.subject.get("RightAsisTrocanterDistance") or 0.0))
    calibrated = calibrate(static_trial, parameters)
    return trial, plug_in_gait(trial, calibrated, static=on_static), calibrated


def _compare(trial, result, suffix):
    worst = {}
    for name in ANGLE_NAMES:
        reference = trial.outputs[name + suffix]
        ours = np.degrees(result.angles[name])
        both = np.isfinite(reference).all(axis=1) & np.isfinite(ours).all(axis=1)
        assert both.mean() > 0.95, name
        worst[name] = float(np.abs(ours[both] - reference[both]).max())
    return worst


@pytest.mark.parametrize("on_static", [False, True], ids=["motion", "static"])
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_angles_equal_vicon(case, on_static):
    trial, result, _ = _run(case, on_static)
    worst = _compare(trial, result, case[-1])
    for name, error in worst.items():
        joint = name[1:].replace("Angles", "")
        assert error <= TOLERANCE_DEG[joint], (name, error)


@pytest.mark.parametrize("on_static", [False, True], ids=["motion", "static"])
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_segment_points_equal_vicon(case, on_static):
    trial, result, _ = _run(case, on_static)
    for name, ours in result.segment_points.items():
        if name not in trial.labels:
            continue
        reference = trial.marker(name)
        both = np.isfinite(reference).all(axis=1)
        error = np.abs(ours[both] - reference[both]).max()
        limit = 1e-4 if name in ORIGINS else 2e-4          # m: 0.1 mm origins, 0.2 mm axis points
        assert error <= limit, (name, error)


def test_static_calibration_equals_vicon():
    # values Vicon stored: pycgm Test.vsk; set B static PROCESSING; set A motion PROCESSING (its static's are 0)
    expected = {"pycgm": read_subject(DATA / "pycgm/Test.vsk"),
                "btk-A": read_c3d(DATA / "btkdata/PiG_Motion-FlatFoot-Full.c3d").subject,
                "btk-B-FF": read_c3d(DATA / "btkdata/PiG_Calibration3_FF.c3d").subject,
                "btk-B-noFF": read_c3d(DATA / "btkdata/PiG_Calibration3_noFF.c3d").subject}
    for case in CASES:
        _, _, calibrated = _run(case)
        vicon = expected[case[0]]
        for i, side in enumerate(("Left", "Right")):
            assert calibrated.static_plantar_flexion[i] == pytest.approx(vicon[side + "StaticPlantFlex"], abs=2e-5)
            assert calibrated.static_rotation_offset[i] == pytest.approx(vicon[side + "StaticRotOff"], abs=2e-5)
        assert calibrated.inter_asis == pytest.approx(vicon["InterAsisDistance"], abs=1e-5)


def test_davis_hip_centre_worked_example():
    """Reference note's worked vector for Test.vsk (LL 877/866, IAD 306, ATD 64.3976/62.9808, r = 7 mm)."""
    p = PigParameters(body_mass=85, leg_length=(0.877, 0.866), knee_width=(0.144, 0.139), ankle_width=(0.085, 0.089),
                      asis_trochanter=(0.0643976, 0.0629808), inter_asis=0.306)
    np.testing.assert_allclose(hip_joint_centre_local(p, "R") * 1000, [-43.540, -112.286, -92.497], atol=1e-3)
    np.testing.assert_allclose(hip_joint_centre_local(p, "L") * 1000, [-44.888, 112.286, -92.935], atol=1e-3)


def test_harrington_hip_centre():
    p = PigParameters(body_mass=85, leg_length=(0.877, 0.866), knee_width=(0.144, 0.139), ankle_width=(0.085, 0.089),
                      inter_asis=0.306, hjc="harrington")
    depth = 0.16      # mid-ASIS to sacrum, m
    pd, pw, ll = 160 - 14, 306, 877
    expected = np.array([-0.24 * pd - 9.9, 0.28 * pd + 0.16 * pw + 7.9, -0.16 * pw - 0.04 * ll - 7.1])
    np.testing.assert_allclose(hip_joint_centre_local(p, "L", depth) * 1000, expected, atol=1e-9)
    trial = read_c3d(DATA / "pycgm/Movement_trial.c3d")
    davis = plug_in_gait(trial, PigParameters.from_subject(read_subject(DATA / "pycgm/Test.vsk")))
    harrington = plug_in_gait(trial, PigParameters.from_subject(read_subject(DATA / "pycgm/Test.vsk"),
                                                                hjc="harrington"))
    shift = np.linalg.norm(davis.joint_centres["LHJC"] - harrington.joint_centres["LHJC"], axis=1)
    assert 0.005 < shift.mean() < 0.05          # regressions differ by 5-50 mm (literature: up to ~3 cm)


def test_progression_frame_follows_walking_direction():
    _, walk_y, _ = _run(CASES[2])                                         # set B walks in +Y
    np.testing.assert_allclose(walk_y.progression[:, 0], [0, 1, 0], atol=1e-12)
    stairs = _run(CASES[0])[1]                                            # pycgm descends the stairs in -X
    np.testing.assert_allclose(stairs.progression[:, 0], [-1, 0, 0], atol=1e-12)


def test_missing_markers_and_measurements_listed():
    trial = read_c3d(DATA / "btkdata/PiG_Motion3_FF.c3d")
    damaged = replace(trial, labels=tuple("XKNE" if n == "LKNE" else "XTOE" if n == "RTOE" else n
                                          for n in trial.labels))
    p = PigParameters.from_subject(trial.subject)
    with pytest.raises(MissingMarkersError) as info:
        plug_in_gait(damaged, p)
    assert "LKNE" in str(info.value) and "RTOE" in str(info.value)
    with pytest.raises(SubjectParameterError) as info:
        PigParameters.from_subject(Subject({"Bodymass": 70.0}, {"Bodymass": "mass"}, "s.json"))
    for name in ("LeftLegLength", "RightKneeWidth", "LeftAnkleWidth"):
        assert name in str(info.value)


def test_cli_kinematics_outputs(tmp_path, capsys):
    motion, static = DATA / "pycgm/Movement_trial.c3d", DATA / "pycgm/Static_trial.c3d"
    assert main(["kinematics", str(motion), "--static", str(static), "--subject", str(DATA / "pycgm/Test.vsk"),
                 "--filter", "none", "--out", str(tmp_path)]) == 0
    out = read_c3d(tmp_path / "outputs.c3d")
    original = read_c3d(motion)
    for name in ANGLE_NAMES:
        np.testing.assert_allclose(out.outputs[name], original.outputs[name], atol=0.01)   # ours, under Vicon's name
        np.testing.assert_array_equal(out.outputs[name + "_input"], original.outputs[name])  # Vicon's, kept
    assert set(original.labels) <= {label.removesuffix("_input") for label in out.labels}
    table = np.genfromtxt(tmp_path / "angles.csv", delimiter=",", names=True)
    assert table.dtype.names[:3] == ("frame", "time", "LPelvisAngles_X")
    assert table.dtype.names[-1] == "RFootProgressAngles_Z" and len(table.dtype.names) == 32
    np.testing.assert_allclose(table["LKneeAngles_X"], out.outputs["LKneeAngles"][:, 0], atol=1e-4)
    assert table["frame"][0] == 695
    # the static trial's own outputs
    assert main(["kinematics", str(static), "--static", str(static), "--subject", str(DATA / "pycgm/Test.vsk"),
                 "--filter", "none", "--out", str(tmp_path / "static")]) == 0
    static_out = read_c3d(tmp_path / "static/outputs.c3d")
    np.testing.assert_allclose(static_out.outputs["LAnkleAngles"], read_c3d(static).outputs["LAnkleAngles"], atol=0.01)


def test_cli_kinematics_bad_input(tmp_path, capsys):
    source = DATA / "c3d-org/sample26-qualisys/Walking_Hybrid_1_1.c3d"        # not a PiG marker set
    assert main(["kinematics", str(source), "--subject", str(DATA / "pycgm/Test.vsk"), "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "missing markers" in err and "LASI" in err and "RTOE" in err and "Traceback" not in err
    assert main(["kinematics", str(DATA / "c3d-org/sample26-qualisys/Standing_Hybrid_1.c3d"), "--out",
                 str(tmp_path)]) == 1
    assert "no subject measurements" in capsys.readouterr().err
