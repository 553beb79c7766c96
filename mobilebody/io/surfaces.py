"""Bone surfaces (meshes and point clouds) and image stacks (MRI/CT slices) read from files, in metres.

:func:`read_surface` reads one bone surface from ``.npz`` (STAPLE layout), ``.vtp`` (VTK XML PolyData, as in the
OpenSim geometry folders), ``.stl``, ``.obj``, ``.ply`` or a point cloud (``.xyz``, ``.txt``, ``.csv``, ``.pts``);
:func:`read_bone_folder` reads every such file of a folder.  Polygons with more than three vertices are split
into triangle fans.  Files hold millimetres or metres; the unit is detected from the size of the bone unless it
is given.

:func:`read_image_stack` reads a voxel image from ``.npz`` (the layout of
:func:`mobilebody.synthetic.mri.write_phantom`), ``.npy`` or a folder of 2-D slice images with a ``stack.json``;
:func:`write_slice_folder` writes the latter.

Everything returned is in metres, points as ``(N, 3)`` float64; millimetres exist only inside the files.  Every
bad input raises :class:`~mobilebody.errors.InputFileError` (or its subclass
:class:`~mobilebody.errors.UnitError`) whose one-line message starts with the offending file.
"""

from __future__ import annotations

import base64
import contextlib
import json
import re
import struct
import xml.etree.ElementTree as ET
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputFileError, MobileBodyError, OutputPathError, UnitError
from ._atomic import atomic_output
from .limits import check_size, load_npy, load_npz

__all__ = ["MM_ABOVE", "M_BELOW", "SLICE_SUFFIXES", "SURFACE_SUFFIXES", "ImageStack", "Surface", "sample_surface",
           "split_shells", "read_bone_folder", "read_image_stack", "read_surface", "write_slice_folder"]

MM = 1e-3                                          # metres per millimetre

#: File suffixes :func:`read_surface` reads (case-insensitive).
SURFACE_SUFFIXES = (".npz", ".vtp", ".stl", ".obj", ".ply", ".xyz", ".txt", ".csv", ".pts")

#: Slice image suffixes of a slice folder (case-insensitive).
SLICE_SUFFIXES = (".png", ".tif", ".tiff", ".bmp", ".pgm")

#: Unit detection: a largest bounding-box extent above MM_ABOVE means millimetres, below M_BELOW metres.  Bones
#: span 0.02-1 m, i.e. 20-1000 in mm and 0.02-1 in m, so the band between is never a bone in either unit.
MM_ABOVE = 3.0
M_BELOW = 1.5

#: Plausible voxel sizes, m (0.01-50 mm): outside, the spacing was almost certainly given in the wrong unit.
_SPACING_RANGE = (1e-5, 0.05)

_KINDS = {".npz": "NumPy .npz archive", ".vtp": "VTK XML PolyData", ".stl": "STL", ".obj": "Wavefront OBJ",
          ".ply": "PLY", ".xyz": "point cloud", ".txt": "point cloud", ".csv": "point cloud", ".pts": "point cloud"}

# What numpy, xml, zlib and friends raise on malformed content; each becomes one InputFileError line.
_PARSE_ERRORS = (ValueError, TypeError, KeyError, IndexError, OverflowError, EOFError, UnicodeError, zlib.error,
                 struct.error, zipfile.BadZipFile, ET.ParseError)


@dataclass(frozen=True, eq=False)      # eq=False: arrays have no truth value, so field-wise == would raise
class Surface:
    """A bone surface: a triangle mesh, or a point cloud when ``faces`` is None.

    Attributes
    ----------
    points : ndarray (N, 3) float64
        Vertex coordinates, m, in the frame of the file.
    faces : ndarray (F, 3) int64 or None
        0-based vertex indices of the triangles; None for a point cloud.
    source : str
        The file read.
    unit : str
        The length unit the file was in: ``"mm"`` or ``"m"``.
    """

    points: np.ndarray
    faces: np.ndarray | None
    source: str
    unit: str


def sample_surface(points: np.ndarray, faces: np.ndarray, spacing: float = 0.001, seed: int = 0) -> np.ndarray:
    """Points spread uniformly over a triangle mesh's area, about one per ``spacing``² (m), seeded.

    A mesh's vertices are not a uniform sample of its surface (meshing puts them densely where the surface bends,
    sparsely on flat parts), so a landmark taken as an extreme or a weighted mean of the vertices leans toward
    where they cluster; on the area samples it is the surface's.  Each triangle gets ``floor(area/spacing² + u)``
    points (``u`` uniform in [0, 1): the expected count is proportional to its area) at uniform barycentric
    positions."""
    tri = np.asarray(points, dtype=float)[np.asarray(faces)]                  # (F, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    count = np.floor(area / spacing ** 2 + rng.random(len(area))).astype(np.int64)
    owner = np.repeat(np.arange(len(area)), count)
    a, b = rng.random((2, len(owner)))
    flip = a + b > 1.0                                                        # fold the unit square onto the triangle
    a[flip], b[flip] = 1.0 - a[flip], 1.0 - b[flip]
    t = tri[owner]
    return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])


