"""C3D reading into a :class:`~mobilebody.trial.Trial` and writing of model outputs, through ezc3d.

The one adapter between ezc3d's layout (points ``(4, N, T)``, analogs ``(1, C, Ta)``, parameters as nested
dicts) and MobileBody's time-first SI arrays is :func:`read_c3d`; :func:`write_c3d` goes the other way for the
points it adds, and leaves everything else in the file as it was.
"""

from __future__ import annotations

import re
import struct
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..constants import CONTACT_THRESHOLD
from ..errors import (
    C3DFormatError,
    DataQualityWarning,
    InputFileError,
    OutputPathError,
    TruncatedFileError,
    UnitError,
)
from ..subject import Subject
from ..trial import Event, Trial
from ._atomic import atomic_output, check_not_input
from .c3d_frames import data_layout, decode_frames, frame_count
from .c3d_parameters import check_counts, check_parameter_section
from .forceplates import decode_force_plates
from .subject import processing_angle_unit, subject_from_parameters

__all__ = ["read_c3d", "write_c3d", "write_trial", "NewPoint", "LENGTH_UNITS", "OUTPUT_GROUPS"]

#: Metres per unit of ``POINT:UNITS``.
LENGTH_UNITS = {"mm": 1e-3, "millimeter": 1e-3, "millimeters": 1e-3, "millimetre": 1e-3, "cm": 1e-2,
                "m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0}

#: a marker coordinate beyond this from the origin (m) is no measurement (a corrupt sample): read as missing
MAX_COORDINATE = 1e5


def as_missing_beyond_reach(markers: np.ndarray, labels: Sequence[str], source: str) -> np.ndarray:
    """``markers`` (T, N, 3), m, with samples farther than :data:`MAX_COORDINATE` set to NaN, and a warning that
    names each such marker and its frame count (the smoothers and models would overflow on them)."""
    with np.errstate(invalid="ignore", over="ignore"):
        beyond = (np.abs(markers) > MAX_COORDINATE).any(axis=2)
    if not beyond.any():
        return markers
    counts = beyond.sum(axis=0)
    named = ", ".join(f"{labels[j]} ({counts[j]} frames)" for j in np.flatnonzero(counts))
    warnings.warn(f"{source}: coordinates beyond {MAX_COORDINATE / 1000:g} km read as missing: {named}",
                  DataQualityWarning, stacklevel=3)
    markers = markers.copy()
    markers[beyond] = np.nan
    return markers


#: POINT parameters that list non-length outputs, and the unit parameter of each.
OUTPUT_GROUPS = {"ANGLES": "ANGLE_UNITS", "FORCES": "FORCE_UNITS", "MOMENTS": "MOMENT_UNITS",
                 "POWERS": "POWER_UNITS", "SCALARS": "SCALAR_UNITS", "REACTIONS": "REACTION_UNITS"}

#: Plug-in-Gait segment points (origin/anterior/lateral/proximal of each segment), written by Nexus and
#: Workstation; files without ``POINT:MODELED_MARKERS`` are recognised by these names.
_PIG_SEGMENT_POINT = re.compile(r"^(PEL|HED|TRX|[LR](FE|TI|FO|TO|CL|HU|RA|HN))[OALP]$")

_DEFAULT_OUTPUT_UNITS = {"ANGLES": "deg", "FORCES": "N", "MOMENTS": "Nmm", "POWERS": "W", "SCALARS": "",
                         "REACTIONS": ""}


def _read_bytes(path: Path) -> bytes:
    """The file's bytes, read in one open (the C3D checks and ezc3d both work on them)."""
    if not path.exists():
        raise InputFileError(path, "file not found")
    if not path.is_file():
        raise InputFileError(path, "not a regular file")
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror}") from None


