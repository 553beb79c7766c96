"""Issue 25: other labs' files as a new user meets them — the subject found where it is, inputs never written,
outputs as a set, bad values stopped before any work with one line that names the field and the file."""

from __future__ import annotations

import hashlib
import shutil
import signal
import subprocess
import sys
import time

import ezc3d
import numpy as np
import pytest
from conftest import DATA

from mobilebody.cli import main
from mobilebody.errors import InputFileError, OutputPathError
from mobilebody.io import read_c3d
from mobilebody.io._atomic import OutputSet

MOTION = DATA / "btkdata/PiG_Motion3_noFF.c3d"
STATIC = DATA / "btkdata/PiG_Calibration3_noFF.c3d"


def _checksum(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _zero_processing(source, target) -> None:
    """A copy of ``source`` whose PROCESSING values are all zero, as Nexus 1.x exports a static trial."""
    c3d = ezc3d.c3d(str(source))
    for name, entry in c3d["parameters"]["PROCESSING"].items():
        if not name.startswith("__") and np.asarray(entry["value"]).dtype.kind == "f":
            c3d.add_parameter("PROCESSING", name, list(np.zeros(np.size(entry["value"]))))
    c3d.write(str(target))


@pytest.fixture(scope="module")
def zero_static(tmp_path_factory):
    path = tmp_path_factory.mktemp("nexus1") / "static_zero.c3d"
    _zero_processing(STATIC, path)
    return path


def test_subject_from_the_motion_when_the_static_processing_is_zero(zero_static, tmp_path, capsys):
    """Each measurement is the first non-zero of --subject, the static's PROCESSING, the motion's: with a zeroed
    static the motion's values are used, and the angles equal those with the intact static (whose PROCESSING is
    the motion's)."""
    assert read_c3d(zero_static).subject["LeftKneeWidth"] == 0.0
    before = _checksum(zero_static)
    for static, out in ((zero_static, tmp_path / "zero"), (STATIC, tmp_path / "intact")):
        assert main(["kinematics", str(MOTION), "--static", str(static), "--filter", "none", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"subject from {MOTION}" in printed
    assert (tmp_path / "zero/angles.csv").read_bytes() == (tmp_path / "intact/angles.csv").read_bytes()
    assert _checksum(zero_static) == before


def test_zero_measurements_everywhere_stop_with_the_field_and_the_file(zero_static, tmp_path, capsys):
    """No silent zero: with --no-kinetics too, a zero knee width stops the run before any work."""
    for extra in ([], ["--no-kinetics"]):
        assert main(["kinematics", str(zero_static), "--out", str(tmp_path / "o")] + extra) == 1
        message = capsys.readouterr().err.strip()
        assert "\n" not in message and str(zero_static) in message
        assert "LeftKneeWidth = 0 mm" in message and "RightLegLength = 0 mm" in message
    assert not (tmp_path / "o").exists()


def test_nan_body_mass_is_reported_against_the_subject_file(tmp_path, capsys):
    subject = tmp_path / "subject.json"
    values = {"Bodymass": "nan", "LeftLegLength": 880, "RightLegLength": 880, "LeftKneeWidth": 105,
              "RightKneeWidth": 105, "LeftAnkleWidth": 70, "RightAnkleWidth": 70}
    subject.write_text(str(values).replace("'", '"'))
    assert main(["kinematics", str(MOTION), "--subject", str(subject), "--out", str(tmp_path / "o")]) == 1
    message = capsys.readouterr().err
    assert message.startswith(f"mobilebody kinematics: error: {subject}:") and "Bodymass = nan kg" in message
    # a value that is set must be plausible even where the run does not need it: the file is suspect
    assert main(["kinematics", str(MOTION), "--subject", str(subject), "--no-kinetics",
                 "--out", str(tmp_path / "o")]) == 1
    assert "Bodymass = nan kg" in capsys.readouterr().err
    # a zero mass is "not measured": the motion's PROCESSING gives it, and the console says which file gave what
    subject.write_text(subject.read_text().replace('"nan"', "0"))
    assert main(["kinematics", str(MOTION), "--subject", str(subject), "--filter", "none",
                 "--out", str(tmp_path / "o")]) == 0
    assert f"(except LeftLegLength, LeftKneeWidth, LeftAnkleWidth, RightLegLength, RightKneeWidth, " \
           f"RightAnkleWidth from {subject})" in capsys.readouterr().out


def test_negative_marker_diameter_is_refused(tmp_path, capsys):
    assert main(["kinematics", str(MOTION), "--marker-diameter", "-5", "--out", str(tmp_path / "o")]) == 1
    assert "marker diameter -5 mm" in capsys.readouterr().err


def test_subject_taken_from_a_c3d(tmp_path, zero_static):
    """--subject also takes a C3D (its PROCESSING group), ahead of the trials' own."""
    assert main(["kinematics", str(zero_static), "--subject", str(MOTION), "--no-kinetics", "--filter", "none",
                 "--out", str(tmp_path / "o")]) == 0


@pytest.mark.parametrize("which", ["static", "subject", "motion"])
def test_no_output_path_may_be_an_input(tmp_path, capsys, which):
    """Every output of `kinematics` is checked against every input (resolved paths and hard links) before any work;
    the inputs' checksums are unchanged."""
    out = tmp_path / "out"
    out.mkdir()
    static, motion, subject = tmp_path / "static.c3d", tmp_path / "motion.c3d", tmp_path / "subject.json"
    shutil.copy(STATIC, static)
    shutil.copy(MOTION, motion)
    subject.write_text('{"Bodymass": 60, "LeftLegLength": 880, "RightLegLength": 880, "LeftKneeWidth": 105, '
                       '"RightKneeWidth": 105, "LeftAnkleWidth": 70, "RightAnkleWidth": 70}')
    victim = {"static": static, "subject": subject, "motion": motion}[which]
    name = {"static": "outputs.c3d", "subject": "model.json", "motion": "outputs.c3d"}[which]
    (out / name).hardlink_to(victim)
    before = {p: _checksum(p) for p in (static, motion, subject)}
    argv = ["kinematics", str(motion), "--static", str(static), "--subject", str(subject), "--out", str(out)]
    assert main(argv + ["--model", "mobilebody"]) == 1
    message = capsys.readouterr().err
    assert "refusing to overwrite the input file" in message and str(victim) in message
    assert before == {p: _checksum(p) for p in before}
    assert sorted(p.name for p in out.iterdir()) == [name]


def test_report_refuses_a_non_pdf_name_and_an_input(tmp_path, capsys):
    assert main(["report", str(MOTION), "--out", str(tmp_path / "r.png")]) == 1
    assert "the report is a PDF" in capsys.readouterr().err
    assert not (tmp_path / "r.png").exists()
    motion = tmp_path / "walk.pdf"            # a motion trial a user named .pdf: never overwritten by the report
    shutil.copy(MOTION, motion)
    before = _checksum(motion)
    assert main(["report", str(motion), "--out", str(motion)]) == 1
    assert "refusing to overwrite the input file" in capsys.readouterr().err
    assert _checksum(motion) == before


@pytest.mark.parametrize("command", ["kinematics", "smooth"])
def test_unusable_out_fails_before_any_work(tmp_path, capsys, command):
    """An --out below an existing file, or in a folder that cannot be written, is one line at once."""
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main([command, str(MOTION), "--out", str(blocker / "sub")]) == 1
    assert f"{blocker} is a file, not a folder" in capsys.readouterr().err
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if not __import__("os").access(locked, __import__("os").W_OK):   # root can write anywhere
            assert main([command, str(MOTION), "--out", str(locked / "o")]) == 1
            assert "is not writable" in capsys.readouterr().err
    finally:
        locked.chmod(0o700)


def test_output_set_is_all_or_nothing(tmp_path):
    """A failure inside the block leaves no new file and no temporary; a success renames the set together and
    removes a declared output this run did not produce (an earlier run's kinetics beside new angles)."""
    first, second = tmp_path / "a.csv", tmp_path / "b.csv"
    second.write_text("old run\n")
    with pytest.raises(RuntimeError):
        with OutputSet([first, second]) as out:
            out.stage(first).write_text("new\n")
            raise RuntimeError("killed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.csv"]
    with OutputSet([first, second]) as out:
        out.stage(first).write_text("new\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]
    with pytest.raises(OutputPathError):
        OutputSet([tmp_path / "a.csv"], [first])


def test_sigterm_while_writing_leaves_the_earlier_set_whole(tmp_path):
    """SIGTERM while `kinematics` writes angles.csv (its C3D already staged): the earlier run's outputs stay as
    they were, no temporary file is left, and the exit status is 128 + SIGTERM."""
    out = tmp_path / "out"
    argv = ["kinematics", str(MOTION), "--static", str(STATIC), "--model", "mobilebody", "--out", str(out)]
    subprocess.run([sys.executable, "-m", "mobilebody.cli", *argv], check=True, capture_output=True)
    earlier = {p.name: _checksum(p) for p in out.iterdir()}
    script = ("import os, signal, sys\n"
              "import mobilebody.pipeline.output as output\n"
              "from mobilebody.cli import main\n"
              "write = output.write_csv\n"
              "def killed(*a, **k):\n"
              "    os.kill(os.getpid(), signal.SIGTERM)\n"
              "    return write(*a, **k)\n"
              "output.write_csv = killed\n"
              f"sys.exit(main({argv!r}))\n")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert result.returncode == 128 + signal.SIGTERM, result.stderr
    assert {p.name: _checksum(p) for p in out.iterdir()} == earlier


def _y_up_copy(source, target) -> None:
    """``source`` turned so that its up axis is +Y (OpenSim's and many labs' convention): points and plate corners;
    the plates' ORIGIN and analog channels are in plate axes and stay."""
    from mobilebody.io.vertical import rotation_to_z_up

    to_file = rotation_to_z_up("y").T                       # Z-up lab → Y-up lab
    c3d = ezc3d.c3d(str(source))
    points = c3d["data"]["points"]
    points[:3] = np.einsum("ij,jnt->int", to_file, points[:3])
    c3d["data"]["points"] = points
    corners = np.asarray(c3d["parameters"]["FORCE_PLATFORM"]["CORNERS"]["value"], dtype=float)
    c3d.add_parameter("FORCE_PLATFORM", "CORNERS", np.einsum("ij,jcp->icp", to_file, corners).tolist())
    c3d.write(str(target))


@pytest.mark.parametrize("model", ["pig", "mobilebody"])
def test_a_y_up_copy_gives_the_same_angles_and_moments(tmp_path, capsys, model):
    """The up axis is detected (the plates' reaction points along +Y) and the trial turned by an exact quarter
    turn: angles and moments agree to 1e-9 (in the CSVs, to their 8 significant digits), bone positions turned back
    into the file's frame to its float32."""
    from mobilebody.pipeline import KinematicsOptions, load_session, process

    atol = 1e-9
    motion, static = tmp_path / "walk_yup.c3d", tmp_path / "static_yup.c3d"
    _y_up_copy(MOTION, motion)
    _y_up_copy(STATIC, static)
    assert main(["info", str(motion)]) == 0
    assert "up axis: y (the ground reaction on the subject points along y" in capsys.readouterr().out
    for m, s, out in ((MOTION, STATIC, "z"), (motion, static, "y")):
        assert main(["kinematics", str(m), "--static", str(s), "--model", model, "--out", str(tmp_path / out)]) == 0
    for name in ("angles.csv", "kinetics.csv"):
        z = np.genfromtxt(tmp_path / "z" / name, delimiter=",", skip_header=1)
        y = np.genfromtxt(tmp_path / "y" / name, delimiter=",", skip_header=1)
        assert np.isfinite(z).sum() > 0.9 * z.size
        np.testing.assert_allclose(y, z, atol=atol, rtol=1e-7, equal_nan=True)
    for filter in ("none", "kalman"):
        runs = [process(load_session(m, s), KinematicsOptions(model=model, filter=filter))
                for m, s in ((MOTION, STATIC), (motion, static))]
        angles = [r.kinematics.result.angles for r in runs]
        moments = [r.kinetics.kinetics.vicon_outputs() for r in runs]
        assert max(np.nanmax(np.abs(np.degrees(angles[0][k] - angles[1][k]))) for k in angles[0]) <= atol
        assert max(np.nanmax(np.abs(moments[0][k] - moments[1][k])) for k in moments[0]) <= 1e-9
    original = read_c3d(tmp_path / "z/outputs.c3d")
    turned = read_c3d(tmp_path / "y/outputs.c3d")
    np.testing.assert_allclose(turned.marker("LFEO")[:, [0, 2, 1]] * [1, -1, 1], original.marker("LFEO"),
                               atol=1e-6, equal_nan=True)               # float32 in the file
    # the axis stated with --up is the axis used: the same as detected here, and a wrong one changes the angles
    for up, same in (("y", True), ("z", False)):
        assert main(["kinematics", str(motion), "--static", str(static), "--up", up, "--no-kinetics", "--model",
                     model, "--filter", "none", "--out", str(tmp_path / up)]) == 0
    given = np.genfromtxt(tmp_path / "y/angles.csv", delimiter=",", skip_header=1)
    wrong = np.genfromtxt(tmp_path / "z/angles.csv", delimiter=",", skip_header=1)
    assert main(["kinematics", str(MOTION), "--static", str(STATIC), "--no-kinetics", "--model", model, "--filter",
                 "none", "--out", str(tmp_path / "ref")]) == 0
    reference = np.genfromtxt(tmp_path / "ref/angles.csv", delimiter=",", skip_header=1)
    np.testing.assert_allclose(given, reference, atol=atol, rtol=1e-7, equal_nan=True)
    assert np.nanmax(np.abs(wrong - reference)) > 10.0


def _long_trial(path, frames: int, declared: int | None = None) -> np.ndarray:
    """A C3D of ``frames`` frames at 100 Hz (3 markers, 2 analog channels at 200 Hz), laid out as Nexus writes a
    long trial: header count saturated at 65535, the true range in TRIAL:ACTUAL_START/END_FIELD.  ezc3d writes
    65535 frames; the rest are appended to its data section.  Returns the markers written, (T, 3, 3) mm."""
    import struct

    rng = np.random.default_rng(25)
    t = np.arange(frames) / 100.0
    markers = np.stack([np.column_stack([1000 * np.sin(t / 50 + k), 500 + 0.01 * np.arange(frames), 900 + k * 10.0
                                         + 0 * t]) for k in range(3)], axis=1)
    analog = rng.normal(0, 1, (2, 2 * frames))
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = ["A", "B", "C"]
    c3d["parameters"]["ANALOG"]["RATE"]["value"] = [200.0]
    c3d["parameters"]["ANALOG"]["LABELS"]["value"] = ["EMG1", "EMG2"]
    c3d["parameters"]["ANALOG"]["USED"]["value"] = [2]
    first = min(frames, 65535)
    points = np.ones((4, 3, first))
    points[:3] = markers[:first].transpose(2, 1, 0)
    points[3] = 0.0
    c3d["data"]["points"] = points
    c3d["data"]["analogs"] = analog[None, :, :2 * first]
    end = declared or frames
    c3d.add_parameter("TRIAL", "ACTUAL_START_FIELD", [1, 0])
    c3d.add_parameter("TRIAL", "ACTUAL_END_FIELD", [end & 0xFFFF, end >> 16])
    c3d.write(str(path))
    raw = path.read_bytes()
    start = (struct.unpack("<H", raw[16:18])[0] - 1) * 512
    frame_bytes = (3 * 4 + 2 * 2) * 4
    rest = np.zeros((frames - first, 3 * 4 + 2 * 2), "<f4")
    rest[:, :12].reshape(-1, 3, 4)[..., :3] = markers[first:]
    rest[:, 12:] = analog[:, 2 * first:].T.reshape(-1, 2, 2).reshape(-1, 4)
    path.write_bytes(raw[:start + first * frame_bytes] + rest.tobytes())
    return markers


def test_a_30_minute_trial_is_read_whole(tmp_path, capsys):
    """180,000 frames at 100 Hz: every frame and analog sample, through the library and `info`."""
    path = tmp_path / "long.c3d"
    markers = _long_trial(path, 180_000)
    assert ezc3d.c3d(str(path))["data"]["points"].shape[2] == 65535        # what the C3D library alone gives
    trial = read_c3d(path)
    assert trial.n_frames == 180_000 and trial.analog.shape == (360_000, 2)
    np.testing.assert_allclose(trial.markers * 1000, markers, atol=1e-3 * np.abs(markers).max() * 1e-3)
    assert main(["info", str(path)]) == 0
    assert "(180000)" in capsys.readouterr().out


def test_frame_counts_that_disagree_are_a_warning_naming_both(tmp_path):
    path = tmp_path / "short.c3d"
    _long_trial(path, 70_000, declared=90_000)
    with pytest.warns(UserWarning, match="declare 90000 frames, the file's size holds 70000"):
        trial = read_c3d(path)
    assert trial.n_frames == 70_000


def test_garbage_coordinates_are_warned_per_marker_and_frames(tmp_path, capsys):
    """LKNE thrown 1 km off (1e6 mm) in 11 frames: the run gives its outputs, and stderr names the marker, the
    frames and the angles it threw out of range.  Thrown 1e12 mm off (beyond any lab by far), the samples are read
    as missing, with a warning naming the marker."""
    first = read_c3d(MOTION).first_frame
    for value, expected in ((1e6, f"LKNE: more than 100 m from the lab origin in frames {first + 100}-{first + 110} "
                                  f"(11 frames)"),
                            (1e12, "coordinates beyond 100 km read as missing: LKNE (11 frames)")):
        c3d = ezc3d.c3d(str(MOTION))
        labels = c3d["parameters"]["POINT"]["LABELS"]["value"]
        j = next(i for i, label in enumerate(labels) if label.endswith("LKNE"))
        points = c3d["data"]["points"]
        points[0, j, 100:111] = value
        c3d["data"]["points"] = points
        path = tmp_path / f"garbage{value:g}.c3d"
        c3d.write(str(path))
        assert main(["kinematics", str(path), "--filter", "none", "--out", str(tmp_path / f"o{value:g}")]) == 0
        captured = capsys.readouterr()
        assert expected in captured.err
        if value == 1e6:
            assert "LKneeAngles: X outside -45 to 170°" in captured.err
        else:
            angles = np.genfromtxt(tmp_path / "o1e+12/angles.csv", delimiter=",", names=True)
            assert np.isnan(angles["LKneeAngles_X"][100:111]).all()
    assert main(["kinematics", str(MOTION), "--filter", "none", "--out", str(tmp_path / "clean")]) == 0
    assert "warning" not in capsys.readouterr().err          # the bundled walk itself is plausible


def test_frames_with_outputs_counts_every_angle(tmp_path, capsys):
    """c3d.org sample 09 loses its knee and ankle angles at the ends before its pelvis: the count is of frames
    with every angle, and the missing stretches are listed per angle."""
    motion, subject = DATA / "c3d-org/sample09/VER4C3D.c3d", DATA / "c3d-org/sample09/42798.mp"
    assert main(["kinematics", str(motion), "--subject", str(subject), "--filter", "none", "--no-kinetics",
                 "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    angles = np.genfromtxt(tmp_path / "o/angles.csv", delimiter=",", skip_header=1)[:, 2:]
    complete = np.isfinite(angles).all(axis=1)
    assert f"frames with every angle: {100 * complete.mean():.1f} % ({complete.sum()} of {complete.size})" in out
    assert complete.mean() < np.isfinite(angles[:, 3]).mean()            # the hip alone would say more
    assert "LKneeAngles: missing in frames" in out


def test_seeded_fuzz_of_real_c3d_files_through_info_and_kinematics():
    """A small seeded share of bench/fuzz_c3d.py (which runs 1,000 + 200): mutated real files end in exit 0 or
    one error line — no crash, hang or traceback — and no silently changed angles."""
    sys.path.insert(0, str(DATA.parent / "bench"))
    import fuzz_c3d

    report = fuzz_c3d.main(n_info=24, n_kinematics=6, seed=2025)
    bad = {k: v for command in report["outcomes"].values() for k, v in command.items()
           if k in ("crash", "hang", "traceback", "silent")}
    assert not bad, report["examples"]
    assert sum(report["outcomes"]["info"].values()) == 24


def _npy_header(shape, dtype="<f8") -> bytes:
    """An .npy file's header alone, declaring ``shape`` (its data need not follow: the size check reads no data)."""
    import io

    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buffer.getvalue()


def test_resource_bombs_are_refused_before_allocating(tmp_path, monkeypatch, capsys):
    """An .npy declaring 10^13 values, an .npz and a .vtp that inflate past the limit: one line each, before any
    memory is taken (the limit lowered to 20 MB here, so the test archives stay small)."""
    import base64
    import zipfile
    import zlib

    from mobilebody.io.surfaces import read_surface

    npy = tmp_path / "bomb.npy"
    npy.write_bytes(_npy_header((10 ** 13,)))
    assert main(["mri", "landmarks", str(npy), "--out", str(tmp_path / "o")]) == 1
    assert "would take 8e+04 GB, more than the limit" in capsys.readouterr().err

    monkeypatch.setenv("MOBILEBODY_MAX_BYTES", str(20 * 10 ** 6))
    npz = tmp_path / "bomb.npz"
    with zipfile.ZipFile(npz, "w", zipfile.ZIP_DEFLATED) as archive:
        with archive.open("points.npy", "w") as member:
            np.lib.format.write_array(member, np.zeros((10 ** 7, 3)))          # 240 MB of zeros, 0.2 MB zipped
    assert npz.stat().st_size < 2 * 10 ** 6
    with pytest.raises(InputFileError, match="more than the limit of 0.02 GB"):
        read_surface(npz)

    block = 1 << 25                                                            # 32 MB of zeros in one block
    compressed = zlib.compress(bytes(block), 9)
    header = base64.b64encode(np.array([1, block, block, len(compressed)], "<u4").tobytes()).decode()
    vtp = tmp_path / "bomb.vtp"
    vtp.write_text(f'<VTKFile type="PolyData" byte_order="LittleEndian" compressor="vtkZLibDataCompressor">'
                   f'<PolyData><Piece NumberOfPoints="1"><Points><DataArray type="Float32" NumberOfComponents="3" '
                   f'format="binary">{header}{base64.b64encode(compressed).decode()}</DataArray></Points>'
                   f'</Piece></PolyData></VTKFile>')
    with pytest.raises(InputFileError, match="a decompressed DataArray would take"):
        read_surface(vtp)


def _patched(source, target, group: str, name: str, fmt: str, value) -> None:
    """A copy of ``source`` with one parameter's stored value overwritten in place (struct format ``fmt``)."""
    import struct

    from mobilebody.io.c3d_parameters import parameter_records

    data = bytearray(source.read_bytes())
    _, _, offset = parameter_records(bytes(data))[(group, name)]
    struct.pack_into(fmt, data, offset, *value)
    target.write_bytes(bytes(data))


def test_inconsistent_analog_parameters_blame_the_input_before_work(tmp_path, capsys):
    """ANALOG:RATE that is no whole multiple of the frame rate, ANALOG:USED that does not divide the header's
    samples: one line against the input file, from `info` already (not from the output after the work)."""
    for name, fmt, value, expected in (("RATE", "<f", (1234.0,), "ANALOG:RATE is 1234 Hz"),
                                       ("USED", "<h", (30,), "ANALOG:USED is 30")):
        path = tmp_path / f"{name}.c3d"
        _patched(MOTION, path, "ANALOG", name, fmt, value)
        for argv in (["info", str(path)], ["kinematics", str(path), "--out", str(tmp_path / name)]):
            assert main(argv) == 1
            err = capsys.readouterr().err
            assert f"error: {path}: {expected}" in err and err.count("\n") == 1
        assert not (tmp_path / name).exists()


def test_more_analog_labels_than_channels_still_write(tmp_path, capsys):
    """A file listing 254 analog labels for its 32 channels (readers accept it) smooths and writes: the output
    keeps the 32 channels' labels."""
    source = DATA / "c3d-org/sample00-innovative-sports-training/Gait_with_EMG.c3d"
    from mobilebody.io.c3d_parameters import parameter_records

    data = bytearray(source.read_bytes())
    _, dims, offset = parameter_records(bytes(data))[("ANALOG", "LABELS")]
    assert dims == (127, 32)
    data[offset - 2], data[offset - 1] = 16, 254                      # the same bytes read as 254 labels
    path = tmp_path / "labels.c3d"
    path.write_bytes(bytes(data))
    assert main(["smooth", str(path), "--out", str(tmp_path / "s")]) == 0
    written = read_c3d(tmp_path / "s/smoothed.c3d")
    assert written.analog.shape[1] == 32 and len(written.analog_labels) == 32


OPENSIM = DATA / "opensim-models/Gait2354_Simbody"


def test_rigid_fit_recovers_a_known_motion_with_markers_missing():
    """The batched least-squares rotation (Kabsch) returns a known rigid motion exactly, also in frames that miss
    one of four cluster markers; frames with fewer than three are NaN."""
    from scipy.spatial.transform import Rotation

    from mobilebody.preprocess.clusters import rigid_fit

    rng = np.random.default_rng(7)
    template = rng.normal(0, 0.05, (4, 3))
    truth = Rotation.random(50, random_state=3).as_matrix()
    shift = rng.normal(0, 1, (50, 3))
    observed = np.einsum("tij,kj->tki", truth, template) + shift[:, None]
    observed[10, 2] = np.nan
    observed[20, :2] = np.nan
    rotation, translation = rigid_fit(template, observed)
    ok = np.arange(50) != 20
    np.testing.assert_allclose(rotation[ok], truth[ok], atol=1e-12)
    np.testing.assert_allclose(translation[ok], shift[ok], atol=1e-12)
    assert np.isnan(rotation[20]).all()


@pytest.mark.parametrize("model", ["pig", "mobilebody"])
def test_opensim_subject01_runs_with_a_shipped_map_and_follows_opensim_ik(tmp_path, capsys, model):
    """OpenSim's subject01 (TRC, Y up, thigh/shank clusters, knee and ankle landmarks in the static only) through
    `kinematics` with the shipped map: hip, knee and ankle flexion within 5° RMS of OpenSim's reference IK once
    each curve's mean offset is removed (the curves' own SD — a constant's score — is 6-27°)."""
    from mobilebody.io import read_mot

    out = tmp_path / model
    assert main(["kinematics", str(OPENSIM / "subject01_walk1.trc"), "--static", str(OPENSIM / "subject01_static.trc"),
                 "--markers", "opensim-gait2354", "--model", model, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "subject from" in printed and "(markers)" in printed              # widths from the medial markers
    angles = np.genfromtxt(out / "angles.csv", delimiter=",", names=True)
    ik = read_mot(OPENSIM / "OutputReference/subject01_walk1_ik.mot")
    column = {name: i for i, name in enumerate(ik.columns)}
    for side, s in (("L", "l"), ("R", "r")):
        for ours, theirs, sign in (("HipAngles", "hip_flexion", 1), ("KneeAngles", "knee_angle", -1),
                                   ("AnkleAngles", "ankle_angle", 1)):
            reference = sign * ik.data[:, column[f"{theirs}_{s}"]]
            mine = np.interp(ik.time, angles["time"], angles[f"{side}{ours}_X"])
            difference = mine - reference
            assert np.all(np.isfinite(difference))
            assert np.std(difference) < 5.0 < np.std(reference) + 1.0, (side, ours, np.std(difference))


@pytest.mark.parametrize("model", ["pig", "mobilebody"])
def test_other_labs_cluster_sets_run_with_their_shipped_maps(tmp_path, model):
    """Qualisys' CAST set (c3d.org sample 26) and MotionMonitor's (sample 00): knee and ankle landmarks carried
    from the static, measurements from its medial markers; angles wherever the pelvis and clusters are seen."""
    for folder, walk, static, name in (("sample26-qualisys", "Walking_Hybrid_1_1", "Standing_Hybrid_1", "qualisys-cast"),
                                       ("sample00-innovative-sports-training", "Gait_with_EMG", "Static_Pose",
                                        "motionmonitor-cast")):
        base = DATA / "c3d-org" / folder
        out = tmp_path / name
        assert main(["kinematics", str(base / f"{walk}.c3d"), "--static", str(base / f"{static}.c3d"), "--markers",
                     name, "--model", model, "--no-kinetics", "--out", str(out)]) == 0
        angles = np.genfromtxt(out / "angles.csv", delimiter=",", skip_header=1)[:, 2:]
        pelvis_seen = np.isfinite(angles[:, :3]).all(axis=1)
        # sample 26 loses its right shank cluster (1 of 4 markers seen) in a fifth of the walk: no angles there
        assert np.isfinite(angles[pelvis_seen]).all(axis=1).mean() > 0.75, name
        knee = angles[pelvis_seen, 6]                                          # LKneeAngles X
        assert 40 < np.nanmax(knee) - np.nanmin(knee) < 90, name              # a walking knee's flexion range


def test_missing_markers_are_listed_at_once_with_the_closest_labels(capsys):
    base = DATA / "c3d-org/sample26-qualisys"
    assert main(["kinematics", str(base / "Walking_Hybrid_1_1.c3d"), "--subject", str(MOTION), "--out",
                 "/tmp/unused-out"]) == 1
    message = capsys.readouterr().err
    assert "missing markers: LASI, RASI" in message and "LTOE" in message
    assert "closest labels in the file: LASI ~ L_ASIS" in message and "--markers MAP" in message


def test_opensim_files_through_info_and_smooth(tmp_path, capsys):
    """`info` reads .mot tables; `smooth` takes a TRC and writes its smoothed markers as a C3D."""
    assert main(["info", str(OPENSIM / "subject01_walk1_grf.mot")]) == 0
    out = capsys.readouterr().out
    assert "1501 rows, 0.000-2.500 s, 600 Hz" in out and "ground_force_vy" in out
    assert main(["smooth", str(OPENSIM / "subject01_walk1.trc"), "--out", str(tmp_path / "s")]) == 0
    smoothed = read_c3d(tmp_path / "s/smoothed.c3d")
    from mobilebody.io import read_trc

    raw = read_trc(OPENSIM / "subject01_walk1.trc")
    assert smoothed.labels == raw.labels and smoothed.n_frames == raw.n_frames
    assert 0 < np.nanmax(np.abs(smoothed.markers - raw.markers)) < 0.01       # filtered, not moved


def _swapped(tmp_path):
    return ["kinematics", str(STATIC), "--static", str(MOTION), "--out", str(tmp_path / "o")]


def _short(tmp_path):
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = ["A", "B"]
    c3d["data"]["points"] = np.ones((4, 2, 2))
    c3d.write(str(tmp_path / "two_frames.c3d"))
    return ["smooth", str(tmp_path / "two_frames.c3d"), "--out", str(tmp_path / "o")]


def _outside(tmp_path):
    return ["simulate", str(MOTION), "--static", str(STATIC), "--start", "1", "--stop", "5", "--out",
            str(tmp_path / "o")]


def _foot_below_file(tmp_path):
    (tmp_path / "file").write_text("x")
    return ["foot", str(MOTION), "--static", str(STATIC), "--out", str(tmp_path / "file/o")]


@pytest.mark.parametrize("case, expected", [
    (_swapped, "the pelvis travels 3.64 m in this static trial: a static trial stands still (motion and static "
               "swapped?)"),
    (_short, "2 frames: the smoother tunes itself on at least 16"),
    (_outside, "--start 1: "),
    (_foot_below_file, "is a file, not a folder"),
])
def test_bad_requests_stop_before_any_work_with_one_line(tmp_path, capsys, case, expected):
    """Issue 25's catalogue (static and motion swapped, a 2-frame trial, a window outside the trial, an --out
    below a file): exit 1, one line, no output written, the inputs unchanged."""
    before = {p: _checksum(p) for p in (MOTION, STATIC)}
    argv = case(tmp_path)
    started = time.perf_counter()
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert expected in err and err.count("\n") == 1, err
    assert time.perf_counter() - started < 10.0                 # before the identification and simulation
    assert not (tmp_path / "o").exists()
    assert before == {p: _checksum(p) for p in before}


def test_impossible_plate_corners_are_warned(tmp_path, capsys):
    c3d = ezc3d.c3d(str(MOTION))
    corners = np.asarray(c3d["parameters"]["FORCE_PLATFORM"]["CORNERS"]["value"], float)
    corners[0, 0, 0] = 5.9e13
    c3d.add_parameter("FORCE_PLATFORM", "CORNERS", corners.tolist())
    path = tmp_path / "corners.c3d"
    c3d.write(str(path))
    assert main(["info", str(path)]) == 0
    err = capsys.readouterr().err
    assert f"warning: {path}: force plate 1: FORCE_PLATFORM:CORNERS give edges of 5.9e+13" in err
    assert err.count("\n") == 1


def test_opensim_subject01_kinetics_from_its_grf_follow_opensim_id(tmp_path):
    """subject01 with its OpenSim GRF (.mot + ExternalLoads .xml) as force plates: our sagittal ankle and knee
    moments against OpenSim's reference inverse dynamics (its scaled model, whole body).  Measured, N·m/kg RMS
    (sign-aligned): ankle R/L 0.035/0.063, knee 0.12/0.22, hip 0.22/0.32 — the reference's own SD (a constant's
    score) is 0.55-0.65 at the ankle, 0.33-0.35 at the knee, 0.30-0.33 at the hip."""
    from mobilebody.io import read_mot

    subject = tmp_path / "subject.json"
    subject.write_text('{"Bodymass": 72.6}')                     # subject01_Setup_Scale.xml
    out = tmp_path / "o"
    assert main(["kinematics", str(OPENSIM / "subject01_walk1.trc"), "--static", str(OPENSIM / "subject01_static.trc"),
                 "--markers", "opensim-gait2354", "--grf", str(OPENSIM / "subject01_walk1_grf.xml"),
                 "--subject", str(subject), "--out", str(out)]) == 0
    ours = np.genfromtxt(out / "kinetics.csv", delimiter=",", names=True)
    reference = read_mot(OPENSIM / "OutputReference/ResultsInverseDynamics/inverse_dynamics.sto")
    column = {name: i for i, name in enumerate(reference.columns)}
    for side, s in (("R", "r"), ("L", "l")):
        for moment, coordinate, sign, bound in (("AnkleMoment_X", "ankle_angle", -1, 0.1),
                                                ("KneeMoment_X", "knee_angle", 1, 0.25)):
            mine = sign * np.interp(reference.time, ours["time"], ours[side + moment]) / 1000.0     # N·m/kg
            theirs = reference.data[:, column[f"{coordinate}_{s}_moment"]] / 72.6
            assert np.sqrt(np.mean((mine - theirs) ** 2)) < bound < np.std(theirs), (side, moment)


def test_infinite_and_astronomic_coordinates_read_as_missing_with_a_warning(tmp_path, capsys):
    """A TRC with 'inf' and 1e308 in its numbers (the text fuzz's finds: the smoother overflowed): those samples
    are missing, the run goes on, and stderr names the marker."""
    lines = (OPENSIM / "subject01_walk1.trc").read_text().splitlines(keepends=True)
    fields = lines[20].split("\t")
    fields[2], fields[5] = "inf", "1e308"                      # R.ASIS x and L.ASIS x of one frame
    lines[20] = "\t".join(fields)
    path = tmp_path / "walk.trc"
    path.write_text("".join(lines))
    assert main(["kinematics", str(path), "--static", str(OPENSIM / "subject01_static.trc"), "--markers",
                 "opensim-gait2354", "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert "coordinates beyond 100 km read as missing: L.ASIS (1 frames)" in err


def test_seeded_fuzz_of_trc_and_subject_files():
    """A small seeded share of bench/fuzz_text.py: mutated TRC trials and subject files end in exit 0 or one
    error line."""
    sys.path.insert(0, str(DATA.parent / "bench"))
    import fuzz_text

    report = fuzz_text.main(n=12, seed=2025)
    assert not report["examples"], report["examples"]
    assert sum(report["outcomes"].values()) == 12