def split_shells(points: np.ndarray, faces: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """A mesh's connected shells (vertices, faces re-indexed), largest first: the bones of a file that holds
    several (STAPLE's ``calcn``: the calcaneus, the fused mid-foot with the first metatarsals, the others)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    points, faces = np.asarray(points, dtype=float), np.asarray(faces)
    n = len(points)
    edges = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]]])
    _, label = connected_components(coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n)),
                                    directed=False)
    shells = []
    for index in np.argsort(-np.bincount(label), kind="stable"):
        keep = label == index
        if not keep.any() or not keep[faces].any():
            continue                                              # an unreferenced vertex
        remap = np.cumsum(keep) - 1
        shells.append((points[keep], remap[faces[keep[faces[:, 0]]]]))
    return shells


@dataclass(frozen=True, eq=False)
class ImageStack:
    """A voxel image (e.g. an MRI series) with its geometry.

    Attributes
    ----------
    image : ndarray (Z, Y, X)
        Voxel values as read (integer or float); axis 0 is the slice, axis 1 the row, axis 2 the column.
    spacing : ndarray (3,) float64
        Voxel size ``(dx, dy, dz)``, m: column, row and slice pitch.
    origin : ndarray (3,) float64
        Centre of voxel ``(0, 0, 0)``, m.
    source : str
        The file or folder read.
    """

    image: np.ndarray
    spacing: np.ndarray
    origin: np.ndarray
    source: str = ""

    def __post_init__(self):
        for name in ("spacing", "origin"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != (3,):
                raise ValueError(f"ImageStack.{name} must have 3 values (x, y, z), got shape {value.shape}")
            object.__setattr__(self, name, value)

    def voxel_centres(self, index) -> np.ndarray:
        """Coordinates (m) of the centres of voxels ``index`` ``(..., 3)`` given as (k, j, i) = (slice, row, column)."""
        index = np.asarray(index, dtype=np.float64)
        return self.origin + self.spacing * index[..., ::-1]


# ---------------------------------------------------------------------------------------------------- surfaces

def read_surface(path: str | Path, unit: str = "auto") -> Surface:
    """Read a bone surface (mesh or point cloud) and return it in metres.

    Parameters
    ----------
    path : path-like
        A ``.npz`` (arrays ``points`` and optional ``faces``, 0-based), ``.vtp`` (VTK XML PolyData: ASCII or inline
        base64 binary, optionally zlib-compressed), ``.stl`` (ASCII or binary), ``.obj``, ``.ply`` (ASCII or
        binary) or point-cloud file (``.xyz``, ``.txt``, ``.csv``, ``.pts``: the first three numeric columns,
        separated by whitespace, commas or semicolons; header lines before the first numeric row are skipped).
    unit : {"auto", "mm", "m"}
        Unit of the file's coordinates.  ``"auto"``: millimetres if the largest bounding-box extent exceeds
        :data:`MM_ABOVE` (3.0), metres if it is below :data:`M_BELOW` (1.5); in between a
        :class:`~mobilebody.errors.UnitError` asks for an explicit unit.

    Returns
    -------
    Surface
        Points in metres; STL vertices shared by several triangles are merged (their order is not the file's).
    """
    path = Path(path)
    _check_unit(path, unit)
    _check_file(path)
    suffix = path.suffix.lower()
    reader = _SURFACE_READERS.get(suffix)
    if reader is None:
        raise InputFileError(path, f"unknown surface file type {suffix or '(no suffix)'!r} "
                                   f"(expected one of {', '.join(SURFACE_SUFFIXES)})")
    with _file_errors(path, f"cannot parse as {_KINDS[suffix]}"):
        points, faces = reader(path)
    points, faces = _validated(path, points, faces)
    file_unit = _file_unit(path, points, unit)
    scale = MM if file_unit == "mm" else 1.0
    return Surface(points=points * scale, faces=faces, source=str(path), unit=file_unit)


def read_bone_folder(folder: str | Path, unit: str = "auto") -> dict[str, Surface]:
    """Read every surface file of ``folder`` (not its sub-folders), keyed by file stem (e.g. ``"femur_r"``).

    Every file with a suffix of :data:`SURFACE_SUFFIXES` is read (hidden files are skipped), so a ``.txt`` or
    ``.csv`` that is not a point cloud is an error naming that file.  Keys are in natural order of the names;
    ``unit`` applies to every file ("auto" decides per file).
    """
    folder = Path(folder)
    _check_unit(folder, unit)
    if not folder.exists():
        raise InputFileError(folder, "folder not found")
    if not folder.is_dir():
        raise InputFileError(folder, "not a folder")
    files = sorted((p for p in folder.iterdir() if p.suffix.lower() in SURFACE_SUFFIXES and p.is_file()
                    and not p.name.startswith(".")), key=lambda p: _natural_key(p.name))
    if not files:
        raise InputFileError(folder, f"no surface files ({', '.join(SURFACE_SUFFIXES)}) in the folder")
    by_stem: dict[str, Path] = {}
    for p in files:
        if p.stem in by_stem:
            raise InputFileError(folder, f"two files for bone {p.stem!r}: {by_stem[p.stem].name} and {p.name}")
        by_stem[p.stem] = p
    return {stem: read_surface(p, unit) for stem, p in by_stem.items()}


def _check_unit(path: Path, unit: str) -> None:
    if unit not in ("auto", "mm", "m"):
        raise UnitError(path, f"unknown unit {unit!r} (expected 'auto', 'mm' or 'm')")


def _check_file(path: Path) -> None:
    if not path.exists():
        raise InputFileError(path, "file not found")
    if not path.is_file():
        raise InputFileError(path, "not a regular file")


@contextlib.contextmanager
def _file_errors(path: Path, parse_problem: str):
    """Turn a reader's low-level failures into one-line InputFileErrors naming ``path``."""
    try:
        yield
    except InputFileError:
        raise
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror or exc}") from None
    except _PARSE_ERRORS as exc:
        raise InputFileError(path, f"{parse_problem}: {_one_line(exc)}") from None


def _one_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    text = lines[0] if lines else type(exc).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def _validated(path: Path, points, faces) -> tuple[np.ndarray, np.ndarray | None]:
    """Points as (N, 3) finite float64 and faces as (F, 3) int64 within range (None if there are none)."""
    points = np.asarray(points)
    if points.dtype.kind not in "iuf":
        raise InputFileError(path, f"coordinates are not real numbers (dtype {points.dtype})")
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputFileError(path, f"points must be an (N, 3) array, got shape {points.shape}")
    if points.shape[0] == 0:
        raise InputFileError(path, "empty point set (no vertices)")
    points = points.astype(np.float64)
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise InputFileError(path, f"{bad.size} vertices with non-finite coordinates (first: vertex {bad[0]} "
                                   f"= {points[bad[0]].tolist()})")
    if faces is None:
        return points, None
    faces = np.asarray(faces)
    if faces.dtype.kind not in "iu":
        raise InputFileError(path, f"face indices are not integers (dtype {faces.dtype})")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise InputFileError(path, f"faces must be an (F, 3) array of triangles, got shape {faces.shape}")
    if faces.shape[0] == 0:
        return points, None
    faces = faces.astype(np.int64)
    n = points.shape[0]
    if faces.min() < 0 or faces.max() >= n:
        row = int(np.flatnonzero(((faces < 0) | (faces >= n)).any(axis=1))[0])
        raise InputFileError(path, f"face index out of range: triangle {row} is {faces[row].tolist()} but the "
                                   f"file has {n} vertices (0-based indices 0..{n - 1})")
    return points, faces


def _file_unit(path: Path, points: np.ndarray, unit: str) -> str:
    if unit != "auto":
        return unit
    extent = float(np.max(np.ptp(points, axis=0)))
    if extent > MM_ABOVE:
        return "mm"
    if extent < M_BELOW:
        return "m"
    raise UnitError(path, f"ambiguous unit: the largest bounding-box extent is {extent:.4g}, which is neither "
                          f"a bone in mm (> {MM_ABOVE:g}) nor in m (< {M_BELOW:g}); pass unit='mm' or unit='m'")


def _natural_key(name: str) -> list:
    """Sort key that orders embedded numbers by value (``slice2`` before ``slice10``)."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def _text(path: Path) -> str:
    data = path.read_bytes()
    if b"\x00" in data[:8192]:
        raise InputFileError(path, f"binary content where a text {_KINDS[path.suffix.lower()]} file was expected")
    return data.decode("utf-8-sig", errors="replace")


def _fan(conn: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Triangles (T, 3) of polygons stored back to back in ``conn`` (``counts`` vertices each), split as fans."""
    counts = np.asarray(counts, dtype=np.int64)
    starts = np.cumsum(counts) - counts
    n_tri = np.maximum(counts - 2, 0)
    first = np.repeat(starts, n_tri)
    step = np.arange(n_tri.sum()) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri) + 1   # 1 .. count-2 per polygon
    return np.stack([conn[first], conn[first + step], conn[first + step + 1]], axis=1).astype(np.int64)


