"""`mobilebody smooth` on real trials: outputs, bridged gaps against the removed samples, no extrapolation."""

from __future__ import annotations

import hashlib

import numpy as np
from conftest import DATA

from mobilebody.cli import main
from mobilebody.io import NewPoint, read_c3d, write_c3d


def test_smooth_sample09(tmp_path, capsys):
    source = DATA / "c3d-org/sample09/VER4C3D.c3d"
    digest = hashlib.sha256(source.read_bytes()).hexdigest()
    assert main(["smooth", str(source), "--out", str(tmp_path)]) == 0
    assert hashlib.sha256(source.read_bytes()).hexdigest() == digest
    out = capsys.readouterr().out
    assert "measurement noise" in out and "not extrapolated" in out
    raw, smoothed = read_c3d(source), read_c3d(tmp_path / "smoothed.c3d")
    assert smoothed.labels == raw.labels and smoothed.modelled == raw.modelled
    finite = np.isfinite(raw.markers)
    np.testing.assert_array_equal(np.isfinite(smoothed.markers), finite)   # ends are not extrapolated
    change = np.abs(smoothed.markers[finite] - raw.markers[finite])
    assert np.sqrt(np.mean(change ** 2)) < 0.0015 and change.max() < 0.01     # m: noise removed, shape kept
    d = np.load(tmp_path / "derivatives.npz")
    assert d["velocity"].shape == raw.markers.shape and float(d["rate"]) == 60.0
    assert list(d["labels"]) == list(raw.labels)
    assert ((d["measurement_noise"] > 1e-4) & (d["measurement_noise"] < 3e-3)).all()   # 0.1-3 mm
    assert -4.0 < float(d["noise_slope"]) <= 0.5        # optical noise (measured -1.5), not a stored low-pass
    np.testing.assert_allclose(d["position"], smoothed.markers, atol=3e-7, equal_nan=True)
    speed = np.linalg.norm(d["velocity"][:, list(raw.labels).index("SACR")], axis=1)
    assert 0.8 < np.nanmedian(speed) < 1.8          # walking speed, m/s


def test_bridged_gap_restores_removed_samples(tmp_path):
    """Remove 0.1 s of a real heel trajectory; the smoother's bridge must land close to the removed samples."""
    source = DATA / "btkdata/PiG_Motion3_FF.c3d"
    trial = read_c3d(source)
    heel = trial.marker("LHEE").copy()
    removed = slice(140, 150)
    holed = heel.copy()
    holed[removed] = np.nan
    write_c3d(tmp_path / "holed.c3d", source, [NewPoint("LHEE", holed)], replace=True)
    assert main(["smooth", str(tmp_path / "holed.c3d"), "--out", str(tmp_path / "out")]) == 0
    bridged = read_c3d(tmp_path / "out/smoothed.c3d").marker("LHEE")
    error = np.linalg.norm(bridged[removed] - heel[removed], axis=1)
    d = np.load(tmp_path / "out/derivatives.npz")
    sigma = d["position_std"][removed, list(trial.labels).index("LHEE")]
    assert error.max() < 0.004                                # m
    assert (error < 4 * np.linalg.norm(sigma, axis=1)).all()   # the reported uncertainty covers the error


def test_smooth_bad_input(tmp_path, capsys):
    assert main(["smooth", str(tmp_path / "none.c3d"), "--out", str(tmp_path)]) == 1
    assert "file not found" in capsys.readouterr().err
    source = DATA / "btkdata/PiG_Calibration3_FF.c3d"
    assert main(["smooth", str(source), "--out", str(tmp_path), "--noise", "-1"]) == 1
    assert "--noise must be positive" in capsys.readouterr().err


def test_smooth_says_when_a_file_is_stored_low_pass_filtered(tmp_path, capsys):
    """The IST walk's marker spectrum falls as f^-16 over the upper half band: the console says the markers are
    filtered already (and the smoother removes next to nothing: positions change by under 0.05 mm RMS)."""
    source = DATA / "c3d-org/sample00-innovative-sports-training/Gait_with_EMG.c3d"
    assert main(["smooth", str(source), "--out", str(tmp_path)]) == 0
    assert "low-pass filtered already" in capsys.readouterr().out
    d = np.load(tmp_path / "derivatives.npz")
    assert float(d["noise_slope"]) < -4.0
    raw = read_c3d(source).markers
    finite = np.isfinite(raw) & np.isfinite(d["position"])
    assert np.sqrt(np.mean((d["position"][finite] - raw[finite]) ** 2)) < 5e-5
