"""Input and output at the boundary of MobileBody: C3D, OpenSim TRC/MOT/STO, subject files, CSV.

Everything returned is in SI units (metres, radians, newtons, seconds) with time as axis 0; millimetres and
degrees exist only inside the files.
"""

from ..errors import InputFileError
from .c3d import NewPoint, read_c3d, write_c3d, write_trial
from .csv import write_csv
from .opensim import Table, read_mot, read_trc
from .subject import read_subject, subject_from_parameters

__all__ = ["read_c3d", "write_c3d", "write_trial", "NewPoint", "read_trc", "read_mot", "Table", "read_subject",
           "subject_from_parameters", "write_csv", "read_trial"]


def read_trial(path, **options):
    """Read a marker trial from a ``.c3d`` or ``.trc`` file (dispatch on the suffix)."""
    from pathlib import Path

    suffix = Path(path).suffix.lower()
    if suffix == ".c3d":
        return read_c3d(path, **options)
    if suffix == ".trc":
        return read_trc(path)
    if not Path(path).exists():
        raise InputFileError(path, "file not found")
    raise InputFileError(path, f"unknown trial file type {suffix!r} (expected .c3d or .trc)")
