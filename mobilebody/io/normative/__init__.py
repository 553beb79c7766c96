"""Normative gait data: a reference population's cycle curves, read from JSON or CSV (degrees in the file).

JSON::

    {"name": "...", "source": "...", "licence": "...", "units": "deg",
     "curves": {"KneeAngles": {"mean": [[x, y, z], ...], "sd": [[x, y, z], ...]}, ...}}

CSV: ``#`` comment lines ``# name: ...``, ``# source: ...``, ``# licence: ...``, then a header
``percent,PelvisAngles_X_mean,PelvisAngles_X_sd,...`` and one row per point.

Curves have 101 points (0, 1, …, 100 % of the cycle) or 51 (every 2 %, Baker's GPS points; interpolated to 101
so that the GPS points are the file's own values).  Angles are Vicon's names without side and components X/Y/Z in
Vicon's conventions; every angle of the GPS (Pelvis, Hip, Knee, Ankle, FootProgress) must be present.  The
bundled ``synthetic-adults.json`` is MobileBody's own (see README.md here).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...errors import InputFileError
from .._atomic import atomic_output

__all__ = ["Normative", "NORMATIVE_ANGLES", "BUNDLED_NORMATIVE", "read_normative", "write_normative",
           "bundled_normative"]

#: the angles a normative file must hold (the GPS's)
NORMATIVE_ANGLES = ("PelvisAngles", "HipAngles", "KneeAngles", "AnkleAngles", "FootProgressAngles")
#: the reference population shipped with MobileBody
BUNDLED_NORMATIVE = Path(__file__).with_name("synthetic-adults.json")
_POINTS = 101
_AXES = "XYZ"


@dataclass(frozen=True)
class Normative:
    """A reference population's gait-cycle curves (rad, 101 points from 0 to 100 %), pooled over sides.

    ``mean`` and ``sd`` map a Vicon angle name without side (``"KneeAngles"``) to ``(101, 3)``; ``name``,
    ``source`` and ``licence`` say what the data are and where they come from."""

    name: str
    source: str
    licence: str
    mean: Mapping[str, np.ndarray]
    sd: Mapping[str, np.ndarray]

    def variable(self, angle: str, component: int) -> tuple[np.ndarray, np.ndarray]:
        """Mean and SD curves (101,) of one component of ``angle``."""
        return self.mean[angle][:, component], self.sd[angle][:, component]


def _to_101(path: Path, name: str, values) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 2 or array.shape[1] != 3 or array.shape[0] not in (51, _POINTS):
        raise InputFileError(path, f"{name}: expected 51 or 101 rows of X, Y, Z, found shape {array.shape}")
    if not np.isfinite(array).all():
        raise InputFileError(path, f"{name}: values that are not numbers")
    if array.shape[0] == 51:
        fine = np.linspace(0.0, 100.0, _POINTS)
        array = np.stack([np.interp(fine, np.linspace(0.0, 100.0, 51), array[:, k]) for k in range(3)], axis=1)
    return np.radians(array)


def _from_json(path: Path) -> tuple[dict, dict, dict]:
    try:
        document = json.loads(path.read_text())
        curves = document["curves"]
        units = document.get("units", "deg")
    except (ValueError, KeyError, TypeError) as error:
        raise InputFileError(path, f"not a normative JSON file ({error.__class__.__name__}: {error})") from None
    if units != "deg":
        raise InputFileError(path, f"units {units!r}: normative curves are read in degrees ('deg')")
    meta = {k: str(document.get(k, "")) for k in ("name", "source", "licence")}
    mean, sd = {}, {}
    for angle, entry in curves.items():
        if not isinstance(entry, dict) or "mean" not in entry or "sd" not in entry:
            raise InputFileError(path, f"{angle}: needs 'mean' and 'sd'")
        mean[angle], sd[angle] = _to_101(path, angle, entry["mean"]), _to_101(path, angle + " sd", entry["sd"])
    return meta, mean, sd


def _from_csv(path: Path) -> tuple[dict, dict, dict]:
    lines = path.read_text().splitlines()
    meta = {"name": "", "source": "", "licence": ""}
    body = []
    for line in lines:
        if line.startswith("#"):
            key, _, value = line[1:].partition(":")
            if key.strip() in meta:
                meta[key.strip()] = value.strip()
        elif line.strip():
            body.append(line)
    rows = list(csv.reader(body))
    if not rows:
        raise InputFileError(path, "no header row")
    header, data = rows[0], rows[1:]
    try:
        table = np.array([[float(v) for v in row] for row in data], dtype=float)
    except ValueError as error:
        raise InputFileError(path, f"a value that is not a number ({error})") from None
    if table.ndim != 2 or table.shape[1] != len(header):
        raise InputFileError(path, f"rows do not all have the header's {len(header)} columns")
    column = {name.strip(): k for k, name in enumerate(header)}
    mean, sd = {}, {}
    angles = {name.rsplit("_", 2)[0] for name in column if name.count("_") >= 2}
    for angle in angles:
        try:
            for target, stat in ((mean, "mean"), (sd, "sd")):
                target[angle] = _to_101(path, f"{angle} {stat}", table[:, [column[f"{angle}_{a}_{stat}"]
                                                                           for a in _AXES]])
        except KeyError as missing:
            raise InputFileError(path, f"{angle}: column {missing} missing") from None
    return meta, mean, sd


def read_normative(path: str | Path) -> Normative:
    """Read a normative dataset (``.json`` or ``.csv``, format in the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(path, "normative data file not found")
    suffix = path.suffix.lower()
    if suffix not in (".json", ".csv"):
        raise InputFileError(path, f"unknown normative file type {suffix!r} (expected .json or .csv)")
    meta, mean, sd = _from_json(path) if suffix == ".json" else _from_csv(path)
    missing = [a for a in NORMATIVE_ANGLES if a not in mean]
    if missing:
        raise InputFileError(path, f"normative curves missing for {', '.join(missing)}")
    return Normative(meta["name"] or path.stem, meta["source"], meta["licence"], mean, sd)


def write_normative(path: str | Path, normative: Normative) -> Path:
    """Write ``normative`` as JSON (degrees, 101 points) atomically."""
    path = Path(path)
    curves = {angle: {"mean": np.round(np.degrees(normative.mean[angle]), 6).tolist(),
                      "sd": np.round(np.degrees(normative.sd[angle]), 6).tolist()} for angle in normative.mean}
    document = {"name": normative.name, "source": normative.source, "licence": normative.licence, "units": "deg",
                "points": "101, 0-100 % of the gait cycle from foot strike", "curves": curves}
    with atomic_output(path) as temporary:
        temporary.write_text(json.dumps(document, indent=1) + "\n")
    return path


def bundled_normative() -> Normative:
    """The reference population shipped with MobileBody (synthetic adults, see this folder's README.md)."""
    return read_normative(BUNDLED_NORMATIVE)
