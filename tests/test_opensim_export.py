"""The OpenSim export: files OpenSim reads, ground reactions equal to the plates', and OpenSim's own IK and ID on
the exported project against our kinematics and kinetics (btkdata set A) and against the truth (a synthetic subject).
"""

from __future__ import annotations

import importlib.util
import itertools
from dataclasses import replace

import ezc3d
import numpy as np
import pytest
from conftest import DATA, all_c3d_files

from mobilebody.cli import main
from mobilebody.io import read_c3d, read_mot, read_trc
from mobilebody.io.opensim import opensim_axes, write_mot, write_trc
from mobilebody.io.vertical import rotation_to_z_up, to_z_up, turned_trial, vertical_axis
from mobilebody.pipeline import KinematicsOptions, load_session
from mobilebody.pipeline.opensim_export import grf_table, ground_reactions
from mobilebody.trial import _centred_decimate

SET_A = (DATA / "btkdata/PiG_Motion-FlatFoot-Full.c3d", DATA / "btkdata/PiG_Calibration-FlatFoot-Full.c3d")
needs_opensim = pytest.mark.skipif(importlib.util.find_spec("opensim") is None,
                                   reason="needs the opensim package (the dev extra installs it)")


def test_trc_round_trip_keeps_positions_and_gaps(tmp_path):
    rng = np.random.default_rng(3)
    markers = rng.uniform(-2.0, 2.0, (40, 5, 3))
    markers[7:12, 2] = np.nan
    write_trc(tmp_path / "m.trc", ["A", "B", "C", "D", "E"], markers, 120.0, first_frame=31)
    back = read_trc(tmp_path / "m.trc")
    assert back.labels == ("A", "B", "C", "D", "E") and back.rate == 120.0 and back.first_frame == 31
    np.testing.assert_allclose(back.markers, markers, rtol=0, atol=1e-9)


def test_opensim_axes_are_a_turn_about_the_vertical():
    for forward in (np.array([1.0, 0, 0]), np.array([0, -1.0, 0]), np.array([0.6, 0.8, 0.1])):
        R = opensim_axes(forward)
        assert np.linalg.det(R) == pytest.approx(1.0) and np.allclose(R @ R.T, np.eye(3))
        np.testing.assert_allclose(R @ [0, 0, 1.0], [0, 1.0, 0], atol=1e-12)          # up is OpenSim's Y
        assert (R @ forward)[0] > 0 and abs((R @ forward)[2]) < 1e-12                # forward is its X
        left = np.cross([0, 0, 1.0], forward)
        assert (R @ left)[2] < 0                                                      # Z points to the right


#: other labs' heel and toe markers under Plug-in-Gait's names: the Type 4 (Innovative Sports) and Type 3
#: (Qualisys) walks
FOOT_NAMES = {"Gait_with_EMG.c3d": {"LCAL": "LHEE", "RCAL": "RHEE"},
              "Walking_Hybrid_1_1.c3d": {"L_HEEL": "LHEE", "R_HEEL": "RHEE", "L_MT_1": "LTOE", "R_MT_1": "RTOE"}}


def _plate_walk(path):
    """The file's trial turned to +Z up with the heel and toe markers under our names, and the turn applied."""
    trial = read_c3d(path)
    names = FOOT_NAMES.get(path.name, {})
    trial = replace(trial, labels=tuple(names.get(label, label) for label in trial.labels))
    axis = vertical_axis(trial).axis
    return to_z_up(trial, axis), rotation_to_z_up(axis)


def _walk_with_plates(path) -> bool:
    trial = _plate_walk(path)[0]
    feet = ("LHEE", "RHEE", "LTOE", "RTOE")
    return trial.force_plates is not None and all(
        n in trial.labels and np.isfinite(trial.markers[:, trial.labels.index(n)]).any() for n in feet)


WALKS_WITH_PLATES = [f for f in all_c3d_files() if _walk_with_plates(f)
                     and "Static" not in f.name and "Calibration" not in f.name]


def test_the_plate_walks_cover_every_plate_type():
    assert {t for f in WALKS_WITH_PLATES for t in read_c3d(f).force_plates.types} == {2, 3, 4}


