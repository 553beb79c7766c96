"""Marker maps: other labs' marker names onto the names the models read (Plug-in-Gait's), with virtual markers.

A map is a TOML or JSON file (or the name of a shipped one: ``opensim-gait2354``, ``qualisys-cast``,
``motionmonitor-cast``)::

    [markers]
    LASI = "L.ASIS"                                   # our name = the file's label
    LTOE = { "L.Toe.Med" = 0.5, "L.Toe.Lat" = 0.5 }  # a weighted sum of labels (weights add up to 1)
    LTHI = { "L.Knee.Lat" = 2.0, "L.Knee.Med" = -1.0 }

    [clusters]                                       # rigid marker clusters and the landmarks they carry
    LThigh = { markers = ["L.Thigh.Upper", "L.Thigh.Front", "L.Thigh.Rear"], carries = ["LKNE", "LKNM"] }

A label may carry a subject prefix (``Jane:LASI``); the C3D reader strips prefixes already, and the map matches a
label with or without one.  Landmarks a walk lacks are reconstructed from their cluster
(:func:`mobilebody.preprocess.clusters.carry_landmarks`).

Loading the module needs no NumPy and no TOML/JSON parser (the command line's parser lists :data:`SHIPPED_MAPS`,
and every command, ``info`` too, builds that parser): :func:`map_markers` imports NumPy, :func:`read_marker_map` the
parsers.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import InputFileError

if TYPE_CHECKING:                      # annotations only: mobilebody.trial loads NumPy
    from ..trial import Trial

__all__ = ["MarkerMap", "Cluster", "SHIPPED_MAPS", "read_marker_map", "map_markers"]

_SHIPPED = Path(__file__).resolve().parent / "maps"
#: the maps that ship with MobileBody, by name
SHIPPED_MAPS = tuple(sorted(p.stem for p in _SHIPPED.glob("*.toml")))


@dataclass(frozen=True)
class Cluster:
    """A rigid marker cluster on one segment (the file's labels) and the landmarks it carries (our names)."""

    name: str
    markers: tuple[str, ...]
    carries: tuple[str, ...]


@dataclass(frozen=True)
class MarkerMap:
    """Our marker names → weighted file labels; the clusters; where the map came from."""

    markers: dict[str, tuple[tuple[str, float], ...]]
    clusters: tuple[Cluster, ...] = ()
    source: str = ""
    description: str = ""


def _parse(path: Path) -> dict:
    # the parsers here, not at the top: the command line's parser loads this module for SHIPPED_MAPS only
    import json
    import tomllib

    text = path.read_text(encoding="utf-8")
    try:
        return json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputFileError(path, f"not a readable marker map ({exc})") from None


def read_marker_map(path_or_name: str | Path) -> MarkerMap:
    """Read a marker map from a ``.toml``/``.json`` file or by the name of a shipped map."""
    path = Path(path_or_name)
    if not path.exists() and str(path_or_name) in SHIPPED_MAPS:
        path = _SHIPPED / f"{path_or_name}.toml"
    if not path.is_file():
        raise InputFileError(path, f"marker map not found (a .toml/.json file, or one of {', '.join(SHIPPED_MAPS)})")
    document = _parse(path)
    entries = document.get("markers", {})
    if not isinstance(entries, dict) or not entries:
        raise InputFileError(path, "a marker map needs a [markers] table: our name = the file's label")
    markers = {}
    for ours, theirs in entries.items():
        if isinstance(theirs, str):
            markers[ours] = ((theirs, 1.0),)
        elif isinstance(theirs, dict) and theirs and all(isinstance(w, (int, float)) for w in theirs.values()):
            if abs(sum(theirs.values()) - 1.0) > 1e-9:
                raise InputFileError(path, f"{ours}: the weights of a virtual marker add up to 1, these to "
                                           f"{sum(theirs.values()):g}")
            markers[ours] = tuple((label, float(w)) for label, w in theirs.items())
        else:
            raise InputFileError(path, f"{ours}: expected a label or a table of label = weight, got {theirs!r}")
    clusters = []
    for name, spec in document.get("clusters", {}).items():
        members, carries = tuple(spec.get("markers", ())), tuple(spec.get("carries", ()))
        if len(members) < 3 or not carries:
            raise InputFileError(path, f"cluster {name}: needs at least 3 markers and the landmarks it carries")
        clusters.append(Cluster(name, members, carries))
    return MarkerMap(markers, tuple(clusters), str(path), str(document.get("description", "")))


def _label_index(trial: Trial) -> dict[str, int]:
    """Label → column, also by the label without a subject prefix (``Jane:LASI`` → ``LASI``)."""
    index = {}
    for j, label in enumerate(trial.labels):
        index.setdefault(label, j)
        index.setdefault(label.split(":")[-1], j)
    return index


def map_markers(trial: Trial, marker_map: MarkerMap) -> Trial:
    """``trial`` with the map's markers under our names (NaN where a label is absent), and every label the map
    does not use kept as it is (cluster markers among them)."""
    # NumPy here, not at the top: see the module's docstring
    import numpy as np

    index = _label_index(trial)
    used = {label for combination in marker_map.markers.values() for label, _ in combination}
    columns, labels = [], []
    for ours, combination in marker_map.markers.items():
        if all(label in index for label, _ in combination):
            columns.append(sum(w * trial.markers[:, index[label]] for label, w in combination))
        else:
            columns.append(np.full((trial.n_frames, 3), np.nan))
        labels.append(ours)
    for j, label in enumerate(trial.labels):
        if label not in used and label not in marker_map.markers:
            columns.append(trial.markers[:, j])
            labels.append(label)
    markers = np.stack(columns, axis=1) if columns else trial.markers[:, :0]
    return replace(trial, markers=markers, labels=tuple(labels),
                   modelled=frozenset(n for n in trial.modelled if n in labels))
