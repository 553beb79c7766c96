"""C3D reading on every bundled file, checked against ezc3d's raw values and the data READMEs."""

from __future__ import annotations

import hashlib
import math

import ezc3d
import numpy as np
import pytest
from conftest import DATA, all_c3d_files

from mobilebody.errors import C3DFormatError, InputFileError, MissingMarkersError, TruncatedFileError, UnitError
from mobilebody.io import read_c3d

FILES = all_c3d_files()


def test_bundle_is_complete():
    assert len(FILES) >= 18
    assert sum(f.stat().st_size for f in DATA.rglob("*") if f.is_file()) < 30e6
    for folder in {f.relative_to(DATA).parts[0] for f in FILES}:
        assert (DATA / folder / "README.md").is_file(), folder


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(DATA)))
def test_markers_equal_ezc3d_raw_values_in_metres(path):
    trial = read_c3d(path)
    raw = ezc3d.c3d(str(path))
    points = raw["data"]["points"]
    labels = list(raw["parameters"]["POINT"]["LABELS"]["value"])
    labels += list(raw["parameters"]["POINT"].get("LABELS2", {"value": []})["value"])
    unit = raw["parameters"]["POINT"]["UNITS"]["value"][0].strip()
    scale = {"mm": 1e-3, "m": 1.0}[unit]
    residual = raw["data"]["meta_points"]["residuals"][0]
    assert trial.n_frames == points.shape[2]
    assert trial.rate == raw["header"]["points"]["frame_rate"]
    assert trial.first_frame == raw["header"]["points"]["first_frame"] + 1
    checked = 0
    for j, name in enumerate(labels[: points.shape[1]]):
        bare = name.split(":", 1)[1] if ":" in name else name
        if bare not in trial.labels:
            assert bare in trial.outputs, name
            continue
        ours = trial.markers[:, trial.labels.index(bare)]
        expected = points[:3, j].T * scale
        gap = (residual[j] < 0) | (points[:3, j] == 0).all(axis=0) | ~np.isfinite(points[:3, j]).all(axis=0)
        assert np.isnan(ours[gap]).all()
        np.testing.assert_array_equal(ours[~gap], expected[~gap])
        checked += 1
    assert checked > 0


def test_residual_gaps_are_nan_sample09():
    trial = read_c3d(DATA / "c3d-org/sample09/VER4C3D.c3d")
    presence = dict(zip(trial.labels, trial.presence()))
    # README: presence 52 % (LTIB) ... 94 % (RHEE)
    assert presence["LTIB"] == pytest.approx(0.523, abs=0.01)
    assert presence["RHEE"] == pytest.approx(0.943, abs=0.01)
    gaps = trial.gaps("LTIB")
    assert sum(g.length for g in gaps) == int(round((1 - presence["LTIB"]) * trial.n_frames))
    for gap in gaps:
        i = trial.index(gap.first_frame)
        assert np.isnan(trial.marker("LTIB")[i : i + gap.length]).all()
        if i > 0:
            assert np.isfinite(trial.marker("LTIB")[i - 1]).all()


def test_qualisys_zero_gaps_are_nan():
    path = DATA / "c3d-org/sample26-qualisys/Walking_Hybrid_1_1.c3d"
    raw = ezc3d.c3d(str(path))["data"]["points"]
    zeros = (raw[:3] == 0).all(axis=0).T
    assert zeros.mean() > 0.1  # the file stores gaps as (0, 0, 0)
    trial = read_c3d(path)
    assert np.array_equal(np.isnan(trial.markers[..., 0]), zeros)
    assert trial.first_frame == 290  # README: frames 290-961


def test_units_in_metres_file():
    trial = read_c3d(DATA / "c3d-org/sample00-innovative-sports-training/Gait_with_EMG.c3d")
    # walking ~3.1 m in +X, pelvis at about 1 m height: values are already metres
    sacrum = trial.marker("VSAC") if "VSAC" in trial.labels else trial.markers[:, 0]
    assert 0.5 < np.nanmedian(sacrum[:, 2]) < 1.5
    assert 2.0 < np.nanmax(sacrum[:, 0]) - np.nanmin(sacrum[:, 0]) < 4.5


