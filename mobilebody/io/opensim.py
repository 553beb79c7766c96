"""OpenSim text files: marker trajectories (``.trc``), tables (``.mot``, ``.sto``) and ExternalLoads ``.xml``,
read and written.

Both keep the file's axes (OpenSim labs are usually Y up); ``.trc`` positions are converted to metres from the
``Units`` header field.  Tables are returned as stored: OpenSim's ``inDegrees=yes`` applies to the rotational
coordinates only, and which columns those are is known to the caller (the model), not to the file.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..constants import CONTACT_THRESHOLD
from ..errors import InputFileError, UnitError
from ..trial import ForcePlates, Trial
from .c3d import LENGTH_UNITS, as_missing_beyond_reach

__all__ = ["read_trc", "read_mot", "Table", "ExternalForce", "read_external_loads", "grf_force_plates", "write_trc",
           "write_mot", "write_external_loads", "opensim_axes"]


def _lines(path: Path) -> list[str]:
    if not path.exists():
        raise InputFileError(path, "file not found")
    try:
        return path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror}") from None


def _numbers(rows: list[str], width: int, path: Path, first_line: int) -> np.ndarray:
    """Parse tab/space separated numeric rows into (len(rows), width); empty fields become NaN."""
    out = np.full((len(rows), width), np.nan)
    for i, row in enumerate(rows):
        fields = row.split("\t") if "\t" in row else row.split()
        fields = [f.strip() for f in fields]
        while fields and fields[-1] == "" and len(fields) > width:
            fields.pop()
        if len(fields) > width:
            raise InputFileError(path, f"line {first_line + i}: {len(fields)} values, expected {width}")
        try:
            out[i, : len(fields)] = [float(f) if f else np.nan for f in fields]
        except ValueError as exc:
            raise InputFileError(path, f"line {first_line + i}: not a number ({exc})") from None
    return out


def read_trc(path: str | Path) -> Trial:
    """Read an OpenSim/Motion Analysis ``.trc`` marker file into a :class:`Trial` (positions in metres).

    Empty fields (and rows shorter than the header) are missing samples (NaN); ``first_frame`` is the first
    ``Frame#`` value.
    """
    path = Path(path)
    lines = _lines(path)
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise InputFileError(path, "not a TRC file (first line does not start with 'PathFileType')")
    keys = lines[1].split("\t")
    values = lines[2].split("\t")
    header = {k.strip(): v.strip() for k, v in zip(keys, values)}
    try:
        rate = float(header["DataRate"])
        n_markers = int(header["NumMarkers"])
    except (KeyError, ValueError):
        raise InputFileError(path, "TRC header lacks a numeric DataRate / NumMarkers") from None
    unit = header.get("Units", "")
    if unit.lower() not in LENGTH_UNITS:
        raise UnitError(path, f"unknown TRC Units {unit!r}; expected mm, cm or m")
    names = [n.strip() for n in lines[3].split("\t")[2:] if n.strip()]
    if len(names) != n_markers:
        raise InputFileError(path, f"header lists {len(names)} marker names, NumMarkers says {n_markers}")
    rows = [(i, line) for i, line in enumerate(lines[5:], 6) if line.strip()]
    table = _numbers([r for _, r in rows], 2 + 3 * n_markers, path, rows[0][0] if rows else 6)
    markers = table[:, 2:].reshape(len(rows), n_markers, 3) * LENGTH_UNITS[unit.lower()]
    markers = as_missing_beyond_reach(np.where(np.isfinite(markers), markers, np.nan), names, str(path))
    first = int(table[0, 0]) if len(rows) and np.isfinite(table[0, 0]) else 1
    return Trial(markers=markers, labels=tuple(names), rate=rate, first_frame=first, source=str(path))


@dataclass(frozen=True)
class Table:
    """An OpenSim ``.mot`` / ``.sto`` table.

    Attributes
    ----------
    columns : tuple of str
        Column names, ``"time"`` first.
    data : ndarray, shape (T, C)
    header : dict of str to str
        ``key=value`` lines of the header (``nRows``, ``inDegrees`` ...).
    name : str
        The first header line (e.g. ``"Inverse Dynamics Generalized Forces"``).
    """

    columns: tuple[str, ...]
    data: np.ndarray
    header: dict = field(default_factory=dict)
    name: str = ""
    source: str = ""

    @property
    def time(self) -> np.ndarray:
        return self.data[:, 0]

    @property
    def in_degrees(self) -> bool:
        return self.header.get("inDegrees", "no").strip().lower() == "yes"

    def __getitem__(self, column: str) -> np.ndarray:
        if column not in self.columns:
            raise KeyError(f"{self.source}: no column {column!r}")
        return self.data[:, self.columns.index(column)]


def read_mot(path: str | Path) -> Table:
    """Read an OpenSim ``.mot`` or ``.sto`` table (header up to ``endheader``, then names, then numbers)."""
    path = Path(path)
    lines = _lines(path)
    try:
        end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    except StopIteration:
        raise InputFileError(path, "not an OpenSim table (no 'endheader' line)") from None
    header = {}
    for line in lines[:end]:
        if "=" in line:
            key, _, value = line.strip().partition("=")
            header[key.strip()] = value.strip()
    if end + 1 >= len(lines):
        raise InputFileError(path, "no column names after 'endheader'")
    names_line = lines[end + 1]
    columns = tuple(n.strip() for n in (names_line.split("\t") if "\t" in names_line else names_line.split())
                    if n.strip())
    rows = [line for line in lines[end + 2:] if line.strip()]
    data = _numbers(rows, len(columns), path, end + 3)
    return Table(columns, data, header, lines[0].strip() if end > 0 else "", str(path))


@dataclass(frozen=True)
class ExternalForce:
    """One ``<ExternalForce>`` of an OpenSim ExternalLoads file: the body and the column prefixes of its force,
    point and torque (``ground_force_v`` → ``ground_force_vx``, ``…vy``, ``…vz``)."""

    name: str
    body: str
    force: str
    point: str
    torque: str


def read_external_loads(path: str | Path) -> tuple[tuple[ExternalForce, ...], Path | None]:
    """The external forces of an OpenSim ExternalLoads ``.xml`` and its data file (beside it), if it names one."""
    import xml.etree.ElementTree as ET

    path = Path(path)
    raw = _read_bytes(path)
    if b"<!DOCTYPE" in raw or b"<!ENTITY" in raw:
        raise InputFileError(path, "XML with a document type or entities is refused (an ExternalLoads file has none)")
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as exc:
        raise InputFileError(path, f"not readable XML ({exc})") from None
    forces = []
    for element in root.iter("ExternalForce"):
        def text(tag: str) -> str:
            found = element.find(tag)
            return (found.text or "").strip() if found is not None else ""

        if text("isDisabled").lower() == "true":
            continue
        if text("force_expressed_in_body") not in ("", "ground") or text("point_expressed_in_body") not in ("",
                                                                                                         "ground"):
            raise InputFileError(path, f"ExternalForce {element.get('name')!r}: only forces and points expressed "
                                       f"in ground are supported")
        forces.append(ExternalForce(element.get("name", ""), text("applied_to_body"), text("force_identifier"),
                                    text("point_identifier"), text("torque_identifier")))
    if not forces:
        raise InputFileError(path, "no enabled ExternalForce")
    datafile = root.find(".//datafile")
    name = (datafile.text or "").strip() if datafile is not None else ""
    return tuple(forces), (path.parent / name if name and name != "Unassigned" else None)


def _read_bytes(path: Path) -> bytes:
    if not path.is_file():
        raise InputFileError(path, "file not found")
    return path.read_bytes()


def _inferred_forces(table: Table) -> tuple[ExternalForce, ...]:
    """External forces from the column names alone: every ``<prefix>vx`` with ``<prefix>px`` beside it."""
    forces = []
    for column in table.columns:
        if column.endswith("_vx") or (column.endswith("vx") and "force" in column):
            prefix = column[:-2]
            point = prefix[:-1] + "p" if prefix.endswith("v") else prefix
            torque = prefix.replace("force_v", "torque_").replace("force", "torque")
            if point + "x" in table.columns:
                forces.append(ExternalForce(prefix, "", prefix, point, torque))
    return tuple(forces)


def grf_force_plates(table: Table, forces: Sequence[ExternalForce] = (), threshold: float = CONTACT_THRESHOLD):
    """The ground reactions of an OpenSim GRF table as force plates, one per external force: force, centre of
    pressure and free torque in the file's lab frame; the plate's surface through the median centre of pressure,
    normal to the mean reaction.  Returns the plates and their sampling rate (Hz)."""
    forces = tuple(forces) or _inferred_forces(table)
    if not forces:
        raise InputFileError(table.source, "no ground-reaction columns (…force_vx, …force_px) in the table")
    time = table.time
    if time.size < 2 or not time[-1] > time[0]:
        raise InputFileError(table.source, "a GRF table needs at least two increasing times")
    rate = (time.size - 1) / (time[-1] - time[0])

    def columns(prefix: str, required: bool = True) -> np.ndarray:
        names = [prefix + axis for axis in "xyz"]
        if not all(n in table.columns for n in names):
            if required:
                raise InputFileError(table.source, f"no columns {', '.join(names)}")
            return np.zeros((time.size, 3))
        return np.column_stack([table[n] for n in names])

    force = np.stack([columns(f.force) for f in forces], axis=1)                        # (Ts, P, 3)
    cop = np.stack([columns(f.point) for f in forces], axis=1)
    torque = np.stack([columns(f.torque, required=False) for f in forces], axis=1)
    magnitude = np.linalg.norm(force, axis=2)
    loaded = magnitude > threshold
    mean = np.nanmean(force[loaded], axis=0) if loaded.any() else np.array([0.0, 0.0, 1.0])
    up = np.zeros(3)
    up[int(np.argmax(np.abs(mean)))] = np.sign(mean[int(np.argmax(np.abs(mean)))]) or 1.0
    x = np.roll(up, 1) if up[0] == 0 else np.array([0.0, 1.0, 0.0])
    rotation = np.column_stack([x, np.cross(up, x), up])                                 # plate axes, z up
    P = len(forces)
    centre = np.array([np.nanmedian(cop[loaded[:, p], p], axis=0) if loaded[:, p].any() else np.zeros(3)
                       for p in range(P)])
    cop = np.where(loaded[..., None], cop, np.nan)
    moment = np.cross(np.nan_to_num(cop) - centre[None], force) + torque               # about the centre
    corners = centre[:, None] + 0.5 * np.stack([x + rotation[:, 1], -x + rotation[:, 1], -x - rotation[:, 1],
                                                x - rotation[:, 1]])[None]
    plates = ForcePlates(force, moment, cop, np.where(loaded[..., None], torque, np.nan), corners, centre,
                         np.repeat(rotation[None], P, axis=0), np.zeros((P, 3)), (0,) * P, rate, threshold)
    return plates, rate


# ------------------------------------------------------------------------------------------------------- writers
def opensim_axes(forward: np.ndarray) -> np.ndarray:
    """``R_opensim_lab`` of a +Z-up lab: OpenSim's X along the walking direction ``forward`` (horizontal part, lab
    axes), Y up, Z to the subject's right (OpenSim's convention for gait models)."""
    x = np.array([forward[0], forward[1], 0.0], dtype=float)
    if not np.linalg.norm(x) > 0:
        raise ValueError("the walking direction has no horizontal component")
    x /= np.linalg.norm(x)
    y = np.array([0.0, 0.0, 1.0])
    return np.stack([x, y, np.cross(x, y)])


def _number(x: float) -> str:
    return "" if not np.isfinite(x) else f"{x:.10g}"


def write_trc(path: str | Path, labels: Sequence[str], markers: np.ndarray, rate: float, first_frame: int = 1,
              unit: str = "mm", name: str | None = None) -> None:
    """Write marker positions ``(T, N, 3)`` in metres as a ``.trc`` file in ``unit`` (mm or m); missing samples
    (NaN) are empty fields, which OpenSim's IK skips.  ``name``: the file name the header states (default the
    path's; a staged temporary file gives its final one)."""
    scale = 1.0 / LENGTH_UNITS[unit]
    T, N = markers.shape[:2]
    lines = [f"PathFileType\t4\t(X/Y/Z)\t{name or Path(path).name}",
             "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
             f"{rate:g}\t{rate:g}\t{T}\t{N}\t{unit}\t{rate:g}\t{first_frame}\t{T}",
             "Frame#\tTime\t" + "\t\t\t".join(labels),
             "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, N + 1))]
    values = markers.reshape(T, 3 * N) * scale
    for t in range(T):
        lines.append(f"{first_frame + t}\t{t / rate:.6f}\t" + "\t".join(_number(v) for v in values[t]))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_mot(path: str | Path, table: Table) -> None:
    """Write a table as an OpenSim ``.mot`` (version 1: name, header, ``endheader``, columns, tab-separated
    rows); ``inDegrees`` is taken from the table's header (default ``no``)."""
    header = {"version": "1", "nRows": str(table.data.shape[0]), "nColumns": str(len(table.columns)),
              "inDegrees": "no"} | dict(table.header)
    header["nRows"], header["nColumns"] = str(table.data.shape[0]), str(len(table.columns))
    lines = [table.name or Path(path).stem] + [f"{k}={v}" for k, v in header.items()] + ["endheader",
                                                                                          "\t".join(table.columns)]
    lines += ["\t".join(f"{v:.10g}" for v in row) for row in np.nan_to_num(table.data)]
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_external_loads(path: str | Path, forces: Sequence[ExternalForce], datafile: str) -> None:
    """Write an ExternalLoads ``.xml``: each force and its point expressed in ground, read from ``datafile``
    (a path relative to the ``.xml``)."""
    import xml.etree.ElementTree as ET

    root = ET.Element("OpenSimDocument", Version="40000")
    loads = ET.SubElement(root, "ExternalLoads", name="externalloads")
    objects = ET.SubElement(loads, "objects")
    for force in forces:
        element = ET.SubElement(objects, "ExternalForce", name=force.name)
        for tag, text in (("applied_to_body", force.body), ("force_expressed_in_body", "ground"),
                          ("point_expressed_in_body", "ground"), ("force_identifier", force.force),
                          ("point_identifier", force.point), ("torque_identifier", force.torque),
                          ("data_source_name", datafile)):
            ET.SubElement(element, tag).text = text
    ET.SubElement(loads, "groups")
    ET.SubElement(loads, "datafile").text = datafile
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)
