"""Sizes checked before allocating: a file that declares (or inflates to) more than the machine should hold is
refused with one line, before any memory is taken.

The limit is :data:`MAX_ARRAY_BYTES` (2 GiB by default: a 30-minute C3D or a whole-leg MRI stack is well below),
overridable with the environment variable ``MOBILEBODY_MAX_BYTES`` (bytes) for larger data on larger machines.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

from ..errors import InputFileError

__all__ = ["MAX_ARRAY_BYTES", "max_bytes", "check_size", "npy_nbytes", "load_npy", "load_npz"]

#: default for the largest array or decompressed member a file may declare, bytes
MAX_ARRAY_BYTES = 2 * 1024 ** 3


def max_bytes() -> int:
    """The limit in force: ``MOBILEBODY_MAX_BYTES`` if set, else :data:`MAX_ARRAY_BYTES`."""
    value = os.environ.get("MOBILEBODY_MAX_BYTES")
    try:
        return int(value) if value else MAX_ARRAY_BYTES
    except ValueError:
        return MAX_ARRAY_BYTES


def check_size(path: str | Path, n_bytes: int, what: str) -> None:
    """Raise InputFileError if ``n_bytes`` exceed the limit."""
    limit = max_bytes()
    if n_bytes > limit:
        raise InputFileError(path, f"{what} would take {n_bytes / 1e9:.3g} GB, more than the limit of "
                                   f"{limit / 1e9:.3g} GB (set MOBILEBODY_MAX_BYTES to allow more)")


def npy_nbytes(handle) -> int:
    """The bytes an ``.npy`` stream's header declares (shape × item size), read from its header alone."""
    version = np.lib.format.read_magic(handle)
    reader = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
    if version not in reader:
        raise ValueError(f"unsupported .npy version {version}")
    shape, _, dtype = reader[version](handle)
    if dtype.hasobject:
        raise ValueError("the array holds Python objects (pickles are refused)")
    return int(np.prod(shape, dtype=object)) * dtype.itemsize


def load_npy(path: str | Path) -> np.ndarray:
    """``np.load`` of an ``.npy`` file after its declared size is checked (no pickles)."""
    try:
        with open(path, "rb") as handle:
            n_bytes = npy_nbytes(handle)
    except (ValueError, OSError, EOFError) as exc:
        raise InputFileError(path, f"not a readable .npy file ({exc})") from None
    check_size(path, n_bytes, "its array")
    return np.load(path, allow_pickle=False)


def load_npz(path: str | Path):
    """``np.load`` of an ``.npz`` archive after every member's declared and decompressed size is checked."""
    try:
        with zipfile.ZipFile(path) as archive:
            total = 0
            for info in archive.infolist():
                total += info.file_size
                if info.filename.endswith(".npy"):
                    with archive.open(info) as member:
                        declared = npy_nbytes(member)
                    check_size(path, declared, f"its array {info.filename[:-4]!r}")
            check_size(path, total, "its decompressed content")
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        raise InputFileError(path, f"not a readable .npz archive ({exc})") from None
    return np.load(path, allow_pickle=False)
