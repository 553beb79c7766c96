"""Subject files: .vsk, .mp, JSON/TOML, and clear errors."""

from __future__ import annotations

import math

import pytest
from conftest import DATA

from mobilebody.errors import InputFileError, SubjectParameterError
from mobilebody.io import read_c3d, read_subject
from mobilebody.subject import canonical_name


def test_vsk_matches_processing_group():
    vsk = read_subject(DATA / "pycgm/Test.vsk")
    processing = read_c3d(DATA / "pycgm/Movement_trial.c3d").subject
    # README: Bodymass 85, LegLength 877/866, KneeWidth 144/139, AnkleWidth 85/89, IAD 306, static offsets rad
    assert vsk["Bodymass"] == 85
    assert vsk["LeftLegLength"] == pytest.approx(0.877) and vsk["RightLegLength"] == pytest.approx(0.866)
    assert vsk.side("L", "KneeWidth") == pytest.approx(0.144)
    assert vsk["LeftStaticPlantFlex"] == pytest.approx(0.2527, abs=1e-4)
    assert vsk["RightStaticRotOff"] == pytest.approx(-0.0502, abs=1e-4)
    for name in ("Bodymass", "Height", "InterAsisDistance", "LeftLegLength", "RightAnkleWidth",
                 "LeftAsisTrocanterDistance", "LeftStaticPlantFlex", "RightStaticRotOff"):
        assert vsk[name] == pytest.approx(processing[name], rel=1e-6, abs=1e-9), name


def test_mp_angles_are_degrees():
    mp = read_subject(DATA / "c3d-org/sample09/42798.mp")
    assert mp["Bodymass"] == pytest.approx(66.2)
    assert mp["LeftKneeWidth"] == pytest.approx(0.097)
    assert mp["RightTibialTorsion"] == pytest.approx(math.radians(-26))
    assert mp["LeftShankRotation"] == pytest.approx(math.radians(11.1366))
    assert mp["RightStaticPlantFlex"] == pytest.approx(math.radians(-3.75463))


def test_json_and_toml(tmp_path):
    (tmp_path / "s.json").write_text('{"name": "P1", "Bodymass": 70, "LeftLegLength": 900, "LStaticRotOff": 2}')
    subject = read_subject(tmp_path / "s.json")
    assert subject.name == "P1" and subject["LeftLegLength"] == pytest.approx(0.9)
    assert subject["LeftStaticRotOff"] == pytest.approx(math.radians(2))
    (tmp_path / "s.toml").write_text('Bodymass = 70\nRightKneeWidth = 0.1\n[units]\nlength = "m"\nangle = "rad"\n')
    subject = read_subject(tmp_path / "s.toml")
    assert subject["RightKneeWidth"] == pytest.approx(0.1)


def test_missing_parameters_listed_at_once(tmp_path):
    (tmp_path / "s.json").write_text('{"Bodymass": 70}')
    subject = read_subject(tmp_path / "s.json")
    with pytest.raises(SubjectParameterError) as info:
        subject.require(["Bodymass", "LeftLegLength", "RKneeWidth", "InterAsisDistance"], purpose="Plug-in-Gait")
    message = str(info.value)
    assert "s.json" in message and "Plug-in-Gait" in message
    assert "LeftLegLength" in message and "RightKneeWidth" in message and "InterAsisDistance" in message
    assert "Bodymass" not in message.split(":")[-1]


def test_bad_subject_files(tmp_path):
    with pytest.raises(InputFileError, match="file not found"):
        read_subject(tmp_path / "missing.vsk")
    (tmp_path / "bad.vsk").write_text("<KinematicModel><unclosed>")
    with pytest.raises(InputFileError, match="bad.vsk: not a valid .vsk"):
        read_subject(tmp_path / "bad.vsk")
    (tmp_path / "bad.json").write_text("{nope")
    with pytest.raises(InputFileError, match="bad.json: not valid JSON"):
        read_subject(tmp_path / "bad.json")
    (tmp_path / "units.json").write_text('{"units": {"length": "furlong"}, "Height": 1}')
    with pytest.raises(InputFileError, match="unknown length unit 'furlong'"):
        read_subject(tmp_path / "units.json")


def test_canonical_names():
    assert canonical_name("LLegLength") == "LeftLegLength"
    assert canonical_name("RAsisTrocanterDistance") == "RightAsisTrocanterDistance"
    assert canonical_name("Marker Diameter") == "MarkerDiameter"
    assert canonical_name("LIHAND_Length") == "LIHAND_Length"
    assert canonical_name("Bodymass") == "Bodymass"
