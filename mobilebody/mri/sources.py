"""What ``--mri SOURCE`` / ``mobilebody mri landmarks SOURCE`` accept, and turning it into landmarks.

SOURCE is one of: a folder of DICOM MR slices (one series, or the one named by ``series``; LPS patient axes
from its tags, :mod:`mobilebody.io.dicom`); an image stack (``.npz`` with ``image``/``spacing``/``origin``, ``.npy`` with a spacing, or a
folder of slice images with ``stack.json``), segmented here; a bone surface file (mesh or point cloud), named by
its file stem (``femur_r.vtp``); a folder of per-bone surface files; or a ``landmarks.json`` written by
``mobilebody mri landmarks``.  The orientation of the source's axes (see
:func:`mobilebody.mri.landmarks.orientation_matrix`) is taken from the file where it records one (the phantom's
``.npz``, ``landmarks.json``, ``stack.json``), else from the caller, else RAS (x right, y anterior, z superior:
the NIfTI and STAPLE convention).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputFileError, MobileBodyError
from ..io.dicom import (
    DICOM_ORIENTATION,
    is_dicom_file,
    is_dicom_folder,
    read_dicom_series,
)
from ..io.limits import load_npz
from ..io.surfaces import (
    SLICE_SUFFIXES,
    SURFACE_SUFFIXES,
    read_bone_folder,
    read_image_stack,
    read_surface,
    split_shells,
)
from .fusion import read_landmarks_json
from .landmarks import BoneLandmarks, extract_landmarks
from .segmentation import segment_bones

__all__ = ["MriSource", "load_mri_source", "split_calcaneus", "DEFAULT_ORIENTATION"]

DEFAULT_ORIENTATION = "RAS"


@dataclass
class MriSource:
    """Landmarks of a source, with the surfaces they came from (empty for a landmarks file)."""

    path: Path
    kind: str                   # "DICOM series", "image stack", "surface", "surface folder", "landmarks"
    orientation: str
    landmarks: dict[str, BoneLandmarks]
    surfaces: dict = field(default_factory=dict)
    segmentation: object = None


def _recorded_orientation(path: Path) -> str | None:
    try:
        if path.is_file() and path.suffix.lower() == ".npz":
            with load_npz(path) as data:
                if "orientation" in data.files:
                    return str(data["orientation"])
        if path.is_dir() and (path / "stack.json").is_file():
            return json.loads((path / "stack.json").read_text()).get("orientation")
    except (OSError, ValueError):
        return None
    return None


def _is_image_npz(path: Path) -> bool:
    try:
        with load_npz(path) as data:
            return "image" in data.files
    except (OSError, ValueError):
        return False


def load_mri_source(source: str | Path, orientation: str | None = None, side: str = "R",
                    unit: str = "auto", series: str | None = None) -> MriSource:
    """Read ``source`` and extract its functional landmarks (``side``: the leg the scan shows; ``series``: the
    series of a DICOM folder holding several, by UID or number)."""
    path = Path(source)
    if not path.exists():
        raise InputFileError(path, "MRI source not found")
    if is_dicom_folder(path) or (path.is_file() and is_dicom_file(path)):
        folder = path if path.is_dir() else path.parent
        if orientation and orientation.upper() != DICOM_ORIENTATION:
            raise InputFileError(folder, f"a DICOM series is in the LPS patient axes its tags state, not "
                                         f"{orientation.upper()}")
        stack = read_dicom_series(folder, series)
        segmentation = segment_bones(stack.image, stack.spacing, stack.origin)
        surfaces = {k: v for k, v in segmentation.surfaces.items() if k != "other"}
        return MriSource(folder, "DICOM series", DICOM_ORIENTATION,
                         _extract(folder, surfaces, side, DICOM_ORIENTATION, segmentation.normals), surfaces,
                         segmentation)
    if series is not None:
        raise InputFileError(path, "--series names a series of a DICOM folder; this is not one")
    recorded = _recorded_orientation(path)
    if recorded and orientation and recorded.upper() != orientation.upper():
        raise InputFileError(path, f"the file records orientation {recorded}, but {orientation} was given")
    code = (orientation or recorded or DEFAULT_ORIENTATION).upper()
    suffix = path.suffix.lower()
    if path.is_file() and suffix == ".json":
        landmarks, code = read_landmarks_json(path)
        return MriSource(path, "landmarks", code, landmarks)
    image_stack = (path.is_file() and (suffix == ".npy" or (suffix == ".npz" and _is_image_npz(path)))) or (
        path.is_dir() and any(p.suffix.lower() in SLICE_SUFFIXES for p in path.iterdir()))
    if image_stack:
        stack = read_image_stack(path)
        segmentation = segment_bones(stack.image, stack.spacing, stack.origin)
        surfaces = {k: v for k, v in segmentation.surfaces.items() if k != "other"}
        return MriSource(path, "image stack", code, _extract(path, surfaces, side, code, segmentation.normals),
                         surfaces, segmentation)
    if path.is_dir():
        surfaces = _split_foot(read_bone_folder(path, unit=unit))
        return MriSource(path, "surface folder", code, _extract(path, surfaces, side, code), surfaces)
    if suffix in SURFACE_SUFFIXES:
        surfaces = {path.stem: read_surface(path, unit=unit).points}
        return MriSource(path, "surface", code, _extract(path, surfaces, side, code), surfaces)
    raise InputFileError(path, f"not an MRI source (image stack, surface file or folder, landmarks.json); "
                               f"suffix {suffix!r}")


def split_calcaneus(points: np.ndarray, faces: np.ndarray, talus: np.ndarray):
    """A foot mesh of several shells (STAPLE's ``calcn``) as the calcaneus, the shell whose centroid lies nearest
    the talus's (it sits under it; the mid-foot block is larger), and the other shells: ``(calcaneus, others)``,
    each shell ``(vertices, faces)``; ``None`` for a single shell."""
    shells = split_shells(points, faces)
    if len(shells) < 2:
        return None
    centre = np.asarray(talus, dtype=float).mean(axis=0)
    nearest = int(np.argmin([np.linalg.norm(v.mean(axis=0) - centre) for v, _ in shells]))
    return shells[nearest], [shell for i, shell in enumerate(shells) if i != nearest]


def _split_foot(bones: dict) -> dict:
    """Surface points by bone name; a multi-shell calcaneus mesh next to a talus splits into ``calcaneus`` and
    ``forefoot`` (:func:`split_calcaneus`), so that the Chopart joint line can be found between them."""
    surfaces = {name: s.points for name, s in bones.items()}
    talus = next((s.points for name, s in bones.items() if name.lower().startswith("talus")), None)
    heel = next((name for name in bones if name.lower().startswith(("calcn", "calcaneus"))), None)
    if talus is None or heel is None or bones[heel].faces is None or any(
            name.lower().startswith("forefoot") for name in bones):
        return surfaces
    split = split_calcaneus(bones[heel].points, bones[heel].faces, talus)
    if split is not None:
        surfaces[heel] = split[0][0]
        surfaces["forefoot" + heel[len(heel.rstrip("_lrLR")):]] = np.vstack([v for v, _ in split[1]])
    return surfaces


def _extract(path: Path, surfaces: dict, side: str, orientation: str,
             normals: dict | None = None) -> dict[str, BoneLandmarks]:
    try:
        return extract_landmarks(surfaces, side, orientation, normals)
    except MobileBodyError as error:
        raise InputFileError(path, f"landmarks: {error}") from None