@pytest.mark.parametrize("path", WALKS_WITH_PLATES, ids=lambda p: p.name)
def test_exported_grf_is_the_plates_wrench(path, tmp_path):
    """Each foot's exported force, COP and free moment read back equal ours (Types 2, 3 and 4), and give the
    plates' wrench about the lab origin as ezc3d decodes it (Types 2 and 4; plates off the origin, turned by ±90°,
    180°, -176°, raised as stairs)."""
    trial, up = _plate_walk(path)
    rotation = opensim_axes(np.array([1.0, 0.3, 0.0]))
    table, loaded = grf_table(trial, rotation)
    write_mot(tmp_path / "grf.mot", table)
    back = read_mot(tmp_path / "grf.mot")
    force, cop, free, _ = ground_reactions(trial)
    total_force, total_moment = np.zeros((trial.n_frames, 3)), np.zeros((trial.n_frames, 3))
    for s in "LR":
        columns = {k: np.column_stack([back[f"{prefix}{a}"] for a in "xyz"]) @ rotation
                   for k, prefix in (("F", f"ground_force_{s.lower()}_v"), ("P", f"ground_force_{s.lower()}_p"),
                                     ("T", f"ground_torque_{s.lower()}_"))}
        on = loaded[s]
        np.testing.assert_allclose(columns["F"][on], force[s][on], rtol=0, atol=1e-6)
        np.testing.assert_allclose(columns["P"][on], cop[s][on], rtol=0, atol=1e-3)
        np.testing.assert_allclose(columns["T"][on], free[s][on], rtol=0, atol=1e-3)
        assert not np.any(columns["F"][~on])
        total_force += columns["F"]
        total_moment += np.cross(columns["P"], columns["F"]) + columns["T"]
    if 3 in trial.force_plates.types:
        # ezc3d's Type 3 centre of pressure lies up to 45 cm from ours, and ours under the stance foot
        # (tests/test_forceplates.py): it is no reference there
        return
    raw = ezc3d.c3d(str(path), extract_forceplat_data=True)
    factor = int(round(trial.analog_rate / trial.rate))
    forces, moments = [], []
    for reference in raw["data"]["platform"]:
        length = {"mm": 1e-3, "m": 1.0}[reference["unit_position"]]
        F = _centred_decimate(reference["force"].T @ up.T, factor, trial.n_frames)
        M = _centred_decimate(reference["moment"].T * length @ up.T, factor, trial.n_frames)
        centre = np.mean(reference["corners"].T * length, axis=0) @ up.T    # ezc3d's moment: about the centre
        forces.append(F)
        moments.append(M + np.cross(centre, F))
    # each frame's exported wrench is the sum over the plates the feet stand on: find that set among all of them
    # (a plate under no foot, or one reading an offset unloaded, is left out and reported)
    checked = 0
    for subset in itertools.chain.from_iterable(itertools.combinations(range(len(forces)), k)
                                                for k in range(1, len(forces) + 1)):
        plate_force = sum(forces[p] for p in subset)
        match = (np.linalg.norm(total_force - plate_force, axis=1) < 1e-3) & (total_force[:, 2] > 50)
        np.testing.assert_allclose(total_moment[match], sum(moments[p] for p in subset)[match], rtol=0, atol=1e-3)
        checked += match.sum()
    assert checked >= 20


def _turned_session(session, rotation):
    return replace(session, motion=turned_trial(session.motion, rotation),
                   static=turned_trial(session.static, rotation))


def test_the_export_does_not_depend_on_the_lab_axes(tmp_path):
    """The same walk recorded in a lab whose axes are turned a quarter about the vertical: the same project."""
    from mobilebody.pipeline.opensim_export import export_session

    session = load_session(*SET_A)
    quarter = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    first, _ = export_session(session, tmp_path / "a")
    second, _ = export_session(_turned_session(session, quarter), tmp_path / "b")
    np.testing.assert_allclose(second.rotation @ quarter, first.rotation, atol=1e-12)
    for name in ("walk.trc", "static.trc"):
        a, b = read_trc(tmp_path / "a" / name), read_trc(tmp_path / "b" / name)
        np.testing.assert_allclose(b.markers, a.markers, rtol=0, atol=1e-6, err_msg=name)
    for name in ("grf.mot", "coordinates.mot"):
        np.testing.assert_allclose(read_mot(tmp_path / "b" / name).data, read_mot(tmp_path / "a" / name).data,
                                   rtol=0, atol=1e-6, err_msg=name)
    assert (tmp_path / "a/markers_gait2392.xml").read_text() == (tmp_path / "b/markers_gait2392.xml").read_text()


