"""Force-platform decoding from C3D analog channels (``FORCE_PLATFORM`` group), vectorised over samples.

Supported ``TYPE`` values (C3D User Guide, "Force platform types"):

* 1 — six channels ``Fx Fy Fz COPx COPy Tz`` (COP relative to the plate centre, free moment).
* 2 — six channels ``Fx Fy Fz Mx My Mz`` about the transducer origin (AMTI, Bertec, Vicon-exported plates).
* 3 — eight channels ``fx12 fx34 fy14 fy23 fz1 fz2 fz3 fz4`` of a Kistler plate; ``ORIGIN = (a, b, az0)``.
* 4 — as type 2 after multiplying the six raw channels by the 6 × 6 ``CAL_MATRIX``.

Conventions.  The plate axes follow from the corners (``x = c1 − c2``, ``y = c1 − c4``, ``z = x × y``, which
points down into the floor for the usual corner order).  In these axes the channels give the ground reaction
**on the subject** (equivalently, minus the load on the plate: a subject standing on a plate gives Fz < 0);
MobileBody returns that reaction rotated into the lab frame, so its vertical component is positive in stance.  ``ORIGIN`` locates the transducer origin
relative to the centre of the working surface; vendors disagree on its sign, so, as BTK and ezc3d do, the
vertical component is taken to point from the surface into the plate (a positive stored z is negated).
Moments in the analog channels are in newtons times the ``POINT:UNITS`` length (N·mm in millimetre files).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping

import numpy as np

from ..constants import CONTACT_THRESHOLD
from ..errors import C3DFormatError, DataQualityWarning, UnsupportedForcePlateError
from ..trial import ForcePlates, centre_of_pressure

__all__ = ["decode_force_plates", "plate_rotation", "SUPPORTED_TYPES"]

SUPPORTED_TYPES = (1, 2, 3, 4)
_CHANNELS_PER_TYPE = {1: 6, 2: 6, 3: 8, 4: 6}


def plate_rotation(corners: np.ndarray) -> np.ndarray:
    """``R_lab_plate`` from corners, shape (P, 4, 3) -> (P, 3, 3) (columns: plate x, y, z in lab axes)."""
    x = corners[:, 0] - corners[:, 1]
    y = corners[:, 0] - corners[:, 3]
    z = np.cross(x, y)
    y = np.cross(z, x)
    axes = [v / np.linalg.norm(v, axis=-1, keepdims=True) for v in (x, y, z)]
    return np.stack(axes, axis=-1)


def _param(group: Mapping, name: str, source: str):
    if name not in group:
        raise C3DFormatError(source, f"FORCE_PLATFORM:{name} is missing")
    return np.asarray(group[name]["value"])


def decode_force_plates(group: Mapping, analog: np.ndarray, analog_rate: float, length_scale: float,
                        source: str, threshold: float = CONTACT_THRESHOLD) -> ForcePlates | None:
    """Ground reaction wrenches of every used plate.

    Parameters
    ----------
    group : mapping
        The C3D ``FORCE_PLATFORM`` parameter group as ezc3d returns it (``{name: {"value": ...}}``).
    analog : ndarray, shape (Ta, C)
        Scaled analog channels.
    analog_rate : float, Hz
    length_scale : float
        Metres per ``POINT:UNITS`` length unit (0.001 for mm).
    source : str
        File name for error messages.
    threshold : float, N
        COP is NaN where the normal force is below this.

    Returns
    -------
    ForcePlates or None
        None when the file declares no plate (``USED = 0`` or no group).
    """
    used = _used_plates(group)
    if used == 0:
        return None
    types = _plate_types(group, used, source)
    corners_raw, origin_raw, channel = _plate_layout(group, used, source)
    corners = np.transpose(corners_raw[:, :, :used], (2, 1, 0)) * length_scale      # (P, 4, 3) m
    _check_corners(corners, source)
    origin = origin_raw[:, :used].T * length_scale                                  # (P, 3) m
    rotation = plate_rotation(corners)
    centre = corners.mean(axis=1)
    n_samples = analog.shape[0]
    force_plate = np.empty((n_samples, used, 3))
    moment_plate = np.empty((n_samples, used, 3))
    for p in range(used):  # loop over plates (a handful), never over samples
        kind = int(types[p])
        ch = _plate_channels(analog, channel, p, _CHANNELS_PER_TYPE[kind], source)
        offset = _transducer_offset(origin[p], kind)
        if kind == 1:
            f, m = _type1_wrench(ch, length_scale)
        elif kind == 3:
            f, m = _type3_wrench(ch, offset)
        else:
            if kind == 4:
                ch = _calibrated(ch, group, p, used, source)
            f, m = _type2_wrench(ch, offset, length_scale)
        force_plate[:, p] = f
        moment_plate[:, p] = m
    force = np.einsum("pij,tpj->tpi", rotation, force_plate)
    moment = np.einsum("pij,tpj->tpi", rotation, moment_plate)
    cop, free_moment = centre_of_pressure(force, moment, centre, rotation, threshold)
    return ForcePlates(force, moment, cop, free_moment, corners, centre, rotation, origin,
                       tuple(int(t) for t in types[:used]), float(analog_rate), float(threshold))


def _used_plates(group: Mapping) -> int:
    """``FORCE_PLATFORM:USED``; 0 when the group or the parameter is absent or empty."""
    if not group or "USED" not in group:
        return 0
    return int(np.asarray(group["USED"]["value"]).ravel()[0]) if np.size(group["USED"]["value"]) else 0


def _plate_types(group: Mapping, used: int, source: str) -> np.ndarray:
    """``FORCE_PLATFORM:TYPE`` as integers, after checking that every used plate has a type this module decodes."""
    types = np.asarray(_param(group, "TYPE", source)).astype(int).ravel()
    if types.size < used:
        raise C3DFormatError(source, f"FORCE_PLATFORM:TYPE lists {types.size} plates, USED says {used}")
    for p in range(used):
        if types[p] not in SUPPORTED_TYPES:
            raise UnsupportedForcePlateError(
                source, f"force plate {p + 1} has TYPE {types[p]}, which MobileBody cannot decode "
                        f"(supported: {', '.join(map(str, SUPPORTED_TYPES))})")
    return types


#: the edge lengths a force plate's working surface has, m (a 10 cm pressure tile to a 5 m walkway)
PLATE_EDGE_RANGE = (0.05, 5.0)


def _check_corners(corners: np.ndarray, source: str) -> None:
    """Warn about plates whose corners no laboratory has (their wrenches are decoded, but not to be trusted)."""
    edges = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2)            # (P, 4)
    low, high = PLATE_EDGE_RANGE
    for p in np.flatnonzero(~((edges >= low) & (edges <= high)).all(axis=1) | ~np.isfinite(edges).all(axis=1)):
        warnings.warn(f"{source}: force plate {p + 1}: FORCE_PLATFORM:CORNERS give edges of "
                      f"{', '.join(f'{e * 1000:.4g}' for e in edges[p])} mm (a plate's edges are "
                      f"{low * 1000:g}-{high * 1000:g} mm): its forces and centre of pressure are not to be trusted",
                      DataQualityWarning, stacklevel=4)


def _plate_layout(group: Mapping, used: int, source: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``CORNERS`` (3, 4, P), ``ORIGIN`` (3, P) and ``CHANNEL`` (n, P) as stored, in file units.

    A file with a single plate may store them without the plate axis; it is added back so that every plate is
    indexed the same way.
    """
    corners_raw = _param(group, "CORNERS", source)
    origin_raw = _param(group, "ORIGIN", source)
    channel = _param(group, "CHANNEL", source).astype(int)
    if corners_raw.ndim == 2:
        corners_raw = corners_raw[..., None]
    if origin_raw.ndim == 1:
        origin_raw = origin_raw[:, None]
    if channel.ndim == 1:
        channel = channel[:, None]
    if corners_raw.shape[:2] != (3, 4) or corners_raw.shape[2] < used:
        raise C3DFormatError(source, f"FORCE_PLATFORM:CORNERS has shape {corners_raw.shape}, expected (3, 4, {used})")
    if origin_raw.shape[0] != 3 or origin_raw.shape[1] < used:
        raise C3DFormatError(source, f"FORCE_PLATFORM:ORIGIN has shape {origin_raw.shape}, expected (3, {used})")
    if channel.shape[1] < used:
        raise C3DFormatError(source, f"FORCE_PLATFORM:CHANNEL has {channel.shape[1]} columns, USED says {used}")
    return corners_raw, origin_raw, channel


