"""Gait events and cycle normalisation."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DATA

from mobilebody.cli import main
from mobilebody.io import read_c3d
from mobilebody.preprocess.gait import GaitEvents, cycles, gait_events, mean_sd, normalise, stance
from mobilebody.synthetic import generate


@pytest.mark.parametrize("name", ["btkdata/PiG_Motion-FlatFoot-Full.c3d", "btkdata/PiG_Motion3_FF.c3d",
                                  "c3d-org/sample09/PlugInC3D.c3d"])
def test_kinematic_strikes_match_the_files_events(name):
    trial = read_c3d(DATA / name)
    stored, detected = gait_events(trial), gait_events(trial, prefer="kinematics")
    assert stored.source == "C3D events" and detected.source.startswith("marker")
    for side in "LR":
        margin = 0.3 * trial.rate          # a peak at the very edge of the record cannot be located
        inside = [s for s in stored.strikes[side] if margin < s < trial.n_frames - margin]
        assert inside
        for strike in inside:       # Zeni's method: within 0.1 s of the lab's events
            assert np.min(np.abs(detected.strikes[side] - strike)) <= 0.1 * trial.rate


def test_synthetic_strikes_from_kinematics_near_truth():
    session = generate(2, strides=5)
    stored, detected = gait_events(session.walk), gait_events(session.walk, prefer="kinematics")
    for side in "LR":
        for strike in stored.strikes[side][1:-1]:
            assert np.min(np.abs(detected.strikes[side] - strike)) <= 8


def test_normalise_and_mean_sd():
    t = np.arange(300, dtype=float)
    values = np.stack([t, 2 * t], axis=1)
    spans = [(0, 100), (100, 250)]
    curves = normalise(values, spans)
    assert curves.shape == (2, 101, 2)
    np.testing.assert_allclose(curves[0, :, 0], np.linspace(0, 100, 101))
    np.testing.assert_allclose(curves[1, :, 1], 2 * np.linspace(100, 250, 101))
    mean, sd = mean_sd(curves)
    np.testing.assert_allclose(mean[0], [50, 100])
    ev = gait_events(read_c3d(DATA / "btkdata/PiG_Motion3_FF.c3d"))
    assert cycles(ev, "L") == [(61, 169), (169, 277)]


def test_cli_trial_report(tmp_path):
    out = tmp_path / "trial.pdf"
    assert main(["report", str(DATA / "btkdata/PiG_Motion-FlatFoot-Full.c3d"), "--static",
                 str(DATA / "btkdata/PiG_Calibration-FlatFoot-Full.c3d"), "--marker-diameter", "16",
                 "--flat-foot", "both", "--out", str(out)]) == 0
    pdf = out.read_bytes()
    # title, five joints, the skeleton stills, the plates, kinetics
    assert pdf.startswith(b"%PDF") and pdf.count(b"/Type /Page") - pdf.count(b"/Type /Pages") == 9
    assert pdf.count(b"/Subtype /Image") >= 2                  # the stance and swing stills


def test_force_plate_events_replace_kinematic_ones():
    from dataclasses import replace
    trial = read_c3d(DATA / "btkdata/PiG_Motion-FlatFoot-Full.c3d")
    stored = gait_events(trial)
    found = gait_events(replace(trial, events=()))
    assert found.source == "force plates + marker kinematics"
    # set A has one plate strike per side (frames 159 L and 109 R in Nexus numbering 148..): within 2 frames
    for side, strike in (("L", 158), ("R", 107)):
        assert strike in stored.strikes[side]
        assert np.min(np.abs(found.strikes[side] - strike)) <= 2


def test_stance_from_events():
    """Strike to the next off is stance; before a side's first event, the opposite of it; a margin widens it."""
    events = GaitEvents({"L": np.array([10]), "R": np.array([], int)}, {"L": np.array([4, 16]), "R": np.array([], int)},
                        "test")
    on = stance(events, 20)
    assert np.flatnonzero(on["L"]).tolist() == [0, 1, 2, 3] + list(range(10, 16))
    assert on["R"].all()                                       # no events: nothing says the foot swings
    wide = stance(events, 20, margin=1)["L"]
    assert wide[4] and wide[9] and wide[16] and not wide[5] and not wide[17]