def test_segment_landmarks_sit_on_the_models_axes(tmp_path):
    """The exported epicondyles lie a knee width apart about the knee centre; on Plug-in-Gait's femur the lateral
    one lies on the line from the knee centre to the knee marker (the chord construction puts KNE on the femur's Y
    axis), at half the knee width; the malleoli a half ankle width either side of the ankle centre."""
    from mobilebody.pipeline.opensim_export import export_session

    project, walk = export_session(load_session(*SET_A), tmp_path)
    back = read_trc(tmp_path / "walk.trc")
    point = {name: back.marker(name) @ project.rotation for name in back.labels}
    parameters = walk.kinematics.result.parameters
    for i, side in enumerate("LR"):
        knee, ankle = point[side + "KJC"], point[side + "AJC"]
        lateral, medial = point[side + "KAL"], point[side + "KAM"]
        np.testing.assert_allclose(np.linalg.norm(lateral - medial, axis=1), parameters.knee_width[i], atol=1e-6)
        np.testing.assert_allclose(0.5 * (lateral + medial), knee, atol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(point[side + "AAL"] - point[side + "AAM"], axis=1),
                                   parameters.ankle_width[i], atol=1e-6)
        marker = point[side + "KNE"] - knee
        along = np.einsum("ti,ti->t", lateral - knee, marker / np.linalg.norm(marker, axis=1, keepdims=True))
        np.testing.assert_allclose(along, 0.5 * parameters.knee_width[i], atol=1e-4, err_msg=side)
        # the ankle marker lies lateral: nearer the lateral malleolus than the medial
        assert np.all(np.linalg.norm(point[side + "ANK"] - point[side + "AAL"], axis=1)
                      < np.linalg.norm(point[side + "ANK"] - point[side + "AAM"], axis=1)), side
        assert np.isfinite(ankle).all()


def test_a_marker_named_as_a_virtual_point_is_refused(tmp_path):
    """A walk that measures a marker under a virtual point's name (a lab's own ``LKAL``) stops with an error that
    names it, before any file is written."""
    from mobilebody.errors import MobileBodyError
    from mobilebody.pipeline.opensim_export import export_session

    session = load_session(*SET_A)
    walk = session.motion
    extra = walk.markers[:, [walk.labels.index("LKNE")]] + 0.01
    walk = replace(walk, labels=walk.labels + ("LKAL",), markers=np.concatenate([walk.markers, extra], axis=1))
    with pytest.raises(MobileBodyError, match="LKAL"):
        export_session(replace(session, motion=walk), tmp_path / "p")
    assert not (tmp_path / "p").exists() or not any((tmp_path / "p").iterdir())


def test_export_needs_a_static_and_leaves_inputs_alone(tmp_path, capsys):
    assert main(["export", "opensim", str(SET_A[0]), "--static", str(SET_A[0]), "--out", str(tmp_path)]) == 1
    assert "static" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


# ------------------------------------------------------------------------------------------- OpenSim's own tools
def _exported_and_run(tmp_path, paths, model):
    from mobilebody.pipeline.opensim_export import export_session
    from mobilebody.pipeline.opensim_tools import compare_opensim, run_opensim

    project, walk = export_session(load_session(*paths), tmp_path, KinematicsOptions(model=model))
    results = run_opensim(tmp_path)
    return project, walk, results, compare_opensim(project, results, walk)


SAGITTAL = [f"{j}_{s}" for s in "lr" for j in ("hip_flexion", "knee_angle", "ankle_angle")]


@needs_opensim
@pytest.mark.opensim
@pytest.mark.parametrize("model", ["pig", "mobilebody"])
def test_opensim_ik_and_id_on_set_a_agree_with_ours(tmp_path, model):
    """ScaleTool, IK and ID run on the export: issue 26's bounds (markers 1 cm RMS and 3 cm at most, angles 5°,
    moments 0.1 N·m/kg RMS from ours over stance)."""
    project, walk, results, comparison = _exported_and_run(tmp_path, SET_A, model)
    assert comparison.marker_rms <= 0.010 and comparison.marker_max <= 0.030
    for name in SAGITTAL:
        assert comparison.angle_rms[name] <= np.radians(5.0), name
    for name in SAGITTAL:
        assert comparison.moment_rms[name] <= 0.1, (name, comparison.moment_rms[name])
        assert comparison.moment_rms[name] < 0.7 * comparison.moment_size[name], name     # far from zero output
    # the pelvis is our segment: its rotations follow ours within a few degrees
    for name in ("pelvis_tilt", "pelvis_list", "pelvis_rotation"):
        assert comparison.angle_rms[name] <= np.radians(3.0), name


