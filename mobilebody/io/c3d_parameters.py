"""The C3D parameter section walked and checked before the C3D library sees it.

ezc3d trusts the section's lengths: a corrupt name length, offset or dimension makes it read past the section
and crash the process (SIGSEGV) or loop.  :func:`check_parameter_section` walks the records as the C3D format
defines them (group and parameter records chained by 16-bit offsets, parameters with a type, dimensions and
data) and raises :class:`~mobilebody.errors.C3DFormatError` naming the byte where the file stops making sense.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from ..errors import C3DFormatError

__all__ = ["check_parameter_section", "check_counts", "parameter_records", "parameter_value", "PROCESSORS"]

#: the parameter section's processor byte: Intel, DEC, MIPS
PROCESSORS = {84: "Intel", 85: "DEC", 86: "MIPS"}
_TYPES = {-1: 1, 1: 1, 2: 2, 4: 4}            # parameter type → bytes per element
_MAX_DIMENSIONS = 7
_NAME = set(b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-+ .:/()[]#*&%$@!?'")


def parameter_records(data: bytes, path: str | Path = "C3D") -> dict[tuple[str, str], tuple[int, tuple, int]]:
    """Every parameter of a valid section: (GROUP, NAME) → (type, dimensions, byte offset of its values)."""
    records: dict = {}
    check_parameter_section(data, path, records)
    return records


def check_parameter_section(data: bytes, path: str | Path, records: dict | None = None) -> None:
    """Raise C3DFormatError if the parameter section of the C3D bytes ``data`` is not walkable to its end
    (``records``, if given, receives each parameter as :func:`parameter_records` describes it)."""
    start = (data[0] - 1) * 512
    if start + 4 > len(data):
        raise C3DFormatError(path, "truncated file: it ends before the parameter section")
    processor = data[start + 3]
    if processor not in PROCESSORS:
        raise C3DFormatError(path, f"corrupt C3D file: processor type {processor} at byte {start + 3} (expected "
                                   f"84 Intel, 85 DEC or 86 MIPS)")
    blocks = data[start + 2]
    end = min(start + max(blocks, 1) * 512, len(data))
    order = ">" if processor == 86 else "<"
    groups: dict[int, str] = {}
    parameters: list[tuple[int, int, str, tuple]] = []
    position = start + 4
    while position + 2 <= end:
        length = struct.unpack_from("b", data, position)[0]
        identifier = struct.unpack_from("b", data, position + 1)[0]
        if length == 0 or identifier == 0:
            break                                        # the last record
        name_end = position + 2 + abs(length)
        if name_end + 2 > end:
            raise C3DFormatError(path, f"corrupt C3D parameter section: a name at byte {position} runs past the "
                                       f"section's end (byte {end})")
        name = data[position + 2:name_end]
        if not set(name) <= _NAME:
            raise C3DFormatError(path, f"corrupt C3D parameter section: unreadable name {name!r} at byte {position}")
        offset = struct.unpack_from(order + "h", data, name_end)[0]
        following = name_end + offset if offset > 0 else end
        if offset < 0 or following > end + 512:
            raise C3DFormatError(path, f"corrupt C3D parameter section: record {name.decode()!r} at byte "
                                       f"{position} points to byte {name_end + offset}, outside the section")
        body = name_end + 2
        # a record ends where the next one starts: its values and description may not run into it
        limit = min(following, end) if offset > 0 else end
        if identifier < 0:
            groups[-identifier] = name.decode().upper()
            _check_description(data, body, limit, name, path)
        else:
            parameters.append((identifier, position, name.decode().upper(), _check_parameter(data, body, limit, name,
                                                                                             path)))
        if offset == 0:
            break
        position = following
    for group, where, name, record in parameters:
        if group not in groups:
            raise C3DFormatError(path, f"corrupt C3D parameter section: the parameter at byte {where} belongs to "
                                       f"group {group}, which the section does not define")
        if records is not None:
            records[(groups[group], name)] = record


def _check_description(data: bytes, position: int, end: int, name: bytes, path) -> int:
    if position + 1 > end or position + 1 + data[position] > end:
        raise C3DFormatError(path, f"corrupt C3D parameter section: the description of {name.decode()!r} runs "
                                   f"past its record")
    return position + 1 + data[position]


def _check_parameter(data: bytes, position: int, end: int, name: bytes, path) -> tuple[int, tuple, int]:
    label = name.decode()
    if position + 2 > end:
        raise C3DFormatError(path, f"corrupt C3D parameter section: parameter {label!r} ends at the section's end")
    kind = struct.unpack_from("b", data, position)[0]
    n_dims = data[position + 1]
    if kind not in _TYPES:
        raise C3DFormatError(path, f"corrupt C3D parameter section: parameter {label!r} has type {kind} (expected "
                                   f"-1, 1, 2 or 4)")
    if n_dims > _MAX_DIMENSIONS or position + 2 + n_dims > end:
        raise C3DFormatError(path, f"corrupt C3D parameter section: parameter {label!r} has {n_dims} dimensions")
    size = _TYPES[kind]
    for d in data[position + 2:position + 2 + n_dims]:
        size *= d
    values_end = position + 2 + n_dims + size
    if values_end > end:
        raise C3DFormatError(path, f"corrupt C3D parameter section: the values of {label!r} ({size} bytes) run "
                                   f"past its record")
    _check_description(data, values_end, end, name, path)
    return kind, tuple(data[position + 2:position + 2 + n_dims]), position + 2 + n_dims


def parameter_value(data: bytes, records: dict, group: str, name: str):
    """The numeric values of a parameter as stored (int8, int16 or float32 of the file's processor; DEC floats
    as IEEE after the word swap), flat; None if absent or a string."""
    record = records.get((group, name))
    if record is None or record[0] == -1:
        return None
    kind, dims, offset = record
    count = int(np.prod(dims)) if dims else 1
    processor = data[(data[0] - 1) * 512 + 3]
    order = ">" if processor == 86 else "<"
    if kind == 4:
        raw = data[offset:offset + 4 * count]
        if processor == 85:
            raw = np.frombuffer(raw, "<u2").reshape(-1, 2)[:, ::-1].tobytes()
            return np.frombuffer(raw, "<f4").astype(float) / 4.0
        return np.frombuffer(raw, order + "f4").astype(float)
    return np.frombuffer(data[offset:offset + kind * count], order + ("i1" if kind == 1 else "i2")).astype(float)


def check_counts(data: bytes, path: str | Path) -> None:
    """Raise C3DFormatError where the section's counts contradict the header or each other (the C3D library
    trusts them and reads out of bounds): POINT:USED against the header's points, ANALOG:USED against the header's
    analog samples per frame, ANALOG:RATE against them and POINT:RATE, FORCE_PLATFORM:USED against the plates its
    CORNERS, ORIGIN and CHANNEL describe."""
    records = parameter_records(data, path)
    processor = data[(data[0] - 1) * 512 + 3]
    order = ">" if processor == 86 else "<"
    n_points, n_analog = struct.unpack(order + "2H", data[2:6])

    def used(group: str) -> int | None:
        value = parameter_value(data, records, group, "USED")
        return None if value is None or not value.size else int(value[0]) & 0xFFFF

    points = used("POINT")
    if points is not None and points != n_points:
        raise C3DFormatError(path, f"POINT:USED is {points}, the header says {n_points} points")
    analogs = used("ANALOG")
    if analogs is not None and (analogs == 0) != (n_analog == 0) or analogs and n_analog % analogs:
        raise C3DFormatError(path, f"ANALOG:USED is {analogs}, but the header holds {n_analog} analog samples per "
                                   f"frame (not a whole number per channel)")
    rate, point_rate = (parameter_value(data, records, group, "RATE") for group in ("ANALOG", "POINT"))
    if analogs and rate is not None and point_rate is not None and rate.size and point_rate.size \
            and point_rate[0] > 0:
        stored = point_rate[0] * (n_analog // analogs)
        if abs(rate[0] - stored) > 1e-6 * rate[0]:
            raise C3DFormatError(path, f"ANALOG:RATE is {rate[0]:g} Hz, but the header stores {n_analog // analogs} "
                                       f"analog samples per {point_rate[0]:g} Hz frame ({stored:g} Hz)")
    plates = used("FORCE_PLATFORM")
    if plates:
        for name, axis in (("CORNERS", 2), ("ORIGIN", 1), ("CHANNEL", 1)):
            record = records.get(("FORCE_PLATFORM", name))
            if record is None:
                continue
            dims = record[1]
            held = dims[axis] if len(dims) > axis else 1
            if held < plates:
                raise C3DFormatError(path, f"FORCE_PLATFORM:USED is {plates}, but {name} describes {held} plates")
        channels = parameter_value(data, records, "FORCE_PLATFORM", "CHANNEL")
        if channels is not None and channels.size and (channels.min() < 1 or channels.max() > (analogs or 0)):
            raise C3DFormatError(path, f"FORCE_PLATFORM:CHANNEL names analog channels {int(channels.min())}-"
                                       f"{int(channels.max())}, the file has {analogs or 0}")
