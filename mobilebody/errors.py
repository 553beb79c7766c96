"""Exception and warning types of MobileBody.

Every error a user can cause with bad input is a :class:`MobileBodyError`; its message is one line that names
the file, the marker, the parameter or the frame concerned.  The command-line interface prints that line and
exits with status 1; library users catch the specific subclasses.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

__all__ = [
    "MobileBodyError",
    "InputFileError",
    "C3DFormatError",
    "TruncatedFileError",
    "UnitError",
    "UnsupportedForcePlateError",
    "MissingMarkersError",
    "SubjectParameterError",
    "OutputPathError",
    "LoopClosureError",
    "DataQualityWarning",
]


class MobileBodyError(Exception):
    """Base class of all errors raised by MobileBody on bad input or failed computations."""


class InputFileError(MobileBodyError):
    """A file cannot be used: missing, unreadable, of the wrong kind or malformed.

    Parameters
    ----------
    path : path-like
        The offending file; it is named at the start of the message.
    problem : str
        What is wrong, in a few words.
    """

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class C3DFormatError(InputFileError):
    """The file is not a C3D file, or its header/parameters are inconsistent."""


class TruncatedFileError(InputFileError):
    """The file ends before the data its header announces."""


class UnitError(InputFileError):
    """A unit string in a file is unknown (e.g. ``POINT:UNITS = 'inch'``)."""


class UnsupportedForcePlateError(InputFileError):
    """A force platform of a TYPE MobileBody cannot decode (supported: 1, 2, 3, 4)."""


class MissingMarkersError(MobileBodyError):
    """Markers required by a computation are absent from a trial or hold no valid sample.

    All of them are listed at once, so the user can fix the labelling in one pass.
    """

    def __init__(self, source: str, missing: Iterable[str] = (), empty: Iterable[str] = (), purpose: str = "",
                 available: Iterable[str] = ()):
        self.source = source
        self.missing = tuple(missing)
        self.empty = tuple(empty)
        parts = []
        if self.missing:
            parts.append(f"missing markers: {', '.join(self.missing)}" + _suggestions(self.missing, available))
        if self.empty:
            parts.append(f"markers without any valid sample: {', '.join(self.empty)}")
        what = f" (needed for {purpose})" if purpose else ""
        super().__init__(f"{source}: {'; '.join(parts)}{what}")


def _suggestions(missing: Iterable[str], available: Iterable[str]) -> str:
    """The file's labels closest to the missing names, and the remedy (a marker map)."""
    import difflib

    available = list(available)
    if not available:
        return ""
    close = {name: difflib.get_close_matches(name, available, n=2, cutoff=0.5) for name in missing}
    hints = [f"{name} ~ {' or '.join(found)}" for name, found in close.items() if found]
    return (f" (closest labels in the file: {'; '.join(hints)}" if hints else " (") + \
        "; map the file's names with --markers MAP)"


class SubjectParameterError(MobileBodyError):
    """Subject measurements are missing or invalid; all missing names are listed at once."""


class OutputPathError(MobileBodyError):
    """An output path is not usable, e.g. it would overwrite an input file."""


class LoopClosureError(MobileBodyError, ValueError):
    """A closure condition that cannot be met (no real solution, Newton did not converge, no stance on a plate),
    naming the frames; a ``ValueError`` too, for callers that caught it as one."""


class DataQualityWarning(UserWarning):
    """Suspicious but usable data: gaps, implausible values, guessed units."""