@needs_opensim
@pytest.mark.opensim
def test_scaletool_measuring_the_marker_pairs_scales_as_our_factors(tmp_path):
    """The two scaling routes: ScaleTool measuring the joint-centre and foot marker pairs on the static scales every
    body as the factors we compute (compared through the bodies' scaled centres of mass)."""
    import xml.etree.ElementTree as ET

    from mobilebody.pipeline.opensim_export import SCALE_PAIRS, export_session
    from mobilebody.pipeline.opensim_tools import run_opensim

    session = load_session(*SET_A)
    centres = {}
    for scaling in ("manual", "measurements"):
        export_session(session, tmp_path / scaling, scaling=scaling)
        setup = ET.parse(tmp_path / scaling / "setup_scale.xml").getroot()
        assert setup.find(".//scaling_order").text.strip() == ("manualScale" if scaling == "manual"
                                                                else "measurements")
        run_opensim(tmp_path / scaling)
        bodies = ET.parse(tmp_path / scaling / "scaled.osim").getroot().iter("Body")
        centres[scaling] = {b.get("name"): np.array(b.find("mass_center").text.split(), float) for b in bodies}
    measured = ET.parse(tmp_path / "measurements" / "setup_scale.xml").getroot()
    assert {m.get("name") for m in measured.iter("Measurement")} == set(SCALE_PAIRS)
    for body, centre in centres["manual"].items():
        np.testing.assert_allclose(centres["measurements"][body], centre, rtol=2e-3, atol=1e-6, err_msg=body)


@needs_opensim
@pytest.mark.opensim
def test_opensims_static_optimisation_of_the_export_equals_ours(tmp_path, capsys):
    """`export opensim --run --static-optimisation` on set A: OpenSim's AnalyzeTool static optimisation (the span
    where every foot on the ground stands on a plate, the reserves we write) against ours on the same files, every
    muscle's activation within a few hundredths. OpenSim's optimiser stops at a 1e-4 change of a cost the pelvis
    residuals dominate, which leaves the muscles' share less converged than ours (its cost exceeds ours by ≤ 2e-6 on
    every frame). `report --opensim` then draws it on a page of its own."""
    import json

    from mobilebody.pipeline.opensim_tools import SO_TOOL, compare_static_optimisation

    project = tmp_path / "project"
    assert main(["export", "opensim", str(SET_A[0]), "--static", str(SET_A[1]), "--out", str(project), "--run",
                 "--static-optimisation"]) == 0
    summary = json.loads((project / "comparison.json").read_text())["static_optimisation"]
    comparison = compare_static_optimisation(project)
    assert summary["muscles"] == len(comparison.names) == 92 and comparison.time.size >= 50
    assert np.median(comparison.relative) < 0.01 and comparison.relative.max() < 0.05, summary
    assert np.all(comparison.peak > 0.01)
    # far from the trivial answer: every muscle at its lower bound
    assert np.median(np.sqrt(np.mean((comparison.theirs - 0.01) ** 2, axis=0))) > 5 * np.median(comparison.rms)
    capsys.readouterr()
    pages = []
    for run in ("with", "without"):
        if run == "without":
            (project / SO_TOOL[1]).unlink()
        assert main(["report", str(SET_A[0]), "--static", str(SET_A[1]), "--opensim", str(project), "--out",
                     str(tmp_path / f"{run}.pdf")]) == 0
        pages += [int(line.split("(")[1].split()[0]) for line in capsys.readouterr().out.splitlines()
                  if line.startswith("wrote") and line.endswith("pages)")]
    assert pages[0] == pages[1] + 1