def test_model_outputs_separated_with_units():
    trial = read_c3d(DATA / "pycgm/Movement_trial.c3d")
    assert "LKneeAngles" in trial.outputs and "LKneeAngles" not in trial.labels
    assert trial.output_units["LKneeAngles"].lower().startswith("deg")
    assert "PELO" in trial.labels and "PELO" in trial.modelled
    assert "LASI" in trial.measured_labels and "LASI" not in trial.modelled
    # knee flexion in degrees, tens of degrees during stair descent
    assert 20 < np.nanmax(trial.outputs["LKneeAngles"][:, 0]) < 140


def test_subject_prefixes_are_removed():
    trial = read_c3d(DATA / "c3d-org/sample03/gait-pig.c3d")
    assert "LASI" in trial.labels
    assert "LKneeAngles" in trial.outputs
    assert not any(":" in name for name in trial.labels)


# README event tables: (file, first event context, label, time, number of events)
EVENTS = [
    ("btkdata/PiG_Motion-FlatFoot-Full.c3d", 100, 12,
     [("Right", "Foot Strike", 1.53), ("Left", "Foot Strike", 2.02), ("Right", "Foot Off", 2.12),
      ("Right", "Foot Strike", 4.59)]),
    ("btkdata/PiG_Motion3_FF.c3d", 100, 12,
     [("Right", "Foot Strike", 7.31), ("Left", "Foot Off", 7.43), ("Left", "Foot Strike", 7.85),
      ("Right", "Foot Off", 10.14)]),
    ("btkdata/FunctionalWalk.c3d", 120, 11,
     [("Right", "Foot Strike", 4.525), ("Left", "Foot Off", 4.621), ("Left", "Foot Strike", 7.183)]),
    ("c3d-org/sample09/VER4C3D.c3d", 60, 8,
     [("Right", "Foot Strike", 1.117), ("Left", "Foot Off", 1.300), ("Right", "Foot Off", 3.100)]),
    ("c3d-org/sample03/gait-pig.c3d", 50, 9,
     [("Left", "Foot Strike", 0.570), ("Right", "Foot Strike", 1.036), ("Right", "Foot Off", 2.600)]),
]


@pytest.mark.parametrize("name, rate, count, expected", EVENTS, ids=[e[0] for e in EVENTS])
def test_events_decode_to_readme_frames(name, rate, count, expected):
    trial = read_c3d(DATA / name)
    assert len(trial.events) == count
    times = [e.time for e in trial.events]
    assert times == sorted(times)
    for context, label, time in expected:
        matches = [e for e in trial.events if e.context == context and e.label == label
                   and abs(e.time - time) < 0.002]
        assert len(matches) == 1, (context, label, time)
        assert matches[0].frame == round(time * rate) + 1   # README: frame = time * rate + 1
        assert 0 <= trial.index(matches[0].frame) < trial.n_frames


def test_subject_from_processing_radians_and_degrees():
    nexus = read_c3d(DATA / "btkdata/PiG_Motion-FlatFoot-Full.c3d").subject
    assert nexus["Bodymass"] == pytest.approx(47.5)
    assert nexus["LeftLegLength"] == pytest.approx(0.800)
    assert nexus["InterAsisDistance"] == pytest.approx(0.1999, abs=1e-4)
    assert nexus["LeftStaticPlantFlex"] == pytest.approx(0.1160, abs=1e-4)     # radians in Nexus files
    workstation = read_c3d(DATA / "btkdata/FunctionalWalk.c3d").subject
    assert workstation["LeftStaticPlantFlex"] == pytest.approx(math.radians(12.709), abs=1e-5)  # degrees there
    assert workstation["MarkerDiameter"] == pytest.approx(0.014)
    assert workstation["RightAsisTrocanterDistance"] == pytest.approx(0.064784, abs=1e-6)


def test_missing_and_empty_markers_listed_together():
    trial = read_c3d(DATA / "btkdata/FunctionalWalk.c3d")
    with pytest.raises(MissingMarkersError) as info:
        trial.marker_set(["LASI", "SACR", "NOPE1", "LKNEin", "NOPE2"], purpose="the pelvis")
    message = str(info.value)
    for name in ("NOPE1", "NOPE2", "SACR", "LKNEin"):
        assert name in message
    assert "FunctionalWalk.c3d" in message and "the pelvis" in message