def _plate_channels(analog: np.ndarray, channel: np.ndarray, p: int, n_channels: int, source: str) -> np.ndarray:
    """The ``n_channels`` analog columns of plate ``p`` (0-based), shape (Ta, n_channels)."""
    idx = channel[:n_channels, p] - 1
    if channel.shape[0] < n_channels or (idx < 0).any() or (idx >= analog.shape[1]).any():
        raise C3DFormatError(source, f"force plate {p + 1}: FORCE_PLATFORM:CHANNEL {channel[:, p].tolist()} "
                                     f"does not point to {n_channels} of the {analog.shape[1]} analog channels")
    return analog[:, idx]


def _transducer_offset(origin: np.ndarray, kind: int) -> np.ndarray:
    """Transducer offset of one plate in plate axes, its vertical component pointing from the surface down into
    the plate (see the module docstring).  TYPE 1 channels give the COP on the surface and do not use it."""
    offset = origin.copy()
    if kind in (2, 3, 4) and offset[2] > 0:
        offset = -offset
    return offset


def _type1_wrench(ch: np.ndarray, length_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Force and moment about the surface centre, in plate axes, from ``Fx Fy Fz COPx COPy Tz``."""
    n_samples = ch.shape[0]
    f = ch[:, 0:3]
    cop = np.column_stack([ch[:, 3] * length_scale, ch[:, 4] * length_scale, np.zeros(n_samples)])
    tz = np.column_stack([np.zeros(n_samples), np.zeros(n_samples), ch[:, 5] * length_scale])
    m = np.cross(cop, f) + tz  # moment about the surface centre
    return f, m


def _type3_wrench(ch: np.ndarray, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Force and moment about the surface centre, in plate axes, from the eight Kistler channels."""
    a, b, az0 = offset
    fx12, fx34, fy14, fy23, fz1, fz2, fz3, fz4 = ch.T
    f = np.column_stack([fx12 + fx34, fy14 + fy23, fz1 + fz2 + fz3 + fz4])
    # Kistler's formulas with the sensor spacings a, b taken in magnitude (their signs vary between
    # vendors' exports, the sensor layout does not)
    a, b = abs(a), abs(b)
    m = np.column_stack([b * (fz1 + fz2 - fz3 - fz4),
                         a * (-fz1 + fz2 + fz3 - fz4),
                         b * (-fx12 + fx34) + a * (fy14 - fy23)])
    m = m + np.cross(f, np.array([0.0, 0.0, az0]))
    return f, m


def _calibrated(ch: np.ndarray, group: Mapping, p: int, used: int, source: str) -> np.ndarray:
    """TYPE 4 channels of plate ``p`` through its 6 × 6 ``CAL_MATRIX``: the six TYPE 2 signals."""
    cal = np.asarray(_param(group, "CAL_MATRIX", source), dtype=float)
    if cal.ndim == 2:
        cal = cal[..., None]
    if cal.shape[:2] != (6, 6) or cal.shape[2] <= p:
        raise C3DFormatError(source, f"force plate {p + 1} (TYPE 4): FORCE_PLATFORM:CAL_MATRIX has "
                                     f"shape {cal.shape}, expected (6, 6, {used})")
    return ch @ cal[:, :, p].T


def _type2_wrench(ch: np.ndarray, offset: np.ndarray, length_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Force and moment about the surface centre, in plate axes, from ``Fx Fy Fz Mx My Mz`` about the transducer."""
    f = ch[:, 0:3]
    m = ch[:, 3:6] * length_scale
    # moment about the surface centre: M_c = M_o + F × (centre - transducer) = M_o + F × offset
    m = m + np.cross(f, offset)
    return f, m
