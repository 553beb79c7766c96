"""Subject measurements (anthropometrics and static-calibration results) in SI units.

Names are Vicon's long forms as written in a Nexus ``.vsk``: ``Bodymass``, ``Height``, ``InterAsisDistance``,
``LeftLegLength``, ``RightKneeWidth``, ``LeftStaticPlantFlex``, ``MarkerDiameter`` ...  The short forms of the
C3D ``PROCESSING`` group and of ``.mp`` files (``LLegLength``, ``RKneeWidth``) and names with spaces
(``Marker Diameter``) are mapped onto them by :func:`canonical_name`.

Values are stored in SI: lengths in metres, angles in radians, mass in kilograms.  Zero means "not measured,
compute it" for the parameters Plug-in-Gait derives itself (``InterAsisDistance``, ``AsisTrocanterDistance``).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from .errors import SubjectParameterError

__all__ = ["Subject", "canonical_name", "quantity_of", "SIDED_PARAMETERS"]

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
    """

    values: Mapping[str, float] = field(default_factory=dict)
    quantities: Mapping[str, str] = field(default_factory=dict)
    source: str = ""
    name: str = ""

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

    def merged(self, other: Subject) -> Subject:
        """Parameters of ``self`` overridden by the non-zero parameters of ``other``."""
        values = dict(self.values)
        quantities = dict(self.quantities)
        for key, value in other.values.items():
            if value != 0 or key not in values:
                values[key] = value
                quantities[key] = other.quantities.get(key, "unknown")
        source = " + ".join(s for s in (self.source, other.source) if s)
        return Subject(values, quantities, source, other.name or self.name)

    def as_vicon_units(self) -> dict[str, float]:
        """Values in Vicon's units: mm for lengths, radians for angles (as Nexus stores them), kg."""
        out = {}
        for key, value in self.values.items():
            out[key] = value * 1000.0 if self.quantities.get(key) == "length" else value
        return out