# ------------------------------------------------------------------------------------------- bad input
def test_missing_file(tmp_path):
    with pytest.raises(InputFileError, match="file not found"):
        read_c3d(tmp_path / "nope.c3d")


def test_not_a_c3d(tmp_path):
    text = tmp_path / "notes.c3d"
    text.write_text("this is not a c3d file\n" * 50)
    with pytest.raises(C3DFormatError, match="notes.c3d: not a C3D file"):
        read_c3d(text)
    garbage = tmp_path / "garbage.c3d"
    garbage.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    with pytest.raises(C3DFormatError, match="garbage.c3d"):
        read_c3d(garbage)


@pytest.mark.parametrize("keep", [300_000, 20_000, 5_000, 600, 100])
def test_truncated_file(tmp_path, keep):
    source = DATA / "btkdata/PiG_Motion3_FF.c3d"
    cut = tmp_path / "cut.c3d"
    cut.write_bytes(source.read_bytes()[:keep])
    with pytest.raises((TruncatedFileError, C3DFormatError), match="cut.c3d: (truncated|not a C3D|corrupt)"):
        read_c3d(cut)


def _rewrite(tmp_path, source, edit):
    c3d = ezc3d.c3d(str(source))
    edit(c3d)
    out = tmp_path / "edited.c3d"
    c3d.write(str(out))
    return out


def test_unknown_units(tmp_path):
    def edit(c3d):
        c3d["parameters"]["POINT"]["UNITS"]["value"] = ["inch"]
    path = _rewrite(tmp_path, DATA / "btkdata/PiG_Calibration3_FF.c3d", edit)
    with pytest.raises(UnitError, match="edited.c3d: unknown POINT:UNITS 'inch'"):
        read_c3d(path)
    trial = read_c3d(path, point_unit="mm")   # explicit override
    reference = read_c3d(DATA / "btkdata/PiG_Calibration3_FF.c3d")
    np.testing.assert_array_equal(trial.markers, reference.markers)


def test_unsupported_force_plate_type(tmp_path):
    def edit(c3d):
        types = np.asarray(c3d["parameters"]["FORCE_PLATFORM"]["TYPE"]["value"]).copy()
        types[1] = 5
        c3d["parameters"]["FORCE_PLATFORM"]["TYPE"]["value"] = types
    path = _rewrite(tmp_path, DATA / "c3d-org/sample09/VER4C3D.c3d", edit)
    from mobilebody.errors import UnsupportedForcePlateError
    with pytest.raises(UnsupportedForcePlateError, match="edited.c3d: force plate 2 has TYPE 5"):
        read_c3d(path)
    assert read_c3d(path, force_plates=False).force_plates is None


def test_reading_never_modifies_input():
    path = DATA / "pycgm/Movement_trial.c3d"
    before = hashlib.sha256(path.read_bytes()).hexdigest()
    read_c3d(path)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before


@pytest.mark.parametrize("path", all_c3d_files(), ids=lambda p: p.name)
def test_own_frame_decoder_equals_ezc3d_on_every_bundled_file(path):
    """The decoder that reads long trials (io.c3d_frames) against ezc3d, a second implementation, on Intel, DEC,
    integer and floating-point files: the same coordinates, missing flags and scaled analog samples."""
    from mobilebody.io.c3d_frames import data_layout, decode_frames

    data = path.read_bytes()
    reference = ezc3d.c3d(str(path))
    frames = reference["data"]["points"].shape[2]
    points, residuals, analogs = decode_frames(data, data_layout(data), frames, reference["parameters"])
    valid = reference["data"]["meta_points"]["residuals"][0] >= 0
    assert np.array_equal(residuals[0] < 0, ~valid)
    assert np.array_equal(points[:3][:, valid], reference["data"]["points"][:3][:, valid])
    if reference["data"]["analogs"].size:
        assert np.array_equal(analogs, reference["data"]["analogs"])
