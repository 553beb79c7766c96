"""DICOM MR series: a folder of slices → one :class:`~mobilebody.io.surfaces.ImageStack` in LPS patient axes.

The geometry comes from the tags, never from file names: ``ImageOrientationPatient`` (row and column directions),
``ImagePositionPatient`` (the first voxel's centre), ``PixelSpacing`` (row pitch, column pitch) and the slices'
positions along the slice normal, which also give their order and pitch.  ``RescaleSlope``/``RescaleIntercept``
are applied.  The stack's axes are DICOM's patient axes LPS (x to the patient's left, y posterior, z superior):
an axial, sagittal or coronal series is turned into them exactly (axis permutations and flips); an oblique series
(directions more than 0.01° off the patient axes), a gantry tilt (slice positions sliding along the slice plane), a
missing slice (a gap in the positions) or two slices at one position are errors naming the files.

A folder holding several series is read when the caller names one (``series``: a SeriesInstanceUID or a
SeriesNumber); otherwise the error lists them.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputFileError
from .surfaces import ImageStack

__all__ = ["DICOM_ORIENTATION", "DicomSeries", "is_dicom_file", "is_dicom_folder", "list_series",
           "read_dicom_series", "write_dicom_series"]

#: the patient axes of DICOM (and of the stacks read here): +x left, +y posterior, +z superior
DICOM_ORIENTATION = "LPS"
MM = 1e-3
#: directions further than this from a patient axis make a series oblique (cos of 0.01°)
_AXIS_TOLERANCE = 1.0 - np.cos(np.radians(0.01))
#: slice positions may scatter by this fraction of the pitch (scanners round to 1e-3 mm or so)
_PITCH_TOLERANCE = 0.01


def is_dicom_file(path: Path) -> bool:
    """A DICOM Part 10 file: 128 bytes of preamble, then ``DICM``."""
    try:
        with open(path, "rb") as handle:
            handle.seek(128)
            return handle.read(4) == b"DICM"
    except OSError:
        return False


def _dicom_files(folder: Path) -> list[Path]:
    """The folder's DICOM files but the DICOMDIR index."""
    return sorted(p for p in folder.iterdir() if p.is_file() and p.name.upper() != "DICOMDIR" and is_dicom_file(p))


def is_dicom_folder(path: Path) -> bool:
    """A folder with at least one DICOM file in it."""
    return path.is_dir() and any(p.is_file() and is_dicom_file(p) for p in path.iterdir())


@dataclass(frozen=True)
class DicomSeries:
    """One series of a folder: its UID, number, description, modality and files."""

    uid: str
    number: int | None
    description: str
    modality: str
    files: tuple[Path, ...]

    def describe(self) -> str:
        return (f"series {self.number if self.number is not None else '-'} ({self.modality}, "
                f"{self.description or 'no description'}, {len(self.files)} slices) UID {self.uid}")


def _pydicom():
    try:
        import pydicom
    except ImportError:                                      # pragma: no cover - a declared dependency
        raise InputFileError("DICOM", "reading DICOM needs pydicom: pip install pydicom") from None
    return pydicom


def _headers(folder: Path) -> list[tuple[Path, object]]:
    pydicom = _pydicom()
    out = []
    for path in _dicom_files(folder):
        try:
            header = pydicom.dcmread(path, stop_before_pixels=True)
        except Exception as error:                          # pydicom raises many kinds on a broken file
            raise InputFileError(path, f"not a readable DICOM file ({type(error).__name__}: {error})") from None
        if not str(getattr(header, "SeriesInstanceUID", "")):
            raise InputFileError(path, "no SeriesInstanceUID: not an image slice, or the file is truncated")
        out.append((path, header))
    if not out:
        raise InputFileError(folder, "no DICOM files (Part 10, 'DICM' at byte 128) in this folder")
    return out


def list_series(folder: str | Path) -> list[DicomSeries]:
    """The series of a DICOM folder, by SeriesNumber then UID."""
    return _series(_headers(Path(folder)))


def _series(headers: list[tuple[Path, object]]) -> list[DicomSeries]:
    groups: dict[str, list] = {}
    for path, header in headers:
        groups.setdefault(str(getattr(header, "SeriesInstanceUID", "")), []).append((path, header))
    series = []
    for uid, members in groups.items():
        header = members[0][1]
        number = getattr(header, "SeriesNumber", None)
        series.append(DicomSeries(uid, int(number) if number not in (None, "") else None,
                                  str(getattr(header, "SeriesDescription", "")), str(getattr(header, "Modality", "")),
                                  tuple(p for p, _ in members)))
    return sorted(series, key=lambda s: (s.number is None, s.number or 0, s.uid))


def _choose(folder: Path, series: list[DicomSeries], wanted: str | None) -> DicomSeries:
    if wanted is None:
        if len(series) == 1:
            return series[0]
        listing = "; ".join(s.describe() for s in series)
        raise InputFileError(folder, f"{len(series)} DICOM series here: name one with --series UID|NUMBER "
                                     f"({listing})")
    for s in series:
        if wanted == s.uid or (s.number is not None and wanted.strip().isdigit() and int(wanted) == s.number):
            return s
    raise InputFileError(folder, f"no series {wanted!r}; there are: " + "; ".join(s.describe() for s in series))


