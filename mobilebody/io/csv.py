"""CSV writing of time series (one row per frame), written atomically."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ._atomic import atomic_output

__all__ = ["write_csv"]


def write_csv(path: str | Path, columns: Mapping[str, np.ndarray], *, precision: int = 6) -> Path:
    """Write equally long 1-D arrays as CSV columns, in the mapping's order; NaN is written as an empty field.

    Parameters
    ----------
    columns : mapping of str to ndarray, shape (T,)
        Column name to values (integers are written without decimals).
    precision : int
        Significant digits of floating-point values.
    """
    path = Path(path)
    names = list(columns)
    arrays = [np.asarray(columns[name]) for name in names]
    lengths = {a.shape for a in arrays}
    if len(lengths) > 1 or any(a.ndim != 1 for a in arrays):
        shapes = {name: a.shape for name, a in zip(names, arrays)}
        raise ValueError(f"Expected 1-D columns of equal length, got shapes {shapes}")
    for name in names:
        if "," in name or "\n" in name:
            raise ValueError(f"Column name {name!r} must not contain commas or newlines")
    n = arrays[0].shape[0] if arrays else 0
    text_columns = []
    for a in arrays:
        if np.issubdtype(a.dtype, np.integer):
            text_columns.append([str(int(v)) for v in a])
        else:
            text_columns.append(["" if not np.isfinite(v) else f"{v:.{precision}g}" for v in a.astype(float)])
    with atomic_output(path) as temporary:
        with open(temporary, "w", encoding="utf-8", newline="\n") as handle:
            handle.write(",".join(names) + "\n")
            for i in range(n):
                handle.write(",".join(col[i] for col in text_columns) + "\n")
    return path