@needs_opensim
@pytest.mark.opensim
def test_opensim_reads_the_markers_back_to_a_micrometre(tmp_path):
    import opensim

    from mobilebody.pipeline.opensim_export import export_session

    project, walk = export_session(load_session(*SET_A), tmp_path)
    table = opensim.TimeSeriesTableVec3(str(tmp_path / "walk.trc"))
    assert table.getTableMetaDataAsString("Units") == "mm"
    labels = list(table.getColumnLabels())
    assert labels == list(project.markers)
    trial = walk.kinematics.trial
    for name in ("LASI", "RTOE", "LHJC", "RAJC"):
        column = table.getDependentColumn(name)
        values = np.array([[column[i].get(k) for k in range(3)] for i in range(table.getNumRows())]) * 1e-3
        ours = (trial.marker(name) if name in trial.labels else walk.kinematics.result.joint_centres[name])
        np.testing.assert_allclose(values @ project.rotation, ours, rtol=0, atol=1e-6, err_msg=name)


@needs_opensim
@pytest.mark.opensim
def test_opensim_on_a_synthetic_subject_against_the_truth(tmp_path):
    """Seed 11 (the export was developed on seed 7 and set A): OpenSim's angles and stance moments on our
    MobileBody export against the synthetic truth, beside ours and beside an output of zero."""
    from mobilebody.pipeline.opensim_tools import sagittal_moments
    from mobilebody.synthetic.lab import generate, write_session

    paths = write_session(generate(11, strides=3), tmp_path / "s")
    project, walk, results, comparison = _exported_and_run(tmp_path / "p", (paths["walk"], paths["static"]),
                                                           "mobilebody")
    truth = np.load(paths["truth"])
    assert comparison.marker_rms <= 0.010 and comparison.marker_max <= 0.030
    ours = sagittal_moments(walk)
    time = np.arange(walk.kinematics.trial.n_frames) / walk.kinematics.trial.rate
    for side in "LR":
        stance = project.stance[side]
        for stem, joint, frame, sign, angle in (("hip_flexion", "Hip", "R_pelvis", 1, "HipAngles"),
                                                ("knee_angle", "Knee", f"R_femur_{side}", -1, "KneeAngles"),
                                                ("ankle_angle", "Ankle", f"R_tibia_torsioned_{side}", 1,
                                                 "AnkleAngles")):
            name = f"{stem}_{side.lower()}"
            true = -np.einsum("ti,ti->t", truth[side + joint + "Moment"], truth[frame][:, :, 1]) / project.body_mass
            theirs = np.interp(time, results.inverse_dynamics.time, results.inverse_dynamics[name + "_moment"])
            error = np.sqrt(np.mean((theirs / project.body_mass - true)[stance] ** 2))
            zero = np.sqrt(np.mean(true[stance] ** 2))
            assert error <= 0.1, (name, error)                   # issue 26: 0.1 N·m/kg of the truth
            assert error < 0.35 * zero, name
            assert np.sqrt(np.mean((ours[name] - true)[stance] ** 2)) < 0.25 * zero
            ik = np.radians(np.interp(time, results.ik.time, results.ik[name]))
            assert np.sqrt(np.mean((ik - sign * truth["angle_" + side + angle][:, 0]) ** 2)) <= np.radians(5.0)


def test_report_draws_opensim_results_of_the_export(tmp_path, monkeypatch, capsys):
    """`report --opensim DIR` reads an exported project's IK back (here OpenSim's stand-in: our own coordinates,
    which the page must then draw on top of ours); without OpenSim installed, `export --run` says so."""
    import shutil

    project = tmp_path / "project"
    assert main(["export", "opensim", str(SET_A[0]), "--static", str(SET_A[1]), "--out", str(project)]) == 0
    shutil.copyfile(project / "coordinates.mot", project / "ik.mot")
    plain, drawn = tmp_path / "plain.pdf", tmp_path / "drawn.pdf"
    assert main(["report", str(SET_A[0]), "--static", str(SET_A[1]), "--out", str(plain)]) == 0
    assert main(["report", str(SET_A[0]), "--static", str(SET_A[1]), "--opensim", str(project), "--out",
                 str(drawn)]) == 0
    pages = [int(line.split("(")[1].split()[0]) for line in capsys.readouterr().out.splitlines()
             if line.startswith("wrote") and line.endswith("pages)")]
    assert pages[-1] == pages[-2] + 1                    # one page: IK only, the project has no ID result
    import mobilebody.pipeline.opensim_tools as tools

    monkeypatch.setattr(tools, "opensim_available", lambda: False)
    assert main(["export", "opensim", str(SET_A[0]), "--static", str(SET_A[1]), "--out", str(tmp_path / "r"),
                 "--run"]) == 1
    assert "OpenSim is not installed" in capsys.readouterr().err