def _vector(path: Path, header, name: str, size: int) -> np.ndarray:
    value = getattr(header, name, None)
    try:
        array = np.asarray([float(v) for v in value], dtype=float)
    except (TypeError, ValueError):
        array = np.zeros(0)
    if array.shape != (size,) or not np.isfinite(array).all():
        raise InputFileError(path, f"{name} missing or malformed ({value!r}): the slice geometry cannot be read")
    return array


def _axis_of(path: Path, direction: np.ndarray, what: str) -> tuple[int, float]:
    """(patient axis, sign) of a unit direction that must lie along one of the patient axes."""
    direction = direction / np.linalg.norm(direction)
    axis = int(np.argmax(np.abs(direction)))
    if 1.0 - abs(direction[axis]) > _AXIS_TOLERANCE:
        angle = np.degrees(np.arccos(min(1.0, abs(direction[axis]))))
        raise InputFileError(path, f"oblique slices: the {what} direction {np.round(direction, 4).tolist()} is "
                                   f"{angle:.2f}° off the patient axes (only axial, sagittal and coronal series "
                                   f"are read)")
    return axis, float(np.sign(direction[axis]))


def _geometry(files: Iterable[tuple[Path, object]]):
    """Slices sorted along the normal, with the series' directions, pitches and first position (mm)."""
    files = list(files)
    first_path, first = files[0]
    orientation = _vector(first_path, first, "ImageOrientationPatient", 6)
    row, column = orientation[:3], orientation[3:]
    normal = np.cross(row, column)
    spacing = _vector(first_path, first, "PixelSpacing", 2)            # (row pitch, column pitch)
    shape = (int(getattr(first, "Rows", 0)), int(getattr(first, "Columns", 0)))
    positions = []
    for path, header in files:
        if not np.allclose(_vector(path, header, "ImageOrientationPatient", 6), orientation, atol=1e-4):
            raise InputFileError(path, f"ImageOrientationPatient differs from {first_path.name}'s: not one stack")
        if not np.allclose(_vector(path, header, "PixelSpacing", 2), spacing, atol=1e-6):
            raise InputFileError(path, f"PixelSpacing differs from {first_path.name}'s: not one stack")
        if (int(getattr(header, "Rows", 0)), int(getattr(header, "Columns", 0))) != shape:
            raise InputFileError(path, f"image size differs from {first_path.name}'s: not one stack")
        positions.append(_vector(path, header, "ImagePositionPatient", 3))
    positions = np.array(positions)
    along = positions @ normal
    order = np.argsort(along, kind="stable")
    files = [files[k] for k in order]
    positions, along = positions[order], along[order]
    if len(files) > 1:
        steps = np.diff(along)
        same = np.flatnonzero(steps < 1e-6)
        if same.size:
            k = int(same[0])
            raise InputFileError(files[k + 1][0], f"at the same slice position as {files[k][0].name} "
                                                  f"({along[k]:.3f} mm along the normal): two series mixed?")
        pitch = float(np.median(steps))
        gaps = np.flatnonzero(steps > (1.0 + _PITCH_TOLERANCE) * pitch)
        if gaps.size:
            k = int(gaps[0])
            missing = int(round(steps[k] / pitch)) - 1
            raise InputFileError(files[k][0].parent, f"{max(missing, 1)} slice(s) missing between "
                                                     f"{files[k][0].name} and {files[k + 1][0].name} (positions "
                                                     f"{along[k]:.3f} and {along[k + 1]:.3f} mm, pitch {pitch:.3f} "
                                                     f"mm)")
        if np.any(np.abs(steps - pitch) > _PITCH_TOLERANCE * pitch):
            raise InputFileError(files[0][0].parent, "slice positions are not evenly spaced: cannot be one stack")
        in_plane = positions - positions[0] - np.outer(along - along[0], normal)
        slide = float(np.max(np.linalg.norm(in_plane, axis=1)))
        if slide > _PITCH_TOLERANCE * pitch * len(files):
            tilt = np.degrees(np.arctan2(np.linalg.norm(in_plane[-1]), along[-1] - along[0]))
            raise InputFileError(files[0][0].parent, f"gantry tilt: the slice positions slide {slide:.2f} mm along "
                                                     f"the slice plane ({tilt:.2f}° tilt); resample the series "
                                                     f"onto an orthogonal grid first")
    else:
        thickness = float(getattr(files[0][1], "SpacingBetweenSlices", 0) or getattr(files[0][1], "SliceThickness",
                                                                                        0) or 0)
        if not thickness > 0:
            raise InputFileError(files[0][0], "a single slice without SliceThickness: no slice pitch")
        pitch = thickness
    return files, row, column, normal, spacing, pitch, positions[0]


