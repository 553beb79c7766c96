"""Subject measurements (anthropometrics and static-calibration results) in SI units.

Names are Vicon's long forms as written in a Nexus ``.vsk``: ``Bodymass``, ``Height``, ``InterAsisDistance``,
``LeftLegLength``, ``RightKneeWidth``, ``LeftStaticPlantFlex``, ``MarkerDiameter`` ...  The short forms of the
C3D ``PROCESSING`` group and of ``.mp`` files (``LLegLength``, ``RKneeWidth``) and names with spaces
(``Marker Diameter``) are mapped onto them by :func:`canonical_name`.

Values are stored in SI: lengths in metres, angles in radians, mass in kilograms.  Zero means "not measured,
compute it" for the parameters Plug-in-Gait derives itself (``InterAsisDistance``, ``AsisTrocanterDistance``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from .errors import SubjectParameterError

__all__ = ["Subject", "canonical_name", "quantity_of", "first_measured", "SIDED_PARAMETERS", "PLAUSIBLE_RANGES"]

#: Parameters that exist once per side, with their physical quantity.
SIDED_PARAMETERS: dict[str, str] = {
    "LegLength": "length",
    "AsisTrocanterDistance": "length",
    "KneeWidth": "length",
    "AnkleWidth": "length",
    "SoleDelta": "length",
    "ShoulderOffset": "length",
    "ElbowWidth": "length",
    "WristWidth": "length",
    "HandThickness": "length",
    "HandWidth": "length",
    "FemurLength": "length",
    "TibiaLength": "length",
    "FootLength": "length",
    "TibialTorsion": "angle",
    "ThighRotation": "angle",
    "ShankRotation": "angle",
    "StaticPlantFlex": "angle",
    "StaticRotOff": "angle",
    "AnkleAbAdd": "angle",
    "FootFlat": "flag",
}

#: Whole-body parameters with their physical quantity.
GLOBAL_PARAMETERS: dict[str, str] = {
    "Bodymass": "mass",
    "Height": "length",
    "InterAsisDistance": "length",
    "MarkerDiameter": "length",
    "PelvisLength": "length",
    "PelvisOffset": "length",
    "HipWidth": "length",
    "HeadOffset": "angle",
}

#: Plausible ranges (SI) of the measurements the models read, children to large adults: a value outside is a
#: unit mix-up or a typing error, never a patient.  Sided names apply to both sides.
PLAUSIBLE_RANGES: dict[str, tuple[float, float]] = {
    "Bodymass": (5.0, 400.0),
    "Height": (0.5, 2.5),
    "LegLength": (0.3, 1.4),
    "KneeWidth": (0.04, 0.25),
    "AnkleWidth": (0.03, 0.2),
    "InterAsisDistance": (0.1, 0.5),
    "AsisTrocanterDistance": (0.02, 0.2),
    "MarkerDiameter": (0.003, 0.05),
}

_SHORT_SIDE = re.compile(r"^(L|R)(?=[A-Z])(.+)$")


def canonical_name(name: str) -> str:
    """Vicon long-form name of a subject parameter.

    >>> canonical_name("LLegLength"), canonical_name("Marker Diameter"), canonical_name("Left Foot Flat")
    ('LeftLegLength', 'MarkerDiameter', 'LeftFootFlat')
    """
    compact = name.replace(" ", "")
    if compact.lower() == "bodymass":
        return "Bodymass"
    match = _SHORT_SIDE.match(compact)
    if match and match.group(2) in SIDED_PARAMETERS:
        return ("Left" if match.group(1) == "L" else "Right") + match.group(2)
    return compact


def quantity_of(name: str) -> str | None:
    """Physical quantity ('length', 'angle', 'mass', 'flag') of a canonical parameter name, or None if unknown."""
    if name in GLOBAL_PARAMETERS:
        return GLOBAL_PARAMETERS[name]
    for side in ("Left", "Right"):
        if name.startswith(side) and name[len(side):] in SIDED_PARAMETERS:
            return SIDED_PARAMETERS[name[len(side):]]
    return None


@dataclass(frozen=True)
class Subject:
    """Subject parameters in SI units, keyed by Vicon long-form names.

    Attributes
    ----------
    values : mapping of str to float
        Metres, radians and kilograms; parameters of unknown quantity are kept as stored.
    quantities : mapping of str to str
        Physical quantity of each parameter ('length', 'angle', 'mass', 'flag', or 'unknown').
    source : str
        Where the values come from (file name and group), for error messages and reports.
    name : str
        Subject name if the source gives one.
    origins : mapping of str to str
        The file each parameter came from, where it is not ``source`` (values resolved from several files).
    """

    values: Mapping[str, float] = field(default_factory=dict)
    quantities: Mapping[str, str] = field(default_factory=dict)
    source: str = ""
    name: str = ""
    origins: Mapping[str, str] = field(default_factory=dict)

    def __contains__(self, key: str) -> bool:
        return canonical_name(key) in self.values

    def __getitem__(self, key: str) -> float:
        name = canonical_name(key)
        if name not in self.values:
            raise SubjectParameterError(f"{self.source or 'subject'}: missing subject parameter {name}")
        return self.values[name]

    def get(self, key: str, default: float | None = None) -> float | None:
        return self.values.get(canonical_name(key), default)

    def side(self, side: str, parameter: str, default: float | None = None) -> float | None:
        """A sided parameter, e.g. ``subject.side("Left", "KneeWidth")``; ``side`` may be 'L'/'R' too."""
        prefix = {"L": "Left", "R": "Right"}.get(side, side)
        return self.get(prefix + parameter, default)

    def require(self, names: Iterable[str], purpose: str = "") -> None:
        """Raise one SubjectParameterError listing every name in ``names`` that is missing."""
        missing = [canonical_name(n) for n in names if canonical_name(n) not in self.values]
        if missing:
            what = f" for {purpose}" if purpose else ""
            raise SubjectParameterError(
                f"{self.source or 'subject'}: missing subject parameters{what}: {', '.join(missing)}")

    def origin(self, key: str) -> str:
        """The file ``key``'s value came from."""
        return self.origins.get(canonical_name(key), self.source or "subject")

    def merged(self, other: Subject) -> Subject:
        """Parameters of ``self`` overridden by the non-zero parameters of ``other``."""
        values = dict(self.values)
        quantities = dict(self.quantities)
        origins = {key: self.origin(key) for key in values}
        for key, value in other.values.items():
            if value != 0 or key not in values:
                values[key] = value
                quantities[key] = other.quantities.get(key, "unknown")
                origins[key] = other.origin(key)
        source = " + ".join(dict.fromkeys(s for s in (self.source, other.source) if s))
        return Subject(values, quantities, source, other.name or self.name, origins)

    def source_summary(self) -> str:
        """Where the values came from, in one line: the file most came from, then the parameters other files gave."""
        counts: dict[str, list[str]] = {}
        for key in self.values:
            counts.setdefault(self.origin(key), []).append(key)
        if not counts:
            return self.source or "subject"
        main = max(counts, key=lambda f: len(counts[f]))
        others = [f"{', '.join(keys)} from {f}" for f, keys in counts.items() if f != main]
        return main + (f" (except {'; '.join(others)})" if others else "")

    def check_plausible(self, required: Iterable[str] = (), purpose: str = "") -> None:
        """Raise one SubjectParameterError naming every ``required`` parameter that is missing, zero, not a number or
        outside :data:`PLAUSIBLE_RANGES`, and every other parameter of that table that is set (non-zero) but not
        plausible, each with the file its value came from."""
        required = [canonical_name(n) for n in required]
        problems = [(name, "missing") for name in required if name not in self.values]
        for name, value in self.values.items():
            limits = PLAUSIBLE_RANGES.get(_table_name(name))
            if limits is None or (value == 0 and name not in required):
                continue
            if not (math.isfinite(value) and limits[0] <= value <= limits[1]):
                unit = self.quantities.get(name)
                problems.append((name, f"= {_display(value, unit)} (expected {_display(limits[0], unit)} to "
                                       f"{_display(limits[1], unit)})"))
        if problems:
            files = list(dict.fromkeys(self.origin(name) for name, _ in problems if name in self.values))
            headline = files[0] if files else self.source or "subject"
            what = f" for {purpose}" if purpose else ""
            listed = [f"{name} {problem}" + (f" from {self.origin(name)}" if name in self.values
                                              and self.origin(name) != headline else "")
                      for name, problem in problems]
            raise SubjectParameterError(f"{headline}: implausible or missing subject measurements{what}: "
                                        f"{'; '.join(listed)}")

    def as_vicon_units(self) -> dict[str, float]:
        """Values in Vicon's units: mm for lengths, radians for angles (as Nexus stores them), kg."""
        out = {}
        for key, value in self.values.items():
            out[key] = value * 1000.0 if self.quantities.get(key) == "length" else value
        return out


def _table_name(name: str) -> str:
    """The :data:`PLAUSIBLE_RANGES` key of a canonical parameter name (sides dropped)."""
    for prefix in ("Left", "Right"):
        if name.startswith(prefix) and name[len(prefix):] in SIDED_PARAMETERS:
            return name[len(prefix):]
    return name


def _display(value: float, quantity: str | None) -> str:
    """A value in the unit a gait analyst types it in: mm for lengths, kg for masses."""
    if quantity == "length":
        return f"{value * 1000.0:.4g} mm"
    return f"{value:.4g} kg" if quantity == "mass" else f"{value:.4g}"


def first_measured(subjects: Iterable[Subject]) -> Subject:
    """Per parameter, the first non-zero value among ``subjects`` in order of priority.

    Nexus 1.x exports often leave a static trial's PROCESSING group at zeros while the motion trial carries the
    measured values; a zero means "not measured" in every Vicon source, so it never hides a later measurement.
    ``origins`` records which file gave which parameter.
    """
    subjects = [s for s in subjects if s is not None]
    if not subjects:
        return Subject()
    resolved = subjects[-1]
    for subject in reversed(subjects[:-1]):
        resolved = resolved.merged(subject)
    return resolved
