"""C3D and CSV writers: round trips keep every original point, analog channel and parameter."""

from __future__ import annotations

import hashlib

import ezc3d
import numpy as np
import pytest
from conftest import ATOL_FLOAT32_M, DATA

from mobilebody.errors import OutputPathError
from mobilebody.io import NewPoint, read_c3d, write_c3d, write_csv

SOURCES = ["pycgm/Movement_trial.c3d", "c3d-org/sample03/gait-pig.c3d",
           "c3d-org/sample00-innovative-sports-training/Gait_with_EMG.c3d", "btkdata/PiG_Motion3_FF.c3d"]


def _parameters(path):
    params = ezc3d.c3d(str(path))["parameters"]
    return {(g, p): v["value"] for g, group in params.items() if g != "__METADATA__"
            for p, v in group.items() if p != "__METADATA__"}


@pytest.mark.parametrize("name", SOURCES)
def test_round_trip_with_new_points(tmp_path, name):
    source = DATA / name
    digest = hashlib.sha256(source.read_bytes()).hexdigest()
    original = read_c3d(source)
    rng = np.random.default_rng(7)
    position = rng.normal(size=(original.n_frames, 3))
    position[3:6] = np.nan
    angle = rng.uniform(-1, 1, size=(original.n_frames, 3))
    added = [NewPoint("MB_HJC", position, "marker", "hip centre")] + \
            [NewPoint(f"MB_P{i}", position + i, "marker") for i in range(30)] + \
            [NewPoint("MB_KneeAngles", angle, "angle"), NewPoint("MB_KneeMoment", angle, "moment")]
    out = write_c3d(tmp_path / "out.c3d", source, added)
    assert hashlib.sha256(source.read_bytes()).hexdigest() == digest       # input untouched
    assert not [p for p in tmp_path.iterdir() if p.name != "out.c3d"]    # no temporary left behind
    back = read_c3d(out)
    order = [back.labels.index(label) for label in original.labels]
    np.testing.assert_array_equal(np.isnan(back.markers[:, order]), np.isnan(original.markers))
    np.testing.assert_allclose(back.markers[:, order], original.markers, rtol=0, atol=ATOL_FLOAT32_M)
    np.testing.assert_allclose(back.analog, original.analog, rtol=1e-6, atol=1e-6)
    assert back.events == original.events
    assert set(original.outputs) <= set(back.outputs)
    for label, values in original.outputs.items():
        np.testing.assert_allclose(back.outputs[label], values, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(back.marker("MB_HJC"), position, rtol=1e-6, atol=ATOL_FLOAT32_M)
    assert np.isnan(back.marker("MB_HJC")[3:6]).all()
    assert "MB_HJC" in back.modelled
    np.testing.assert_allclose(back.outputs["MB_KneeAngles"], np.degrees(angle), rtol=1e-6)
    np.testing.assert_allclose(back.outputs["MB_KneeMoment"], angle * 1000, rtol=1e-6)
    if original.subject is not None:
        assert back.subject.values == original.subject.values
    if original.force_plates is not None:
        np.testing.assert_allclose(back.force_plates.force, original.force_plates.force, rtol=1e-6, atol=1e-6)
    # parameters other than the POINT bookkeeping are kept as they were
    before, after = _parameters(source), _parameters(out)
    for key, value in before.items():
        if key[0] in ("POINT", "ANALOG") or key[0] == "FORCE_PLATFORM" and key[1] == "CAL_MATRIX":
            continue
        assert key in after, key
        if isinstance(value, list):   # ezc3d writes a list holding one empty string as an empty list
            assert [v for v in after[key] if v.strip()] == [v for v in value if v.strip()], key
        else:
            np.testing.assert_allclose(np.asarray(after[key], float), np.asarray(value, float), rtol=1e-6,
                                       err_msg=str(key))


def test_more_than_255_points_use_labels2(tmp_path):
    source = DATA / "pycgm/Movement_trial.c3d"       # 239 points
    original = read_c3d(source)
    added = [NewPoint(f"X{i:02d}", np.full((original.n_frames, 3), i * 1e-3), "marker") for i in range(40)]
    out = write_c3d(tmp_path / "many.c3d", source, added)
    raw = ezc3d.c3d(str(out))["parameters"]["POINT"]
    assert len(raw["LABELS"]["value"]) == 255 and len(raw["LABELS2"]["value"]) == 24
    back = read_c3d(out)
    np.testing.assert_allclose(back.marker("X39"), 0.039, atol=ATOL_FLOAT32_M)


def test_writer_refuses_to_overwrite_input_or_points(tmp_path):
    source = tmp_path / "in.c3d"
    source.write_bytes((DATA / "btkdata/PiG_Calibration3_FF.c3d").read_bytes())
    trial = read_c3d(source)
    with pytest.raises(OutputPathError, match="refusing to overwrite the input"):
        write_c3d(source, source, [])
    with pytest.raises(OutputPathError, match="already has a point 'LASI'"):
        write_c3d(tmp_path / "o.c3d", source, [NewPoint("LASI", trial.marker("LASI"))])
    write_c3d(tmp_path / "o.c3d", source, [NewPoint("LASI", trial.marker("LASI") + 0.01)], replace=True)
    np.testing.assert_allclose(read_c3d(tmp_path / "o.c3d").marker("LASI"), trial.marker("LASI") + 0.01,
                               atol=ATOL_FLOAT32_M)
    with pytest.raises(ValueError, match=r"shape \(95, 3\)"):
        write_c3d(tmp_path / "o.c3d", source, [NewPoint("BAD", np.zeros((3, 3)))])


def test_csv(tmp_path):
    out = write_csv(tmp_path / "a.csv", {"frame": np.arange(3), "time": np.array([0.0, 0.01, np.nan])})
    assert out.read_text() == "frame,time\n0,0\n1,0.01\n2,\n"
    with pytest.raises(ValueError, match="equal length"):
        write_csv(tmp_path / "b.csv", {"a": np.arange(3), "b": np.arange(4)})
    assert not (tmp_path / "b.csv").exists()