def _strips(conn: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Triangles (T, 3) of triangle strips stored back to back in ``conn``, with consistent orientation."""
    counts = np.asarray(counts, dtype=np.int64)
    starts = np.cumsum(counts) - counts
    n_tri = np.maximum(counts - 2, 0)
    step = np.arange(n_tri.sum()) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri)    # 0 .. count-3 per strip
    at = np.repeat(starts, n_tri) + step
    odd = step % 2 == 1                       # every second triangle of a strip is wound the other way
    a = np.where(odd, conn[at + 1], conn[at])
    b = np.where(odd, conn[at], conn[at + 1])
    return np.stack([a, b, conn[at + 2]], axis=1).astype(np.int64)


def _read_npz_surface(path: Path):
    with _open_npz(path) as archive:
        keys = list(archive.files)
        if "points" not in keys:
            hint = "; it looks like an image stack (read it with read_image_stack)" if "image" in keys else ""
            raise InputFileError(path, f"no 'points' array in the archive (arrays: {', '.join(keys) or 'none'})"
                                       f"{hint}")
        points = archive["points"]
        faces = archive["faces"] if "faces" in keys else None
    return points, faces


def _open_npz(path: Path):
    with open(path, "rb") as handle:
        magic = handle.read(4)
    if magic not in (b"PK\x03\x04", b"PK\x05\x06"):
        raise InputFileError(path, "not a NumPy .npz archive (no zip signature)")
    return load_npz(path)


# VTK XML DataArray types.
_VTK_TYPES = {"Int8": "i1", "UInt8": "u1", "Int16": "i2", "UInt16": "u2", "Int32": "i4", "UInt32": "u4",
              "Int64": "i8", "UInt64": "u8", "Float32": "f4", "Float64": "f8"}


def _b64_chars(n_bytes: int) -> int:
    return -(-n_bytes // 3) * 4


def _vtk_array(path: Path, element, root) -> np.ndarray:
    """The values of one ``<DataArray>`` as a flat array (float64 or int64)."""
    type_name = element.get("type", "Float32")
    if type_name not in _VTK_TYPES:
        raise InputFileError(path, f"DataArray of unsupported type {type_name!r}")
    kind = np.float64 if type_name.startswith("Float") else np.int64
    fmt = element.get("format", "ascii")
    if fmt == "ascii":       # parsed as printed, not re-rounded to a declared Float32
        return np.array((element.text or "").split(), dtype=kind)
    if fmt != "binary":
        raise InputFileError(path, f"DataArray format {fmt!r} is not supported (only 'ascii' and inline base64 "
                                   "'binary')")
    order = ">" if root.get("byte_order", "LittleEndian") == "BigEndian" else "<"
    header_name = root.get("header_type", "UInt32")
    if header_name not in ("UInt32", "UInt64"):
        raise InputFileError(path, f"unsupported header_type {header_name!r}")
    header = np.dtype(_VTK_TYPES[header_name]).newbyteorder(order)
    dtype = np.dtype(_VTK_TYPES[type_name]).newbyteorder(order)
    text = "".join((element.text or "").split()).encode("ascii")
    hs = header.itemsize
    compressor = root.get("compressor")
    if not compressor:
        # VTK encodes the byte-count header and the data as one base64 stream; some writers encode the header
        # on its own, recognisable by the padding that ends its base64 chunk.
        n_head = _b64_chars(hs)
        if len(text) < n_head:
            raise InputFileError(path, "binary DataArray shorter than its header")
        n_bytes = int(np.frombuffer(base64.b64decode(text[:n_head])[:hs], header)[0])
        if text[n_head - 1:n_head] == b"=" and len(text) > n_head:
            raw = base64.b64decode(text[n_head:])
        else:
            raw = base64.b64decode(text)[hs:]
    elif compressor == "vtkZLibDataCompressor":
        # Header [n_blocks, block size, last block size, compressed sizes...] is its own base64 stream.
        n_blocks = int(np.frombuffer(base64.b64decode(text[:_b64_chars(hs)])[:hs], header)[0])
        n_head = _b64_chars(hs * (3 + n_blocks))
        if n_head > len(text):
            raise InputFileError(path, "binary DataArray shorter than its compression header")
        head = np.frombuffer(base64.b64decode(text[:n_head])[:hs * (3 + n_blocks)], header).astype(np.int64)
        inflated = int(max(n_blocks - 1, 0) * head[1] + head[2]) if n_blocks else 0
        check_size(path, inflated, "a decompressed DataArray")
        blob = base64.b64decode(text[n_head:])
        ends = np.cumsum(head[3:])
        if n_blocks and ends[-1] > len(blob):
            raise InputFileError(path, "compressed DataArray shorter than its header announces")
        starts = ends - head[3:]                                  # a few 32 kB blocks: a loop is fine
        # each block inflates to at most the block size its header states: a zip bomb stops there
        raw = b"".join(zlib.decompressobj().decompress(blob[s:e], int(head[1])) for s, e in
                       zip(starts, ends, strict=True))
        n_bytes = len(raw)
        if n_bytes != inflated:
            raise InputFileError(path, f"compressed DataArray inflates to {n_bytes} bytes, its header announces "
                                       f"{inflated}")
    else:
        raise InputFileError(path, f"unsupported compressor {compressor!r} (only vtkZLibDataCompressor)")
    if len(raw) < n_bytes or n_bytes % dtype.itemsize:
        raise InputFileError(path, f"binary DataArray holds {len(raw)} bytes, its header announces {n_bytes}")
    return np.frombuffer(raw[:n_bytes], dtype).astype(kind)


def _read_vtp(path: Path):
    root = ET.parse(path).getroot()
    if root.tag != "VTKFile" or root.get("type") != "PolyData":
        raise InputFileError(path, f"not a VTK PolyData file (root element <{root.tag}> of type "
                                   f"{root.get('type')!r})")
    pieces = root.findall("PolyData/Piece")
    if not pieces:
        raise InputFileError(path, "no <Piece> in <PolyData>")
    all_points, all_faces, n_before = [], [], 0
    for piece in pieces:
        element = piece.find("Points/DataArray")
        if element is None:
            raise InputFileError(path, "a <Piece> without <Points>")
        if element.get("NumberOfComponents", "3") != "3":
            raise InputFileError(path, "Points DataArray does not have 3 components")
        values = _vtk_array(path, element, root)
        if values.size % 3:
            raise InputFileError(path, f"Points DataArray holds {values.size} values, not a multiple of 3")
        points = values.reshape(-1, 3)
        declared = piece.get("NumberOfPoints")
        if declared is not None and int(declared) != len(points):
            raise InputFileError(path, f"Piece declares {declared} points but holds {len(points)}")
        for cell_kind, split in (("Polys", _fan), ("Strips", _strips)):
            cells = piece.find(cell_kind)
            if cells is None:
                continue
            arrays = {a.get("Name"): a for a in cells.findall("DataArray")}
            if "connectivity" not in arrays or "offsets" not in arrays:
                raise InputFileError(path, f"<{cell_kind}> without 'connectivity' and 'offsets' arrays")
            conn = _vtk_array(path, arrays["connectivity"], root)
            offsets = _vtk_array(path, arrays["offsets"], root)
            counts = np.diff(offsets, prepend=0)
            if (offsets[-1] if offsets.size else 0) != conn.size or (counts.size and counts.min() < 0):
                raise InputFileError(path, f"<{cell_kind}> offsets do not match its connectivity "
                                           f"({conn.size} indices)")
            if counts.size and counts.min() < 3:
                raise InputFileError(path, f"<{cell_kind}> cell {int(np.argmin(counts))} has fewer than 3 vertices")
            if conn.size and (conn.min() < 0 or conn.max() >= len(points)):
                bad = int(conn[(conn < 0) | (conn >= len(points))][0])
                raise InputFileError(path, f"face index out of range: <{cell_kind}> refers to point {bad} but the "
                                           f"piece has {len(points)} points (0-based)")
            all_faces.append(split(conn, counts) + n_before)
        all_points.append(points)
        n_before += len(points)
    faces = np.concatenate(all_faces) if all_faces else None
    return np.concatenate(all_points), faces


_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])
_STL_VERTEX = re.compile(rb"vertex\s+(\S+)\s+(\S+)\s+(\S+)", re.IGNORECASE)


def _read_stl(path: Path):
    data = path.read_bytes()
    if len(data) >= 84:
        n = struct.unpack_from("<I", data, 80)[0]
        if len(data) == 84 + 50 * n:          # binary files may also begin with "solid": trust the size first
            corners = np.frombuffer(data, _STL_RECORD, count=n, offset=84)["corners"].reshape(-1, 3)
            return _merge_corners(path, corners.astype(np.float64))
    found = _STL_VERTEX.findall(data) if data.lstrip()[:5].lower() == b"solid" else []
    if found:
        if len(found) % 3:
            raise InputFileError(path, f"ASCII STL with {len(found)} vertices, not 3 per facet")
        return _merge_corners(path, np.array(found, dtype=np.float64))
    expected = f" (its header announces {n} triangles = {84 + 50 * n} bytes)" if len(data) >= 84 else ""
    raise InputFileError(path, f"not an STL file: no ASCII 'solid ... vertex x y z' text, and {len(data)} bytes "
                               f"do not make a binary STL{expected}")


def _merge_corners(path: Path, corners: np.ndarray):
    """Vertices and triangles from STL's three corners per triangle: equal corners become one vertex."""
    if not np.isfinite(corners).all():
        bad = int(np.flatnonzero(~np.isfinite(corners).all(axis=1))[0])
        raise InputFileError(path, f"non-finite coordinates (triangle {bad // 3}, corner {bad % 3})")
    scale = float(np.abs(corners).max()) or 1.0
    # Rounding on a grid of 1e-9 of the size merges corners that differ only by printing/parsing noise.
    key = np.round(corners / scale * 1e9)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return corners[first], inverse.reshape(-1, 3)


_OBJ_VERTEX = re.compile(r"^[ \t]*v[ \t]+(\S+)[ \t]+(\S+)[ \t]+(\S+)", re.MULTILINE)
_OBJ_FACE = re.compile(r"^[ \t]*f[ \t]+([^\r\n#]*)", re.MULTILINE)


def _read_obj(path: Path):
    text = _text(path)
    found = _OBJ_VERTEX.findall(text)
    if not found:
        raise InputFileError(path, "no vertex lines ('v x y z')")
    points = np.array(found, dtype=np.float64)
    face_lines = _OBJ_FACE.findall(text)
    if not face_lines:
        return points, None
    # "v", "v/vt", "v//vn", "v/vt/vn": the vertex index is the part before the first slash.
    index = np.array(re.sub(r"/\S*", "", " ".join(face_lines)).split(), dtype=np.int64)
    counts = np.fromiter((len(line.split()) for line in face_lines), np.int64, len(face_lines))
    if counts.min() < 3:
        raise InputFileError(path, f"face {int(np.argmin(counts)) + 1} has fewer than 3 vertices")
    if (index == 0).any():
        raise InputFileError(path, "face index 0 (OBJ indices start at 1)")
    negative = index < 0
    if negative.any():
        # A negative index counts back from the last vertex defined before that face's line.
        v_at = np.array([m.start() for m in _OBJ_VERTEX.finditer(text)])
        f_at = np.array([m.start() for m in _OBJ_FACE.finditer(text)])
        before = np.repeat(np.searchsorted(v_at, f_at), counts)
        zero_based = np.where(negative, before + index, index - 1)
    else:
        zero_based = index - 1
    bad = (zero_based < 0) | (zero_based >= len(points))
    if bad.any():
        face = int(np.searchsorted(np.cumsum(counts), np.flatnonzero(bad)[0], side="right"))
        raise InputFileError(path, f"face index out of range: face {face + 1} refers to vertex "
                                   f"{int(index[bad][0])} but the file defines {len(points)} vertices")
    return points, _fan(zero_based, counts)


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def _read_ply(path: Path):
    data = path.read_bytes()
    if not data.startswith(b"ply"):
        raise InputFileError(path, "not a PLY file (does not start with 'ply')")
    end = data.find(b"end_header")
    if end < 0:
        raise InputFileError(path, "PLY header without 'end_header'")
    newline = data.find(b"\n", end)
    body = len(data) if newline < 0 else newline + 1
    fmt, elements = None, []              # elements: [name, count, [(property, type or ("list", n, item))]]
    for line in data[:end].decode("latin-1").splitlines()[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements and len(words) == 5 and words[1] == "list":
            elements[-1][2].append((words[4], ("list", _ply_type(path, words[2]), _ply_type(path, words[3]))))
        elif words[0] == "property" and elements and len(words) == 3:
            elements[-1][2].append((words[2], _ply_type(path, words[1])))
        else:
            raise InputFileError(path, f"malformed PLY header line {line.strip()!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputFileError(path, f"unsupported PLY format {fmt!r}")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise InputFileError(path, "PLY header declares no 'vertex' element")
    if fmt == "ascii":
        vertices, conn, counts = _ply_ascii(path, data[body:].decode("latin-1"), elements)
    else:
        vertices, conn, counts = _ply_binary(path, data, body, elements, "<" if "little" in fmt else ">")
    faces = _fan(conn, counts) if counts is not None and counts.size else None
    return vertices, faces


def _ply_type(path: Path, name: str) -> str:
    if name not in _PLY_TYPES:
        raise InputFileError(path, f"unknown PLY property type {name!r}")
    return _PLY_TYPES[name]


def _ply_xyz(path: Path, properties) -> list[int]:
    names = [p[0] for p in properties]
    if any(isinstance(p[1], tuple) for p in properties):
        raise InputFileError(path, "PLY vertex element with a list property is not supported")
    if not {"x", "y", "z"} <= set(names):
        raise InputFileError(path, f"PLY vertex element without x, y, z properties ({', '.join(names)})")
    return [names.index(c) for c in "xyz"]


def _ply_face_list(path: Path, properties):
    """(count type, index type, scalar properties after the list) of a face element."""
    first = properties[0] if properties else None
    if first is None or not isinstance(first[1], tuple) or first[0] not in ("vertex_indices", "vertex_index"):
        raise InputFileError(path, "PLY face element must start with 'property list ... vertex_indices'")
    if any(isinstance(p[1], tuple) for p in properties[1:]):
        raise InputFileError(path, "PLY face element with several list properties is not supported")
    return first[1][1], first[1][2], properties[1:]


def _ply_ascii(path: Path, text: str, elements):
    lines = re.split(r"\s*\n\s*", text.strip()) if text.strip() else []
    at, vertices, conn, counts = 0, None, None, None
    for name, count, properties in elements:
        block = lines[at:at + count]
        if len(block) < count:
            raise InputFileError(path, f"PLY file ends inside the {name!r} element ({len(block)} of {count} lines)")
        at += count
        if name == "vertex":
            columns = _ply_xyz(path, properties)
            values = np.array(" ".join(block).split(), dtype=np.float64)
            if values.size != count * len(properties):
                raise InputFileError(path, f"PLY vertex lines do not hold {len(properties)} values each")
            vertices = values.reshape(count, len(properties))[:, columns]
        elif name == "face" and count:
            _ply_face_list(path, properties)
            n_extra = len(properties) - 1
            values = np.array(" ".join(block).split(), dtype=np.float64)
            k = int(values[0])
            stride = 1 + k + n_extra
            if values.size == count * stride and (values[::stride] == k).all():     # all faces with k vertices
                conn = values.reshape(count, stride)[:, 1:1 + k].ravel().astype(np.int64)
                counts = np.full(count, k, dtype=np.int64)
            else:                                                                   # mixed polygons: per line
                rows = [line.split() for line in block]
                counts = np.array([int(row[0]) for row in rows], dtype=np.int64)
                conn = np.array([v for row, c in zip(rows, counts, strict=True) for v in row[1:1 + c]], dtype=np.int64)
            if counts.min() < 3:
                raise InputFileError(path, f"PLY face {int(np.argmin(counts))} has fewer than 3 vertices")
    return vertices, conn, counts


def _ply_binary(path: Path, data: bytes, at: int, elements, order: str):
    vertices, conn, counts = None, None, None
    want_faces = any(e[0] == "face" for e in elements)
    for name, count, properties in elements:
        if vertices is not None and (conn is not None or not want_faces):
            break                                             # later elements (edges, materials) are not needed
        if name == "face":
            count_type, index_type, extra = _ply_face_list(path, properties)
            ct, it = np.dtype(order + count_type), np.dtype(order + index_type)
            extra_dtype = [(p[0], order + p[1]) for p in extra]
            if count == 0:
                conn, counts = np.zeros(0, np.int64), np.zeros(0, np.int64)
                continue
            if at + ct.itemsize > len(data):
                raise InputFileError(path, "PLY file ends before its face element")
            k = int(np.frombuffer(data, ct, 1, at)[0])
            record = np.dtype([("n", ct), ("i", it, (k,)), *extra_dtype])
            if at + count * record.itemsize <= len(data):
                faces = np.frombuffer(data, record, count, at)
                if (faces["n"] == k).all():                   # all faces with k vertices: one vectorised read
                    conn, counts = faces["i"].ravel().astype(np.int64), np.full(count, k, np.int64)
                    at += count * record.itemsize
                    continue
            # Mixed polygon sizes: each face's length decides where the next begins, so walk them one by one.
            extra_size = np.dtype(extra_dtype).itemsize if extra_dtype else 0
            counts = np.empty(count, np.int64)
            pieces = []
            for f in range(count):
                if at + ct.itemsize > len(data):
                    raise InputFileError(path, f"PLY file ends inside the 'face' element (face {f} of {count})")
                counts[f] = c = int(np.frombuffer(data, ct, 1, at)[0])
                if at + ct.itemsize + c * it.itemsize > len(data):
                    raise InputFileError(path, f"PLY file ends inside the 'face' element (face {f} of {count})")
                pieces.append(np.frombuffer(data, it, c, at + ct.itemsize))
                at += ct.itemsize + c * it.itemsize + extra_size
            conn = np.concatenate(pieces).astype(np.int64)
        else:
            if any(isinstance(p[1], tuple) for p in properties):
                raise InputFileError(path, f"binary PLY element {name!r} with list properties is not supported")
            record = np.dtype([(p[0], order + p[1]) for p in properties])
            if at + count * record.itemsize > len(data):
                raise InputFileError(path, f"PLY file ends inside the {name!r} element")
            values = np.frombuffer(data, record, count, at)
            at += count * record.itemsize
            if name == "vertex":
                _ply_xyz(path, properties)
                vertices = np.stack([values[c].astype(np.float64) for c in "xyz"], axis=1)
    if counts is not None and counts.size and counts.min() < 3:
        raise InputFileError(path, f"PLY face {int(np.argmin(counts))} has fewer than 3 vertices")
    return vertices, conn, counts


def _read_point_cloud(path: Path):
    text = _text(path)
    lines = text.splitlines()
    start = None
    for i, line in enumerate(lines[:1000]):       # header lines (column names, a point count) come first
        fields = [f for f in re.split(r"[\s,;]+", line.strip()) if f]
        if len(fields) >= 3 and not line.lstrip().startswith("#") and all(map(_is_number, fields[:3])):
            start = i
            break
    if start is None:
        raise InputFileError(path, "no line with three numbers (x y z) found")
    first = lines[start]
    delimiter = "," if "," in first else ";" if ";" in first else None
    try:
        points = np.loadtxt(lines[start:], delimiter=delimiter, usecols=(0, 1, 2), comments="#", ndmin=2,
                            dtype=np.float64)
    except ValueError:
        # loadtxt counts data rows only; find the offending line of the file for the message
        for number, line in enumerate(lines[start:], start + 1):
            fields = line.split("#")[0].split(delimiter)
            if line.split("#")[0].strip() and not (len(fields) >= 3 and all(map(_is_number, fields[:3]))):
                raise InputFileError(path, f"line {number} does not start with three numbers: "
                                           f"{line.strip()[:60]!r}") from None
        raise
    return points, None


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


_SURFACE_READERS = {".npz": _read_npz_surface, ".vtp": _read_vtp, ".stl": _read_stl, ".obj": _read_obj,
                    ".ply": _read_ply, ".xyz": _read_point_cloud, ".txt": _read_point_cloud,
                    ".csv": _read_point_cloud, ".pts": _read_point_cloud}


# ----------------------------------------------------------------------------------------------- image stacks

def read_image_stack(path: str | Path, spacing=None, origin=None) -> ImageStack:
    """Read a voxel image stack.

    Parameters
    ----------
    path : path-like
        * ``.npz`` with arrays ``image`` (Z, Y, X), ``spacing`` (dx, dy, dz) and ``origin`` (centre of voxel
          (0, 0, 0)), both in metres: the layout of :func:`mobilebody.synthetic.mri.write_phantom`;
        * ``.npy`` holding a 3-D array (``spacing`` is then required);
        * a folder of 2-D slice images (``.png``, ``.tif``, ``.tiff``, ``.bmp``, ``.pgm``), one per slice in
          natural order of their names (``slice2`` before ``slice10``), all of one size and type.  Colour slices
          are converted to grey with ``cv2.cvtColor`` (a grey image saved as RGB keeps its values exactly).  If
          the names carry a running number, a gap in it is an error naming the missing slice.  Geometry comes
          from an optional ``stack.json`` in the folder: ``{"spacing_mm": [dx, dy, dz], "origin_mm": [x, y, z]}``
          (millimetres; ``origin_mm`` optional).
    spacing : 3 floats, optional
        Voxel size (dx, dy, dz) in **metres**; overrides the file's.
    origin : 3 floats, optional
        Centre of voxel (0, 0, 0) in metres; overrides the file's (default (0, 0, 0)).

    Returns
    -------
    ImageStack
        The image as stored (integer or float), spacing and origin in metres.
    """
    path = Path(path)
    if not path.exists():
        raise InputFileError(path, "file or folder not found")
    hint = "pass spacing=(dx, dy, dz) in metres"
    if path.is_dir():
        files = _slice_files(path)
        file_spacing, file_origin = _read_stack_json(path / "stack.json")
        if spacing is None and file_spacing is None:      # say so before reading hundreds of slices
            raise InputFileError(path, f"no voxel spacing: {hint} or write a stack.json with "
                                       "\"spacing_mm\": [dx, dy, dz] into the folder")
        image = _read_slices(files)
    else:
        suffix = path.suffix.lower()
        if suffix not in (".npz", ".npy"):
            raise InputFileError(path, f"unknown image stack type {suffix or '(no suffix)'!r} (expected .npz, "
                                       ".npy or a folder of slice images)")
        with _file_errors(path, f"cannot read as a NumPy {suffix} file"):
            image, file_spacing, file_origin = _read_image_npz(path) if suffix == ".npz" else _read_npy(path)
    if spacing is not None:
        file_spacing = _three(path, spacing, "spacing argument")
    if file_spacing is None:
        raise InputFileError(path, f"no voxel spacing: {hint}")
    low, high = _SPACING_RANGE
    if not (file_spacing > 0).all() or file_spacing.min() < low or file_spacing.max() > high:
        raise UnitError(path, f"voxel spacing {(file_spacing / MM).round(6).tolist()} mm is outside "
                              f"{low / MM:g}-{high / MM:g} mm: spacing is given in the wrong unit? (arguments "
                              "and .npz hold metres, stack.json millimetres)")
    if origin is not None:
        file_origin = _three(path, origin, "origin argument")
    if file_origin is None:
        file_origin = np.zeros(3)
    return ImageStack(image=image, spacing=file_spacing, origin=file_origin, source=str(path))


def _three(path: Path, value, what: str) -> np.ndarray:
    """Three finite numbers as a float64 (3,) array, or an InputFileError naming ``what``."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        array = None
    if array is None or array.shape != (3,) or not np.isfinite(array).all():
        raise InputFileError(path, f"{what} must be three finite numbers (x, y, z), got {value!r}")
    return array


def _checked_image(path: Path, image: np.ndarray) -> np.ndarray:
    if image.dtype.kind not in "biuf":
        raise InputFileError(path, f"image is not numeric (dtype {image.dtype})")
    if image.ndim != 3 or 0 in image.shape:
        raise InputFileError(path, f"image must be a non-empty 3-D array (Z, Y, X), got shape {image.shape}")
    return image


def _read_image_npz(path: Path):
    with _open_npz(path) as archive:
        keys = list(archive.files)
        if "image" not in keys:
            raise InputFileError(path, f"no 'image' array in the archive (arrays: {', '.join(keys) or 'none'})")
        image = _checked_image(path, archive["image"])
        spacing = _three(path, archive["spacing"], "'spacing' array") if "spacing" in keys else None
        origin = _three(path, archive["origin"], "'origin' array") if "origin" in keys else None
    return image, spacing, origin


def _read_npy(path: Path):
    with open(path, "rb") as handle:
        magic = handle.read(6)
    if magic != b"\x93NUMPY":
        raise InputFileError(path, "not a NumPy .npy file (no \\x93NUMPY signature)")
    return _checked_image(path, load_npy(path)), None, None


def _cv2():
    try:
        import cv2
    except ImportError:
        raise MobileBodyError("slice images need OpenCV: pip install opencv-python-headless") from None
    return cv2


def _slice_files(folder: Path) -> list[Path]:
    """The slice images of ``folder`` in natural order of their names, checked for gaps in their numbering."""
    files = sorted((p for p in folder.iterdir() if p.suffix.lower() in SLICE_SUFFIXES and p.is_file()
                    and not p.name.startswith(".")), key=lambda p: _natural_key(p.name))
    if not files:
        raise InputFileError(folder, f"no slice images ({', '.join(SLICE_SUFFIXES)}) in the folder")
    _check_numbering(folder, files)
    return files


def _read_slices(files: list[Path]) -> np.ndarray:
    """The (Z, Y, X) image of slice files, as stored (colour converted to grey)."""
    cv2 = _cv2()
    image = None
    for k, p in enumerate(files):            # one iteration per slice; each slice is read whole by OpenCV
        try:
            plane = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        except cv2.error:
            plane = None
        if plane is None:
            raise InputFileError(p, "cannot read the slice image (missing, unreadable or corrupt)")
        if plane.ndim == 3:
            codes = {3: cv2.COLOR_BGR2GRAY, 4: cv2.COLOR_BGRA2GRAY}
            if plane.shape[2] not in codes:
                raise InputFileError(p, f"slice image with {plane.shape[2]} channels (expected grey or colour)")
            plane = cv2.cvtColor(plane, codes[plane.shape[2]])
        if image is None:
            image = np.empty((len(files), *plane.shape), dtype=plane.dtype)
        elif plane.shape != image.shape[1:] or plane.dtype != image.dtype:
            raise InputFileError(p, f"slice is {plane.shape[1]}x{plane.shape[0]} {plane.dtype} but "
                                    f"{files[0].name} is {image.shape[2]}x{image.shape[1]} {image.dtype} "
                                    "(width x height): all slices must match")
        image[k] = plane
    return image


def _check_numbering(folder: Path, files: list[Path]) -> None:
    """If the slice names carry a running number with a common step, a jump in it means a missing slice."""
    matches = [re.match(r"^(.*?)(\d+)(\D*)$", p.name) for p in files]
    if len(files) < 2 or not all(matches) or len({(m.group(1), m.group(3).lower()) for m in matches}) != 1:
        return                                # names without one common numbering pattern: nothing to check
    numbers = np.array([int(m.group(2)) for m in matches])
    steps = np.diff(numbers)
    step = int(steps.min())
    if step == 0:
        i = int(np.argmin(steps))
        raise InputFileError(folder / files[i + 1].name, f"slice number {numbers[i]} appears twice "
                                                         f"({files[i].name} and {files[i + 1].name})")
    if (steps != step).any():
        i = int(np.flatnonzero(steps != step)[0])
        m = matches[i]
        width = len(m.group(2)) if m.group(2).startswith("0") else 0
        missing = f"{m.group(1)}{numbers[i] + step:0{width}d}{m.group(3)}"
        raise InputFileError(folder / missing, f"slice missing: the numbering jumps from {files[i].name} to "
                                               f"{files[i + 1].name} (step {step})")


def _read_stack_json(path: Path):
    """(spacing, origin) in metres from a slice folder's ``stack.json`` (mm); Nones where absent."""
    if not path.exists():
        return None, None
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror or exc}") from None
    except (ValueError, UnicodeError) as exc:
        raise InputFileError(path, f"not valid JSON: {_one_line(exc)}") from None
    if not isinstance(meta, dict):
        raise InputFileError(path, "expected a JSON object with 'spacing_mm' (and optional 'origin_mm')")
    if "spacing_mm" not in meta:
        unitless = [k for k in ("spacing", "origin") if k in meta]
        what = f" ('{unitless[0]}' has no unit: use '{unitless[0]}_mm', in millimetres)" if unitless else ""
        raise InputFileError(path, f"no 'spacing_mm' entry{what}")
    if "origin" in meta and "origin_mm" not in meta:
        raise InputFileError(path, "'origin' has no unit: use 'origin_mm', in millimetres")
    spacing = _three(path, meta["spacing_mm"], "'spacing_mm'") * MM
    origin = _three(path, meta["origin_mm"], "'origin_mm'") * MM if "origin_mm" in meta else None
    return spacing, origin


def write_slice_folder(stack: ImageStack, folder: str | Path) -> Path:
    """Write ``stack`` as 16-bit PNG slices ``slice_0000.png``, ... plus ``stack.json`` (mm) into ``folder``.

    Each file is written atomically.  The image values must be integers in 0..65535 (any dtype); the folder
    must not hold other slice images, which :func:`read_image_stack` would mix in.  Returns the folder.
    """
    cv2 = _cv2()
    folder = Path(folder)
    image = np.asarray(stack.image)
    if image.ndim != 3 or 0 in image.shape:
        raise MobileBodyError(f"{folder}: cannot write slices of an image of shape {image.shape} (need Z, Y, X)")
    if image.dtype == np.bool_:
        image = image.astype(np.uint8)
    if image.dtype != np.uint16:
        if image.dtype.kind not in "iuf":
            raise MobileBodyError(f"{folder}: cannot write a {image.dtype} image as 16-bit PNG slices")
        valid = np.isfinite(image) & (image >= 0) & (image <= 65535) & (np.round(image) == image)
        if not valid.all():
            raise MobileBodyError(f"{folder}: 16-bit PNG slices need integer values in 0..65535 (image holds "
                                  f"{image.min()}..{image.max()})")
        image = image.astype(np.uint16)
    if folder.exists() and not folder.is_dir():
        raise OutputPathError(f"{folder}: exists and is not a folder")
    width = max(4, len(str(image.shape[0] - 1)))
    names = [f"slice_{k:0{width}d}.png" for k in range(image.shape[0])]
    if folder.is_dir():
        stale = sorted(p.name for p in folder.iterdir() if p.suffix.lower() in SLICE_SUFFIXES
                       and not p.name.startswith(".") and p.name not in set(names))
        if stale:
            raise OutputPathError(f"{folder}: already holds other slice images ({', '.join(stale[:3])}"
                                  f"{', ...' if len(stale) > 3 else ''}); write into an empty folder")
    for k, name in enumerate(names):
        with atomic_output(folder / name) as temporary:     # the temporary name keeps the .png suffix cv2 needs
            try:
                written = cv2.imwrite(str(temporary), np.ascontiguousarray(image[k]))
            except cv2.error as exc:
                raise OutputPathError(f"{folder / name}: cannot write PNG ({_one_line(exc)})") from None
            if not written:
                raise OutputPathError(f"{folder / name}: cannot write PNG")
    meta = {"spacing_mm": (stack.spacing / MM).tolist(), "origin_mm": (stack.origin / MM).tolist()}
    with atomic_output(folder / "stack.json") as temporary:      # written last: a folder with it is complete
        temporary.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return folder