def _load_ezc3d(path: Path, data: bytes | None = None):
    """Parse ``path`` (or its bytes ``data``, already read) with ezc3d after the checks ezc3d does not do (or
    does by crashing).  ezc3d reads only named files: the bytes go to a temporary copy, so that the input itself
    is opened once."""
    import tempfile

    import ezc3d

    data = _read_bytes(path) if data is None else data
    size = len(data)
    head = data[:512]
    if len(head) < 512:
        raise C3DFormatError(path, f"not a C3D file: {size} bytes, shorter than a C3D header (512 bytes)")
    if head[1] != 0x50 or head[0] < 1:
        raise C3DFormatError(path, "not a C3D file (header key byte is not 0x50)")
    parameter_start = (head[0] - 1) * 512
    if parameter_start + 4 > size:
        raise TruncatedFileError(path, "truncated file: it ends before the parameter section")
    check_parameter_section(data, path)
    check_counts(data, path)
    expected_size, expected_frames, frame_bytes, data_start = _expected_size(data)
    if expected_size is not None and size < expected_size:
        whole = max((size - data_start) // frame_bytes, 0) if frame_bytes else 0
        raise TruncatedFileError(path, f"truncated file: the header announces {expected_frames} frames "
                                       f"({expected_size} bytes), the file holds {size} bytes ({whole} whole frames)")
    with tempfile.TemporaryDirectory(prefix="mobilebody-") as folder:
        copy = Path(folder) / "input.c3d"
        copy.write_bytes(data)
        try:
            return ezc3d.c3d(str(copy))
        except Exception as exc:  # ezc3d raises OSError/RuntimeError with iostream messages
            message = str(exc).split(":")[0].strip() or type(exc).__name__
            raise C3DFormatError(path, f"corrupt C3D file ({message})") from None


def _expected_size(data: bytes):
    """File size the C3D header announces: (bytes, frames, bytes per frame, data offset); Nones if unknowable
    (no data block, an empty range, or a long trial whose true count the header's 16 bits cannot hold)."""
    layout = data_layout(data)
    head = data[:512]
    order = ">" if layout is not None and layout.processor == 86 else "<"
    first, last = struct.unpack(order + "2H", head[6:10])
    if layout is None or last < first or last >= 65535:
        return None, None, None, None
    frames = last - first + 1
    return layout.data_start + frames * layout.frame_bytes, frames, layout.frame_bytes, layout.data_start


def _strings(group: Mapping, name: str) -> list[str]:
    """A string parameter and its continuations (``LABELS``, ``LABELS2``, ...)."""
    out: list[str] = []
    for key in [name] + [f"{name}{i}" for i in range(2, 10)]:
        if key in group:
            value = group[key]["value"]
            out += [str(v).strip() for v in (value if isinstance(value, list) else np.ravel(value))]
        elif key != name:
            break
    return out


def _value(group: Mapping, name: str, default=None):
    if name not in group:
        return default
    return group[name]["value"]


def _decode_events(parameters: Mapping, rate: float, source: str) -> tuple[Event, ...]:
    group = parameters.get("EVENT")
    if not group or "TIMES" not in group:
        return ()
    times = np.asarray(group["TIMES"]["value"], dtype=float)
    contexts = _strings(group, "CONTEXTS")
    labels = _strings(group, "LABELS")
    used = _value(group, "USED")
    n = int(np.ravel(used)[0]) if used is not None and np.size(used) else len(labels)
    if times.size == 0 or n == 0:
        return ()
    if times.ndim == 2:
        minutes, seconds = times[0], times[1]
    else:  # flat vector of interleaved (minute, second) pairs
        if times.size % 2:
            raise C3DFormatError(source, f"EVENT:TIMES has {times.size} values, expected pairs (minute, second)")
        minutes, seconds = times[0::2], times[1::2]
    n = min(n, minutes.size, len(labels))
    events = []
    for i in range(n):
        t = 60.0 * minutes[i] + seconds[i]
        context = contexts[i] if i < len(contexts) else ""
        events.append(Event(context, labels[i], float(t), int(round(t * rate)) + 1))
    return tuple(sorted(events, key=lambda e: (e.time, e.context, e.label)))


def read_c3d(path: str | Path, *, point_unit: str | None = None, force_plates: bool = True,
             cop_threshold: float = CONTACT_THRESHOLD) -> Trial:
    """Read a C3D file into a :class:`Trial` in SI units.

    Parameters
    ----------
    path : path-like
    point_unit : str, optional
        Override ``POINT:UNITS`` (e.g. ``"mm"``) when the file's value is missing or wrong.
    force_plates : bool
        Decode the ``FORCE_PLATFORM`` group (default).  With False, plates are ignored entirely.
    cop_threshold : float, N
        Vertical force below which the centre of pressure is NaN.

    Returns
    -------
    Trial
        Markers in metres with NaN for missing samples (negative residual, or exactly (0, 0, 0) as Qualisys
        stores gaps); non-length outputs (angles, forces, moments, powers) in ``Trial.outputs`` in the file's
        units; analog channels after scale/offset; force plates in the lab frame; events; PROCESSING subject.

    Raises
    ------
    InputFileError, C3DFormatError, TruncatedFileError, UnitError, UnsupportedForcePlateError
        With the file name and the problem in the message.
    """
    path = Path(path)
    source = str(path)
    data = _read_bytes(path)
    c3d = _load_ezc3d(path, data)
    _read_long_trial(c3d, data, path)
    parameters = c3d["parameters"]
    rate, first_frame = _point_timing(c3d, path)
    unit_key = _length_unit(parameters.get("POINT", {}), point_unit, path)
    scale = LENGTH_UNITS[unit_key]
    points = _read_points(c3d, scale)
    points = points._replace(markers=as_missing_beyond_reach(points.markers, points.labels, source))
    analog, analog_rate, analog_labels, analog_units = _read_analogs(c3d)
    plates = None
    if force_plates and analog.size:
        plates = decode_force_plates(parameters.get("FORCE_PLATFORM", {}), analog, analog_rate, scale, source,
                                     cop_threshold)
    subject = _read_subject(parameters, unit_key, source)
    return Trial(markers=points.markers, labels=points.labels, rate=rate, first_frame=first_frame, analog=analog,
                 analog_labels=analog_labels, analog_units=analog_units, analog_rate=analog_rate,
                 force_plates=plates, events=_decode_events(parameters, rate, source), subject=subject,
                 outputs=points.outputs, output_units=points.output_units, modelled=points.modelled, source=source,
                 file_bytes=data)


def _read_long_trial(c3d, data: bytes, path: Path) -> None:
    """Every frame the file holds, where the header's 16-bit count is saturated (ezc3d then stops at 65535): the
    frames the parameters declare, read from the bytes into ``c3d["data"]``; a warning names both counts when the
    parameters and the file's size disagree."""
    layout = data_layout(data)
    if layout is None or not layout.frame_bytes:
        return
    read = int(np.asarray(c3d["data"]["points"]).shape[2])
    declared, held = frame_count(data, layout, c3d["parameters"])
    padding = 512 // layout.frame_bytes + 1
    if declared is not None and not 0 <= held - declared <= padding:
        warnings.warn(f"{path}: the parameters declare {declared} frames, the file's size holds {held}; reading "
                      f"{min(declared, held)}", DataQualityWarning, stacklevel=3)
    frames = min(declared, held) if declared is not None else held if layout.header_frames >= 65535 else read
    if frames <= read:
        return
    points, residuals, analogs = decode_frames(data, layout, frames, c3d["parameters"])
    c3d["data"]["points"] = points
    c3d["data"]["meta_points"] = {**c3d["data"].get("meta_points", {}), "residuals": residuals}
    if analogs.size:
        c3d["data"]["analogs"] = analogs


def _point_timing(c3d, path: Path) -> tuple[float, int]:
    """Marker frame rate (Hz) and the 1-based Vicon number of the first frame."""
    rate = float(c3d["header"]["points"]["frame_rate"])
    if not rate > 0:
        raise C3DFormatError(path, f"marker frame rate is {rate}")
    return rate, int(c3d["header"]["points"]["first_frame"]) + 1


def _length_unit(point_group: Mapping, point_unit: str | None, path: Path) -> str:
    """The key of :data:`LENGTH_UNITS` for the points: ``point_unit`` if given, else ``POINT:UNITS``."""
    unit = point_unit
    if unit is None:
        stored = _strings(point_group, "UNITS")
        unit = stored[0] if stored else ""
    unit_key = unit.strip().lower()
    if unit_key not in LENGTH_UNITS:
        raise UnitError(path, f"unknown POINT:UNITS {unit!r}; expected mm, cm or m "
                              f"(override with point_unit= / --point-unit)")
    return unit_key


def _label_prefixes(parameters: Mapping) -> tuple[list[str], bool]:
    """``SUBJECTS:LABEL_PREFIXES`` (non-empty ones) and ``SUBJECTS:USES_PREFIXES`` (False when absent)."""
    subjects = parameters.get("SUBJECTS", {})
    prefixes = [p for p in _strings(subjects, "LABEL_PREFIXES") if p]
    uses_prefixes = _value(subjects, "USES_PREFIXES")
    uses = bool(np.ravel(uses_prefixes)[0]) if uses_prefixes is not None and np.size(uses_prefixes) else False
    return prefixes, uses


class _Points(NamedTuple):
    """The points of a C3D file sorted into length-valued markers (SI) and non-length outputs (file units)."""

    markers: np.ndarray
    labels: tuple[str, ...]
    outputs: dict[str, np.ndarray]
    output_units: dict[str, str]
    modelled: frozenset[str]


def _read_points(c3d, scale: float) -> _Points:
    """All points of ``c3d``; ``scale`` is metres per ``POINT:UNITS`` length, applied to the markers only."""
    parameters = c3d["parameters"]
    point_group = parameters.get("POINT", {})
    xyz = _point_positions(c3d)
    n_points = xyz.shape[1]
    raw_labels = _strings(point_group, "LABELS")
    if len(raw_labels) < n_points:
        raw_labels += [f"POINT{i + 1}" for i in range(len(raw_labels), n_points)]
    raw_labels = raw_labels[:n_points]
    prefixes, uses_prefixes = _label_prefixes(parameters)
    labels = [_strip_prefix(name, prefixes, uses_prefixes) for name in raw_labels]

    output_kind: dict[str, str] = {}
    for group_name in OUTPUT_GROUPS:
        for name in _strings(point_group, group_name):
            output_kind[name] = group_name
    is_output = np.array([raw in output_kind or lab in output_kind for raw, lab in zip(raw_labels, labels)], bool)
    outputs, output_units = {}, {}
    for j in np.flatnonzero(is_output):
        kind = output_kind.get(raw_labels[j]) or output_kind[labels[j]]
        units = _strings(point_group, OUTPUT_GROUPS[kind])
        outputs[labels[j]] = xyz[:, j].copy()
        output_units[labels[j]] = units[0] if units else _DEFAULT_OUTPUT_UNITS[kind]
    keep = np.flatnonzero(~is_output)
    marker_labels = tuple(labels[j] for j in keep)
    modelled = _modelled_labels(point_group, marker_labels, [raw_labels[j] for j in keep])
    return _Points(xyz[:, keep] * scale, marker_labels, outputs, output_units, modelled)


def _point_positions(c3d) -> np.ndarray:
    """Point coordinates, shape (T, N, 3), in the file's units; NaN where missing (non-finite, exactly
    (0, 0, 0), or a negative residual)."""
    points = np.asarray(c3d["data"]["points"], dtype=float)            # (4, N, T)
    xyz = np.transpose(points[:3], (2, 1, 0))                           # (T, N, 3)
    residuals = c3d["data"]["meta_points"]["residuals"][0].T if "meta_points" in c3d["data"] else None
    missing = ~np.isfinite(xyz).all(axis=2) | (xyz == 0).all(axis=2)
    if residuals is not None and residuals.shape == missing.shape:
        missing |= residuals < 0
    xyz[missing] = np.nan
    return xyz


def _modelled_labels(point_group: Mapping, labels: Sequence[str], raw_labels: Sequence[str]) -> frozenset[str]:
    """Marker labels a model computed: listed in ``POINT:MODELED_MARKERS`` (with or without the subject prefix),
    or Plug-in-Gait segment points, recognised by name only when the whole O/A/L/P set is present."""
    modelled = set(_strings(point_group, "MODELED_MARKERS"))
    present = set(labels)
    segment_points = {name for name in labels if _PIG_SEGMENT_POINT.match(name)
                      and all(name[:-1] + end in present for end in "OALP")}   # RCLA alone is a marker
    return frozenset(name for name, raw in zip(labels, raw_labels)
                     if name in modelled or raw in modelled or name in segment_points)


def _read_analogs(c3d) -> tuple[np.ndarray, float, tuple[str, ...], tuple[str, ...]]:
    """Analog channels, shape (Ta, C), after ezc3d's scale/offset; their rate (Hz, 0 without channels), labels
    and units."""
    analog_group = c3d["parameters"].get("ANALOG", {})
    analogs = np.asarray(c3d["data"]["analogs"], dtype=float)
    analog = analogs[0].T if analogs.size else np.zeros((0, 0))         # (Ta, C)
    analog_rate = float(c3d["header"]["analogs"]["frame_rate"]) if analog.size else 0.0
    analog_labels = tuple(_strings(analog_group, "LABELS")[: analog.shape[1]])
    analog_units = tuple(_strings(analog_group, "UNITS")[: analog.shape[1]])
    return analog, analog_rate, analog_labels, analog_units


def _read_subject(parameters: Mapping, unit_key: str, source: str) -> Subject | None:
    """The subject measurements of the ``PROCESSING`` group in SI units; None without that group."""
    processing = parameters.get("PROCESSING")
    if not processing:
        return None
    raw = _processing_values(processing)
    software = " ".join(_strings(parameters.get("MANUFACTURER", {}), "SOFTWARE"))
    angle_unit = processing_angle_unit(software, raw, source)
    names = _strings(parameters.get("SUBJECTS", {}), "NAMES")
    return subject_from_parameters(raw, length_unit=unit_key if unit_key in ("mm", "cm", "m") else "mm",
                                   angle_unit=angle_unit, source=f"{source} (PROCESSING)",
                                   name=names[0] if names else "")


def _processing_values(processing: Mapping) -> dict[str, float]:
    """The single-number ``PROCESSING`` parameters as stored; text and multi-valued ones are not measurements."""
    raw = {}
    for key, entry in processing.items():
        if key == "__METADATA__":
            continue
        value = np.ravel(entry["value"]) if not isinstance(entry["value"], list) else entry["value"]
        if len(value) == 1:
            try:
                raw[key] = float(value[0])
            except (TypeError, ValueError):
                pass
    return raw


def _strip_prefix(name: str, prefixes: Sequence[str], uses_prefixes: bool) -> str:
    for prefix in prefixes:
        if name.startswith(prefix):
            return name[len(prefix):]
    if uses_prefixes and ":" in name:
        return name.split(":", 1)[1]
    return name


# --------------------------------------------------------------------------------------------------- writing
@dataclass(frozen=True)
class NewPoint:
    """A point to add to a C3D file.

    Attributes
    ----------
    label : str
        Label in the file, e.g. ``"LKneeAngles"`` or ``"LFEO"``.
    values : ndarray, shape (T, 3)
        In SI: metres for ``kind="marker"``, radians for ``"angle"``, N/kg for ``"force"``, N·m/kg for
        ``"moment"``, W/kg for ``"power"``; NaN where undefined.
    kind : {'marker', 'angle', 'force', 'moment', 'power', 'scalar'}
        Decides the unit conversion to Vicon's conventions (markers in ``POINT:UNITS``, angles in degrees,
        moments in N·mm/kg) and the ``POINT`` type group the label is listed in.
    description : str
    """

    label: str
    values: np.ndarray
    kind: str = "marker"
    description: str = ""


_KIND_GROUP = {"angle": "ANGLES", "force": "FORCES", "moment": "MOMENTS", "power": "POWERS", "scalar": "SCALARS",
               "marker": "MODELED_MARKERS"}
_KIND_SCALE = {"angle": 180.0 / np.pi, "force": 1.0, "moment": 1000.0, "power": 1.0, "scalar": 1.0}


def write_c3d(path: str | Path, source: str | Path | Trial, points: Sequence[NewPoint], *, replace: bool = False,
              keep_existing_as: str | None = None) -> Path:
    """Write ``source`` (a C3D file, or a :class:`Trial` read from one: its file's bytes) to ``path`` with
    ``points`` added.

    Every original point, analog channel, event and parameter is kept as it is in ``source``; the new labels
    are appended (``LABELS2``… continuation parameters are created beyond 255 points, as the C3D standard
    requires) and listed in the ``POINT`` type group of their kind.  The output is always a floating-point
    C3D (ezc3d's writer): values of integer-format inputs are kept, their ``SCALE``/``OFFSET`` parameters are
    rewritten accordingly.  The file is written to a temporary name
    next to ``path`` and renamed into place; ``source`` is never modified.

    Parameters
    ----------
    replace : bool
        Overwrite points of ``source`` that have the same label (by default that is an error, because it
        would discard data of the input).
    keep_existing_as : str, optional
        Instead, keep such an existing point under its label plus this suffix (e.g. ``"_input"``: the
        trial's own ``LKneeAngles`` become ``LKneeAngles_input``) and write the new one under the label.
    """
    if isinstance(source, Trial):
        data, source = source.file_bytes, Path(source.source)
    else:
        data, source = None, Path(source)
    path = Path(path)
    check_not_input(path, [source])
    c3d = _load_ezc3d(source, data)
    table = _point_table(c3d, source)
    for point in points:
        _add_point(table, point, source, replace, keep_existing_as)
    _store_points(c3d, table)
    _avoid_zero_analog_scale(c3d["parameters"].get("ANALOG", {}))
    _analog_parameters_as_used(c3d)
    _write_atomically(c3d, path)
    return path


@dataclass
class _PointTable:
    """The points of a C3D file being written, in the file's units, as they grow point by point.

    ``data`` (4, N, T), ``residuals`` (1, N, T) and ``masks`` (7, N, T) are ezc3d's arrays of the existing points;
    new points collect in ``new_columns``/``new_residuals`` until :func:`_store_points` appends them.  ``bare``
    holds the labels without subject prefix, as :class:`Trial` shows them.  ``groups`` maps each ``POINT`` type
    group (``ANGLES``, ``MODELED_MARKERS``, …) to the labels it lists.
    """

    point_group: Mapping
    unit: str
    n_frames: int
    data: np.ndarray
    residuals: np.ndarray
    masks: np.ndarray
    labels: list[str]
    bare: list[str]
    descriptions: list[str]
    groups: dict[str, list[str]]
    new_columns: list[np.ndarray]
    new_residuals: list[np.ndarray]

    def find(self, label: str) -> int | None:
        """Index in ``labels`` of the point called ``label`` (with or without its subject prefix), None if absent."""
        if label in self.labels:
            return self.labels.index(label)
        return self.bare.index(label) if label in self.bare else None


def _point_table(c3d, source: Path) -> _PointTable:
    """The existing points of ``c3d``; missing descriptions are empty, missing labels ``POINT<n>``."""
    parameters = c3d["parameters"]
    point_group = parameters["POINT"]
    unit = (_strings(point_group, "UNITS") or ["mm"])[0].strip().lower()
    if unit not in LENGTH_UNITS:
        raise UnitError(source, f"unknown POINT:UNITS {unit!r}")
    data = np.asarray(c3d["data"]["points"], dtype=float)
    labels = _strings(point_group, "LABELS")[: data.shape[1]]
    labels += [f"POINT{i + 1}" for i in range(len(labels), data.shape[1])]
    descriptions = _strings(point_group, "DESCRIPTIONS")[: len(labels)]
    descriptions += [""] * (len(labels) - len(descriptions))
    meta = c3d["data"].get("meta_points", {})
    residuals = np.asarray(meta.get("residuals", np.zeros((1,) + data.shape[1:])), dtype=float)
    masks = np.asarray(meta.get("camera_masks", np.zeros((7,) + data.shape[1:], bool)), dtype=bool)
    prefixes, uses_prefixes = _label_prefixes(parameters)
    bare = [_strip_prefix(name, prefixes, uses_prefixes) for name in labels]
    groups = {name: _strings(point_group, name) for name in dict.fromkeys(_KIND_GROUP.values())}
    return _PointTable(point_group, unit, data.shape[2], data, residuals, masks, labels, bare, descriptions, groups,
                       [], [])


def _point_column(point: NewPoint, unit: str, n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """``point`` as an ezc3d column (4, T) in the file's conventions and its residuals (T,): −1 where undefined."""
    if point.kind not in _KIND_GROUP:
        raise ValueError(f"Expected `kind` of {point.label} in {sorted(_KIND_GROUP)}, got {point.kind!r}")
    values = np.asarray(point.values, dtype=float)
    if values.shape != (n_frames, 3):
        raise ValueError(f"Expected `values` of {point.label} to have shape ({n_frames}, 3), got {values.shape}")
    scaled = values / LENGTH_UNITS[unit] if point.kind == "marker" else values * _KIND_SCALE[point.kind]
    finite = np.isfinite(scaled).all(axis=1)
    column = np.vstack([np.where(finite[:, None], scaled, 0.0).T, np.ones(n_frames)])
    return column, np.where(finite, 0.0, -1.0)


def _add_point(table: _PointTable, point: NewPoint, source: Path, replace: bool,
               keep_existing_as: str | None) -> None:
    """Put ``point`` in ``table``: over the existing point of its label, or as a new one."""
    column, residual = _point_column(point, table.unit, table.n_frames)
    existing = table.find(point.label)
    if existing is not None and keep_existing_as:
        _rename_point(table, existing, point.label, keep_existing_as, source)
        existing = None
    if existing is not None:
        if not replace:
            raise OutputPathError(f"{source}: already has a point {point.label!r}; "
                                  f"pass replace=True to overwrite it")
        table.data[:, existing] = column
        table.residuals[0, existing] = residual
        table.descriptions[existing] = point.description or table.descriptions[existing]
    else:
        table.labels.append(point.label)
        table.bare.append(point.label)
        table.descriptions.append(point.description)
        table.new_columns.append(column)
        table.new_residuals.append(residual)
        group = table.groups[_KIND_GROUP[point.kind]]   # new labels are listed in their type group;
        if point.label not in group:                     # replaced ones keep the classification they had
            group.append(point.label)


def _rename_point(table: _PointTable, j: int, label: str, suffix: str, source: Path) -> None:
    """Give existing point ``j`` (called ``label``) its label plus ``suffix``, in the type groups too."""
    kept = table.labels[j] + suffix
    if kept in table.labels or kept in table.bare:
        raise OutputPathError(f"{source}: cannot keep {label!r} as {kept!r}: that label exists")
    table.labels[j] = kept
    table.bare[j] = table.bare[j] + suffix
    for group_names in table.groups.values():
        if label in group_names:
            group_names[group_names.index(label)] = kept


def _store_points(c3d, table: _PointTable) -> None:
    """Write ``table`` back into ``c3d``: the point data with the new columns appended, and the ``POINT``
    labels, descriptions, type groups and the unit parameter of every type group that lists points."""
    data, residuals, masks = table.data, table.residuals, table.masks
    if table.new_columns:
        n_new = len(table.new_columns)
        data = np.concatenate([data, np.stack(table.new_columns, axis=1)], axis=1)
        residuals = np.concatenate([residuals, np.stack(table.new_residuals, axis=0)[None]], axis=1)
        masks = np.concatenate([masks, np.zeros((masks.shape[0], n_new, table.n_frames), bool)], axis=1)
    _set_strings(c3d, "POINT", "LABELS", table.labels)
    _set_strings(c3d, "POINT", "DESCRIPTIONS", table.descriptions)
    for group, names in table.groups.items():
        if names:
            _set_strings(c3d, "POINT", group, names)
    for kind, group in _KIND_GROUP.items():
        unit_param = OUTPUT_GROUPS.get(group)
        if unit_param and table.groups[group] and unit_param not in table.point_group:
            default = {"angle": "deg", "force": "N", "moment": "Nmm", "power": "W", "scalar": ""}[kind]
            c3d.add_parameter("POINT", unit_param, [default])
    c3d["data"]["points"] = data
    c3d["data"]["meta_points"] = {"residuals": residuals, "camera_masks": masks}


def _avoid_zero_analog_scale(analog_group: Mapping) -> None:
    """Replace zero ``ANALOG:SCALE`` entries by 1 before writing.

    ezc3d writes analog values divided by ``ANALOG:SCALE``; a zero scale (an unused, all-zero channel in old
    integer files) would become 0/0 = NaN.  Scale 1 stores the same zeros.
    """
    if "SCALE" in analog_group and np.size(analog_group["SCALE"]["value"]):
        scale = np.asarray(analog_group["SCALE"]["value"], dtype=float)
        if (scale == 0).any():
            analog_group["SCALE"]["value"] = np.where(scale == 0, 1.0, scale)


#: the ANALOG parameters with one entry per channel
_PER_CHANNEL = ("LABELS", "DESCRIPTIONS", "UNITS", "SCALE", "OFFSET")


def _analog_parameters_as_used(c3d) -> None:
    """Per-channel ``ANALOG`` parameters cut to the channels the data hold: files from some systems list more
    labels than ``ANALOG:USED`` channels, which readers accept and ezc3d refuses to write."""
    analogs = np.asarray(c3d["data"]["analogs"])
    channels = analogs.shape[1] if analogs.ndim == 3 else 0
    group = c3d["parameters"].get("ANALOG", {})
    for name in _PER_CHANNEL:
        if name in group and isinstance(group[name], Mapping) and "value" in group[name]:
            value = group[name]["value"]
            if np.ndim(value) == 1 and len(value) > channels:
                c3d.add_parameter("ANALOG", name, list(value)[:channels])


def _write_atomically(c3d, path: Path) -> None:
    """``c3d.write`` to a temporary file next to ``path``, renamed to ``path`` once complete: a failed write
    leaves no partial file under the final name."""
    with atomic_output(path) as temporary:
        try:
            c3d.write(str(temporary))
        except Exception as exc:
            raise OutputPathError(f"{path}: ezc3d could not write the file ({exc})") from None


def _set_strings(c3d, group: str, name: str, values: list[str]) -> None:
    """Set a string parameter, splitting it into ``NAME``, ``NAME2``, … chunks of 255 entries."""
    chunks = [values[i:i + 255] for i in range(0, max(len(values), 1), 255)] or [[]]
    existing = c3d["parameters"][group]
    for i, chunk in enumerate(chunks):
        key = name if i == 0 else f"{name}{i + 1}"
        if key in existing:
            existing[key]["value"] = list(chunk)
        else:
            c3d.add_parameter(group, key, list(chunk))



def write_trial(path: str | Path, trial: Trial, *, processing: Mapping[str, float] | None = None,
                subject_name: str = "", software: str = "MobileBody") -> Path:
    """Write a :class:`Trial` as a new C3D file laid out as Vicon Nexus writes one.

    Points in mm (NaN samples stored with residual −1), analog channels with labels and units, TYPE 2 force
    platforms on the first ``6 × plates`` analog channels (corners and origin from ``trial.force_plates``),
    events (``EVENT:TIMES`` as 2 × N minutes/seconds), ``PROCESSING`` subject parameters in Vicon's units
    (``processing``: name → value in mm / kg / rad) and ``SUBJECTS:NAMES``.
    """
    import ezc3d

    path = Path(path)
    c3d = ezc3d.c3d()
    T, N = trial.markers.shape[:2]
    points = np.ones((4, N, T))
    xyz = trial.markers * 1000.0
    finite = np.isfinite(xyz).all(axis=2)
    points[:3] = np.transpose(np.where(finite[..., None], xyz, 0.0), (2, 1, 0))
    c3d["parameters"]["POINT"]["RATE"]["value"] = [float(trial.rate)]
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c3d["data"]["points"] = points
    residuals = np.where(finite.T, 0.0, -1.0)[None]
    c3d["data"]["meta_points"] = {"residuals": residuals, "camera_masks": np.zeros((7, N, T), bool)}
    _set_strings(c3d, "POINT", "LABELS", list(trial.labels))
    _set_strings(c3d, "POINT", "DESCRIPTIONS", [""] * N)
    if trial.analog.size:
        c3d["parameters"]["ANALOG"]["RATE"]["value"] = [float(trial.analog_rate)]
        c3d["parameters"]["ANALOG"]["LABELS"]["value"] = list(trial.analog_labels)
        c3d["parameters"]["ANALOG"]["UNITS"]["value"] = list(trial.analog_units)
        c3d["data"]["analogs"] = trial.analog.T[None].astype(float)
    plates = trial.force_plates
    if plates is not None:
        P = plates.n_plates
        c3d.add_parameter("FORCE_PLATFORM", "USED", [P])
        c3d.add_parameter("FORCE_PLATFORM", "TYPE", [2] * P)
        c3d.add_parameter("FORCE_PLATFORM", "CORNERS", np.transpose(plates.corners, (2, 1, 0)) * 1000.0)
        c3d.add_parameter("FORCE_PLATFORM", "ORIGIN", plates.origin.T * 1000.0)
        c3d.add_parameter("FORCE_PLATFORM", "CHANNEL", np.arange(1, 6 * P + 1, dtype=float).reshape(P, 6).T)
    if trial.events:
        c3d.add_parameter("EVENT", "USED", [len(trial.events)])
        c3d.add_parameter("EVENT", "CONTEXTS", [e.context for e in trial.events])
        c3d.add_parameter("EVENT", "LABELS", [e.label for e in trial.events])
        c3d.add_parameter("EVENT", "TIMES", np.array([[0.0] * len(trial.events), [e.time for e in trial.events]]))
    for name, value in (processing or {}).items():
        c3d.add_parameter("PROCESSING", name, [float(value)])
    c3d.add_parameter("SUBJECTS", "NAMES", [subject_name])
    c3d.add_parameter("SUBJECTS", "USES_PREFIXES", [0])
    c3d.add_parameter("MANUFACTURER", "SOFTWARE", [software])
    _write_atomically(c3d, path)
    return path
