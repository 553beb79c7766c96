"""Readers of OpenSim text files: marker trajectories (``.trc``) and tables (``.mot``, ``.sto``).

Both keep the file's axes (OpenSim labs are usually Y up); ``.trc`` positions are converted to metres from the
``Units`` header field.  Tables are returned as stored: OpenSim's ``inDegrees=yes`` applies to the rotational
coordinates only, and which columns those are is known to the caller (the model), not to the file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputFileError, UnitError
from ..trial import Trial
from .c3d import LENGTH_UNITS

__all__ = ["read_trc", "read_mot", "Table"]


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