def _pixels(path: Path) -> np.ndarray:
    pydicom = _pydicom()
    try:
        dataset = pydicom.dcmread(path)
        pixels = dataset.pixel_array.astype(float)
    except Exception as error:
        raise InputFileError(path, f"cannot decode the pixel data ({type(error).__name__}: {error})") from None
    if pixels.ndim != 2:
        raise InputFileError(path, f"pixel data of shape {pixels.shape}: one 2-D grey slice per file expected "
                                   f"(multi-frame and colour images are not read)")
    slope = float(getattr(dataset, "RescaleSlope", 1.0) or 1.0)
    intercept = float(getattr(dataset, "RescaleIntercept", 0.0) or 0.0)
    return pixels * slope + intercept


def read_dicom_series(folder: str | Path, series: str | None = None) -> ImageStack:
    """Read one DICOM series of ``folder`` as an image stack in LPS patient axes (metres, rescaled values)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputFileError(folder, "not a folder of DICOM files")
    headers = dict(_headers(folder))                 # each file's header read once
    chosen = _choose(folder, _series(list(headers.items())), series)
    files, row, column, normal, spacing, pitch, corner = _geometry((p, headers[p]) for p in chosen.files)
    volume = np.stack([_pixels(path) for path, _ in files])          # (slice, row, column)
    # array axes (slice, row, column) step along (normal, column direction, row direction) by these pitches (mm)
    steps = [(normal, pitch), (column, float(spacing[0])), (row, float(spacing[1]))]
    axes = [_axis_of(files[0][0], d, what) for (d, _), what in zip(steps, ("slice normal", "column", "row"))]
    if len({a for a, _ in axes}) != 3:
        raise InputFileError(files[0][0], "the row, column and slice directions are not three different axes")
    origin = corner.copy()
    for k, (axis, sign) in enumerate(axes):
        if sign < 0:                    # flip the array axis so that it runs along +axis; the origin moves
            volume = np.flip(volume, axis=k)
            origin[axis] -= (volume.shape[k] - 1) * steps[k][1]
    # put the array axes in (z, y, x) order: array axis k runs along patient axis axes[k][0]
    permutation = [next(k for k, (axis, _) in enumerate(axes) if axis == target) for target in (2, 1, 0)]
    volume = np.ascontiguousarray(np.transpose(volume, permutation))
    pitch_of = {axis: steps[k][1] for k, (axis, _) in enumerate(axes)}
    voxel = np.array([pitch_of[0], pitch_of[1], pitch_of[2]]) * MM
    return ImageStack(image=volume, spacing=voxel, origin=origin * MM,
                      source=f"{folder} ({chosen.describe()})")


def write_dicom_series(folder: str | Path, image: np.ndarray, spacing, origin, *, series_uid: str | None = None,
                       series_number: int = 1, description: str = "MobileBody", names=None, slope: float = 1.0,
                       intercept: float = 0.0) -> list[Path]:
    """Write a (Z, Y, X) volume on LPS axes (``spacing`` (dx, dy, dz) m, ``origin`` the first voxel's centre, m) as
    an axial MR series, one file per slice (``names``: file names in slice order; default ``IM0001.dcm`` …).
    Stored values are ``(image - intercept) / slope`` rounded to uint16; for test phantoms and exports."""
    _pydicom()                                  # a clear error without it
    from pydicom.dataset import FileDataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, MRImageStorage, generate_uid

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    image = np.asarray(image)
    stored = np.rint((image - intercept) / slope)
    if stored.min() < 0 or stored.max() > 65535:
        raise ValueError("values do not fit uint16 after the rescale")
    stored = stored.astype(np.uint16)
    spacing, origin = np.asarray(spacing, float) / MM, np.asarray(origin, float) / MM
    series_uid = series_uid or generate_uid()
    study_uid, frame_uid = generate_uid(), generate_uid()
    names = names or [f"IM{k + 1:04d}.dcm" for k in range(image.shape[0])]
    paths = []
    for k in range(image.shape[0]):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = MRImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = FileDataset(str(folder / names[k]), {}, file_meta=meta, preamble=b"\0" * 128)
        ds.SOPClassUID, ds.SOPInstanceUID = MRImageStorage, meta.MediaStorageSOPInstanceUID
        ds.Modality, ds.PatientName, ds.PatientID = "MR", "Phantom^MobileBody", "MB0001"
        ds.StudyInstanceUID, ds.SeriesInstanceUID, ds.FrameOfReferenceUID = study_uid, series_uid, frame_uid
        ds.SeriesNumber, ds.InstanceNumber, ds.SeriesDescription = series_number, k + 1, description
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        ds.ImagePositionPatient = [float(origin[0]), float(origin[1]), float(origin[2] + k * spacing[2])]
        ds.PixelSpacing = [float(spacing[1]), float(spacing[0])]
        ds.SliceThickness = float(spacing[2])
        ds.Rows, ds.Columns = image.shape[1], image.shape[2]
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
        ds.RescaleSlope, ds.RescaleIntercept = slope, intercept
        ds.PixelData = stored[k].tobytes()
        ds.save_as(folder / names[k], enforce_file_format=True)
        paths.append(folder / names[k])
    return paths
