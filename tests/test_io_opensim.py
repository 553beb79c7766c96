"""OpenSim TRC and MOT/STO readers on the subject01 walk."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DATA

from mobilebody.errors import InputFileError
from mobilebody.io import read_mot, read_trc

WALK = DATA / "opensim-models/Gait2354_Simbody"


def test_trc_walk():
    trial = read_trc(WALK / "subject01_walk1.trc")
    assert trial.rate == 60 and trial.n_frames == 151 and len(trial.labels) == 41
    assert trial.labels[:3] == ("R.ASIS", "L.ASIS", "V.Sacral")
    # the first data row of the file, in mm
    first = (WALK / "subject01_walk1.trc").read_text().splitlines()[6].split("\t")
    np.testing.assert_allclose(trial.markers[0, 0], np.array(first[2:5], float) * 1e-3, rtol=0, atol=1e-12)
    # Y up: ASIS about 1 m high; R.ASIS has the larger Z (README)
    assert 0.8 < np.median(trial.marker("R.ASIS")[:, 1]) < 1.2
    assert np.median(trial.marker("R.ASIS")[:, 2]) > np.median(trial.marker("L.ASIS")[:, 2])


def test_trc_static_has_medial_markers():
    trial = read_trc(WALK / "subject01_static.trc")
    assert len(trial.labels) == 49
    width = np.linalg.norm(trial.marker("R.Knee.Lat") - trial.marker("R.Knee.Med"), axis=1).mean()
    assert width == pytest.approx(0.122, abs=0.005)   # README: right knee width ~ 122 mm


def test_mot_grf_and_sto_id():
    grf = read_mot(WALK / "subject01_walk1_grf.mot")
    assert grf.data.shape == (1501, 19) and grf.in_degrees
    assert grf.columns[1:4] == ("ground_force_vx", "ground_force_vy", "ground_force_vz")
    assert 780 < grf["ground_force_vy"].max() < 840       # README: vertical force up to ~810 N
    np.testing.assert_allclose(grf["ground_force_py"][grf["ground_force_vy"] > 20], -0.0075, atol=1e-9)
    ident = read_mot(WALK / "OutputReference/ResultsInverseDynamics/inverse_dynamics.sto")
    assert ident.data.shape == (73, 24) and not ident.in_degrees
    assert ident.name == "Inverse Dynamics Generalized Forces"
    assert ident.time[0] == pytest.approx(0.4, abs=1e-6) and ident.time[-1] == pytest.approx(1.6, abs=1e-6)
    assert "knee_angle_r_moment" in ident.columns


def test_bad_opensim_files(tmp_path):
    (tmp_path / "x.trc").write_text("hello\n")
    with pytest.raises(InputFileError, match="x.trc: not a TRC file"):
        read_trc(tmp_path / "x.trc")
    (tmp_path / "x.mot").write_text("name\nversion=1\n")
    with pytest.raises(InputFileError, match="x.mot: not an OpenSim table"):
        read_mot(tmp_path / "x.mot")
    (tmp_path / "y.mot").write_text("t\nendheader\ntime\ta\n0\tbad\n")
    with pytest.raises(InputFileError, match="y.mot: line 4: not a number"):
        read_mot(tmp_path / "y.mot")
