"""Readers of subject measurements: Vicon ``.vsk`` and ``.mp`` files, JSON/TOML files, the C3D PROCESSING group.

Units at this boundary:

* ``.vsk`` (Nexus): lengths mm, angles **radians**, as each parameter's ``QUANTITY`` attribute says.
* ``.mp`` (Workstation / Nexus model parameters, ``$Name = value`` lines): lengths mm, angles **degrees**.
* C3D ``PROCESSING``: lengths mm; angles radians when written by Nexus, degrees when written by Vicon
  Workstation (``MANUFACTURER:SOFTWARE``).
* JSON / TOML: Vicon names at the top level, lengths in mm and angles in degrees unless a ``units`` table says
  otherwise, e.g. ``{"units": {"length": "m", "angle": "rad"}, "Bodymass": 72.0, "LeftLegLength": 0.9}``.
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Mapping
from pathlib import Path

from ..errors import DataQualityWarning, InputFileError
from ..subject import Subject, canonical_name, quantity_of

__all__ = ["read_subject", "subject_from_parameters"]

_LENGTH_SCALE = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
_ANGLE_SCALE = {"deg": math.pi / 180.0, "degree": math.pi / 180.0, "degrees": math.pi / 180.0,
                "rad": 1.0, "radian": 1.0, "radians": 1.0}


def subject_from_parameters(raw: Mapping[str, float], *, length_unit: str = "mm", angle_unit: str = "rad",
                            source: str = "", name: str = "",
                            quantities: Mapping[str, str] | None = None) -> Subject:
    """Build a :class:`Subject` from Vicon-named values in the given units.

    Parameters
    ----------
    raw : mapping of str to float
        Parameter name (long or short Vicon form) to value.
    length_unit : {'mm', 'cm', 'm'}
    angle_unit : {'rad', 'deg'}
    quantities : mapping, optional
        Quantity of each raw name ('length', 'angle', 'mass', ...) when the source states it (``.vsk``);
        otherwise MobileBody's table of Vicon parameters decides and unknown names are kept unscaled.
    """
    if length_unit not in _LENGTH_SCALE:
        raise InputFileError(source or "subject", f"unknown length unit {length_unit!r} (use mm, cm or m)")
    if angle_unit not in _ANGLE_SCALE:
        raise InputFileError(source or "subject", f"unknown angle unit {angle_unit!r} (use deg or rad)")
    values: dict[str, float] = {}
    kinds: dict[str, str] = {}
    for key, value in raw.items():
        canon = canonical_name(key)
        kind = (quantities or {}).get(key) or quantity_of(canon) or "unknown"
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise InputFileError(source or "subject", f"parameter {key} is not a number: {value!r}") from None
        if kind == "length":
            number *= _LENGTH_SCALE[length_unit]
        elif kind == "angle":
            number *= _ANGLE_SCALE[angle_unit]
        values[canon] = number
        kinds[canon] = kind
    return Subject(values, kinds, source, name)


def read_subject(path: str | Path) -> Subject:
    """Read subject measurements from a ``.vsk``, ``.mp``, ``.json`` or ``.toml`` file (see module docstring).

    A C3D file is accepted too: its ``PROCESSING`` group is used.
    """
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "file not found" if not path.exists() else "not a regular file")
    suffix = path.suffix.lower()
    if suffix == ".vsk":
        return _read_vsk(path)
    if suffix in (".mp", ".mkr"):
        return _read_mp(path)
    if suffix in (".json", ".toml"):
        return _read_table(path)
    if suffix == ".c3d":
        # deferred: io.c3d imports this module
        from .c3d import read_c3d

        trial = read_c3d(path, force_plates=False)
        if trial.subject is None or not trial.subject.values:
            raise InputFileError(path, "no subject parameters in the PROCESSING group")
        return trial.subject
    raise InputFileError(path, f"unknown subject file type {suffix!r} (expected .vsk, .mp, .json, .toml or .c3d)")


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8-sig", errors="strict")
    except UnicodeDecodeError:
        try:
            return path.read_text(encoding="latin-1")
        except OSError as exc:
            raise InputFileError(path, f"cannot read: {exc.strerror}") from None
    except OSError as exc:
        raise InputFileError(path, f"cannot read: {exc.strerror}") from None


def _read_vsk(path: Path) -> Subject:
    # the XML parser here, not at the top: reading a C3D trial (`mobilebody info`) needs only the PROCESSING half
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(_read_text(path))
    except ET.ParseError as exc:
        raise InputFileError(path, f"not a valid .vsk (XML) file: {exc}") from None
    raw: dict[str, float] = {}
    kinds: dict[str, str] = {}
    for element in root.iter():
        if element.tag not in ("StaticParameter", "Parameter"):
            continue
        name, value = element.get("NAME"), element.get("VALUE")
        if name is None or value is None:
            continue
        try:
            number = float(value)
        except ValueError:
            continue
        if element.tag == "Parameter" and name in raw:
            continue  # the StaticParameter (subject measurement) wins over model-internal parameters
        raw[name] = number
        quantity = (element.get("QUANTITY") or "").lower()
        if quantity in ("length", "angle", "mass"):
            kinds[name] = quantity
    if not raw:
        raise InputFileError(path, "no subject parameters found in the .vsk file")
    subject_name = root.get("NAME") or path.stem
    return subject_from_parameters(raw, length_unit="mm", angle_unit="rad", source=str(path), name=subject_name,
                                   quantities=kinds)


_MP_LINE = re.compile(r"^\s*\$\s*([A-Za-z][\w ]*?)\s*=\s*([-+0-9.eE]+)\s*$")


def _read_mp(path: Path) -> Subject:
    raw: dict[str, float] = {}
    for number, line in enumerate(_read_text(path).splitlines(), 1):
        if not line.strip() or line.lstrip().startswith(("#", "!", ";")):
            continue
        match = _MP_LINE.match(line)
        if match is None:
            if line.lstrip().startswith("$"):
                raise InputFileError(path, f"line {number}: expected '$Name = value', got {line.strip()!r}")
            continue
        raw[match.group(1)] = float(match.group(2))
    if not raw:
        raise InputFileError(path, "no '$Name = value' parameters found")
    return subject_from_parameters(raw, length_unit="mm", angle_unit="deg", source=str(path), name=path.stem)


def _read_table(path: Path) -> Subject:
    # the parsers here, not at the top: reading a C3D trial (`mobilebody info`) needs only the PROCESSING half
    import json
    import tomllib

    text = _read_text(path)
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputFileError(path, f"not valid {path.suffix[1:].upper()}: {exc}") from None
    if not isinstance(data, dict):
        raise InputFileError(path, "expected a table of parameter names and values at the top level")
    units = data.pop("units", {}) or {}
    name = str(data.pop("name", path.stem))
    if not isinstance(units, dict):
        raise InputFileError(path, "'units' must be a table such as {length = 'mm', angle = 'deg'}")
    raw = {key: value for key, value in data.items() if not isinstance(value, (dict, list))}
    return subject_from_parameters(raw, length_unit=str(units.get("length", "mm")),
                                   angle_unit=str(units.get("angle", "deg")), source=str(path), name=name)


def processing_angle_unit(software: str, raw: Mapping[str, float], source: str) -> str:
    """Angle unit of a C3D PROCESSING group: degrees for Vicon Workstation, radians for Nexus.

    For other or unknown software, angles larger than π in magnitude can only be degrees; otherwise radians
    are assumed and a DataQualityWarning says so when any angle parameter is non-zero.
    """
    lowered = software.lower()
    if "workstation" in lowered:
        return "deg"
    if "nexus" in lowered:
        return "rad"
    angles = [abs(float(v)) for k, v in raw.items() if quantity_of(canonical_name(k)) == "angle"]
    if any(a > math.pi for a in angles):
        return "deg"
    if any(a > 0 for a in angles):
        warnings.warn(f"{source}: PROCESSING angle unit not stated by the software {software!r}; assuming radians",
                      DataQualityWarning, stacklevel=3)
    return "rad"
