"""DICOM MR series: geometry from the tags (not the file names), LPS axes, rescale, several series, bad stacks.

Reference: small volumes written with known geometry and read back (exact), and the same volume written as a
sagittal series, which must come back on the axial one's voxels.
"""

from __future__ import annotations

import numpy as np
import pytest

pydicom = pytest.importorskip("pydicom")

from mobilebody.cli import main  # noqa: E402
from mobilebody.errors import InputFileError  # noqa: E402
from mobilebody.io.dicom import list_series, read_dicom_series, write_dicom_series  # noqa: E402

SPACING = (0.0008, 0.0012, 0.003)        # m: column, row, slice pitch
ORIGIN = (-0.05, 0.02, 0.1)


def _volume(seed=0, shape=(6, 5, 4)):
    return np.random.default_rng(seed).integers(0, 3000, shape).astype(float)


def _edit(path, **tags):
    ds = pydicom.dcmread(path)
    for name, value in tags.items():
        setattr(ds, name, value)
    ds.save_as(path)


def test_a_series_reads_back_with_its_geometry_and_rescale(tmp_path):
    volume = _volume()
    write_dicom_series(tmp_path, volume, SPACING, ORIGIN, slope=0.5, intercept=-1000.0)
    stack = read_dicom_series(tmp_path)
    expected = np.rint((volume + 1000.0) / 0.5) * 0.5 - 1000.0
    np.testing.assert_array_equal(stack.image, expected)
    np.testing.assert_allclose(stack.spacing, SPACING, rtol=0, atol=1e-12)
    np.testing.assert_allclose(stack.origin, ORIGIN, rtol=0, atol=1e-12)


def test_slice_order_comes_from_the_positions_not_the_file_names(tmp_path):
    volume = _volume(1)
    names = [f"Z{n:03d}.dcm" for n in np.random.default_rng(2).permutation(volume.shape[0])]
    write_dicom_series(tmp_path, volume, SPACING, ORIGIN, names=names)
    stack = read_dicom_series(tmp_path)
    np.testing.assert_array_equal(stack.image, volume)


def test_a_sagittal_series_is_turned_onto_the_patient_axes(tmp_path):
    """The axial volume written slice by slice along x (sagittal: rows along -z, columns along +y)."""
    volume = _volume(3)                                 # (z, y, x) on LPS
    axial = tmp_path / "axial"
    write_dicom_series(axial, volume, SPACING, ORIGIN)
    sagittal = tmp_path / "sagittal"
    dx, dy, dz = SPACING
    nz = volume.shape[0]
    # slice i (x), row r (superior to inferior), column c (y): value volume[nz - 1 - r, c, i]
    slices = np.transpose(volume, (2, 0, 1))[:, ::-1, :]
    paths = write_dicom_series(sagittal, slices, (dy, dz, dx), (0, 0, 0))
    for i, path in enumerate(paths):
        _edit(path, ImageOrientationPatient=[0, 1, 0, 0, 0, -1],
              ImagePositionPatient=[(ORIGIN[0] + i * dx) * 1000, ORIGIN[1] * 1000, (ORIGIN[2] + (nz - 1) * dz) * 1000],
              PixelSpacing=[dz * 1000, dy * 1000])
    a, b = read_dicom_series(axial), read_dicom_series(sagittal)
    np.testing.assert_array_equal(b.image, a.image)
    np.testing.assert_allclose(b.spacing, a.spacing, atol=1e-12)
    np.testing.assert_allclose(b.origin, a.origin, atol=1e-12)


def test_a_folder_of_two_series_needs_one_named(tmp_path):
    write_dicom_series(tmp_path, _volume(4), SPACING, ORIGIN, series_number=3, description="T1 axial",
                       names=[f"a{k}.dcm" for k in range(6)])
    write_dicom_series(tmp_path, _volume(5), SPACING, ORIGIN, series_number=7, description="PD axial",
                       names=[f"b{k}.dcm" for k in range(6)])
    series = list_series(tmp_path)
    assert [s.number for s in series] == [3, 7]
    with pytest.raises(InputFileError, match=r"2 DICOM series here.*--series.*T1 axial.*PD axial"):
        read_dicom_series(tmp_path)
    np.testing.assert_array_equal(read_dicom_series(tmp_path, "7").image, _volume(5))
    np.testing.assert_array_equal(read_dicom_series(tmp_path, series[0].uid).image, _volume(4))
    with pytest.raises(InputFileError, match="no series '9'"):
        read_dicom_series(tmp_path, "9")


def test_a_missing_slice_names_its_neighbours(tmp_path):
    paths = write_dicom_series(tmp_path, _volume(6), SPACING, ORIGIN)
    paths[3].unlink()
    with pytest.raises(InputFileError, match=r"1 slice\(s\) missing between IM0003\.dcm and IM0005\.dcm"):
        read_dicom_series(tmp_path)


def test_oblique_slices_and_gantry_tilt_are_refused(tmp_path):
    oblique = tmp_path / "oblique"
    paths = write_dicom_series(oblique, _volume(7), SPACING, ORIGIN)
    c, s = np.cos(np.radians(10)), np.sin(np.radians(10))
    for path in paths:
        _edit(path, ImageOrientationPatient=[c, s, 0, -s, c, 0])
    with pytest.raises(InputFileError, match=r"oblique slices.*10\.00° off"):
        read_dicom_series(oblique)
    tilted = tmp_path / "tilted"
    paths = write_dicom_series(tilted, _volume(8), SPACING, ORIGIN)
    for k, path in enumerate(paths):      # each slice shifted 1 mm further posterior: a gantry tilt
        position = [float(v) for v in pydicom.dcmread(path).ImagePositionPatient]
        _edit(path, ImagePositionPatient=[position[0], position[1] + k * 1.0, position[2]])
    with pytest.raises(InputFileError, match="gantry tilt"):
        read_dicom_series(tilted)


def test_a_corrupt_file_and_an_empty_folder_are_named(tmp_path):
    paths = write_dicom_series(tmp_path / "s", _volume(9), SPACING, ORIGIN)
    data = paths[2].read_bytes()
    paths[2].write_bytes(data[:200])
    with pytest.raises(InputFileError, match=r"IM0003\.dcm"):
        read_dicom_series(tmp_path / "s")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputFileError, match="no DICOM files"):
        read_dicom_series(tmp_path / "empty")


def test_cli_lists_the_series_when_none_is_named(tmp_path, capsys):
    folder = tmp_path / "dicom"
    write_dicom_series(folder, _volume(10), SPACING, ORIGIN, series_number=1, names=[f"a{k}.dcm" for k in range(6)])
    write_dicom_series(folder, _volume(11), SPACING, ORIGIN, series_number=2, names=[f"b{k}.dcm" for k in range(6)])
    assert main(["mri", "landmarks", str(folder), "--out", str(tmp_path / "lm")]) == 1
    err = capsys.readouterr().err
    assert "2 DICOM series" in err and "series 1" in err and "series 2" in err and "Traceback" not in err
    assert main(["mri", "landmarks", str(folder), "--orientation", "RAS", "--out", str(tmp_path / "lm")]) == 1
    assert "LPS" in capsys.readouterr().err
