"""Input and output at the boundary of MobileBody: C3D, OpenSim TRC/MOT/STO, subject files, CSV.

Everything returned is in SI units (metres, radians, newtons, seconds) with time as axis 0; millimetres and
degrees exist only inside the files.

The names below are loaded on first use (PEP 562): ``from mobilebody.io import read_c3d`` imports the C3D reader
then, while ``import mobilebody.io.vertical`` (or the command line's ``--help``) loads none of the readers.
"""

from __future__ import annotations

import importlib

from ..errors import InputFileError

__all__ = ["read_c3d", "write_c3d", "write_trial", "NewPoint", "read_trc", "read_mot", "Table", "read_subject",
           "subject_from_parameters", "write_csv", "read_trial"]

#: each lazily loaded name → the submodule that defines it
_HOMES = {"read_c3d": ".c3d", "write_c3d": ".c3d", "write_trial": ".c3d", "NewPoint": ".c3d",
          "read_trc": ".opensim", "read_mot": ".opensim", "Table": ".opensim",
          "read_subject": ".subject", "subject_from_parameters": ".subject", "write_csv": ".csv"}


def __getattr__(name: str):
    """A re-exported name, imported from its submodule on first use and kept in the package from then on."""
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(home, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


def read_trial(path, **options):
    """Read a marker trial from a ``.c3d`` or ``.trc`` file (dispatch on the suffix)."""
    from pathlib import Path

    suffix = Path(path).suffix.lower()
    if suffix == ".c3d":
        # deferred: the package's names load on first use (PEP 562), and a C3D trial needs only the C3D reader
        from . import read_c3d

        return read_c3d(path, **options)
    if suffix == ".trc":
        # deferred: the package's names load on first use (PEP 562), and a TRC trial needs only the OpenSim reader
        from . import read_trc

        return read_trc(path)
    if not Path(path).exists():
        raise InputFileError(path, "file not found")
    raise InputFileError(path, f"unknown trial file type {suffix!r} (expected .c3d or .trc)")
