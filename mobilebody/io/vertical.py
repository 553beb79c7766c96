"""The lab's vertical axis: detected, or stated by the user, and every trial turned so that +Z is up.

MobileBody's models use Vicon's lab convention (+Z up).  Labs and formats differ: OpenSim's TRC and many BTS,
Qualisys and Motion Analysis set-ups are Y-up, some are X-up.  :func:`vertical_axis` finds the up axis from, in
order of trust, the user's statement, the ground reaction (the force on a standing or walking subject points
up), the named pelvis and foot markers (the pelvis is above the feet), and the markers' layout (a body is taller
than it is wide or deep over a frame; the floor is near zero so the body is on the positive side).
:func:`to_z_up` turns the trial by a quarter or half turn, which is exact in floating point, so a trial and its
rotated copy give identical results.
"""

from __future__ import annotations

import contextlib
import warnings
from dataclasses import dataclass, replace

import numpy as np

from ..constants import UP_AXES  # its home is NumPy-free: the command line's parser reads it
from ..errors import MobileBodyError
from ..trial import ForcePlates, Trial

__all__ = ["UP_AXES", "VerticalAxis", "vertical_axis", "to_z_up", "rotation_to_z_up", "turned_trial"]

_PELVIS = ("LASI", "RASI", "LPSI", "RPSI", "SACR")
_FEET = ("LTOE", "RTOE", "LHEE", "RHEE", "LANK", "RANK")
#: a loaded plate: force above this (N) counts as a subject on it
_LOADED = 100.0


@dataclass(frozen=True)
class VerticalAxis:
    """The lab's up axis (one of :data:`UP_AXES`) and why it was chosen."""

    axis: str
    reason: str


def rotation_to_z_up(axis: str) -> np.ndarray:
    """The proper rotation (entries 0 and ±1) that maps the lab axis ``axis`` onto +Z."""
    if axis not in UP_AXES:
        raise MobileBodyError(f"unknown up axis {axis!r}: one of {', '.join(UP_AXES)}")
    return {"z": np.eye(3),
            "-z": np.diag([1.0, -1.0, -1.0]),
            "y": np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]),
            "-y": np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]),
            "x": np.array([[0, 0, -1.0], [0, 1.0, 0], [1.0, 0, 0]]),
            "-x": np.array([[0, 0, 1.0], [0, 1.0, 0], [-1.0, 0, 0]])}[axis]


def _axis_name(vector: np.ndarray) -> str:
    k = int(np.argmax(np.abs(vector)))
    return ("" if vector[k] > 0 else "-") + "xyz"[k]


def _from_plates(plates: ForcePlates | None) -> VerticalAxis | None:
    if plates is None or plates.n_samples == 0:
        return None
    total = np.nansum(plates.force, axis=1)                      # (Ts, 3) on the subject
    loaded = np.linalg.norm(total, axis=1) > _LOADED
    if loaded.sum() < 10:
        return None
    mean = total[loaded].mean(axis=0)
    if np.max(np.abs(mean)) < 0.9 * np.linalg.norm(mean):
        return None
    return VerticalAxis(_axis_name(mean), f"the ground reaction on the subject points along "
                                          f"{_axis_name(mean)} ({np.linalg.norm(mean):.0f} N mean when loaded)")


def _from_markers(trial: Trial) -> VerticalAxis | None:
    pelvis = [trial.marker(n) for n in _PELVIS if n in trial.labels]
    feet = [trial.marker(n) for n in _FEET if n in trial.labels]
    if not pelvis or not feet:
        return None
    with _quiet():
        height = np.nanmean(np.nanmean(np.stack(pelvis), axis=0) - np.nanmean(np.stack(feet), axis=0), axis=0)
    if not np.all(np.isfinite(height)) or np.linalg.norm(height) < 0.3:
        return None
    return VerticalAxis(_axis_name(height), f"the pelvis markers are {np.linalg.norm(height) * 1000:.0f} mm "
                                            f"above the foot markers along {_axis_name(height)}")


def _from_layout(trial: Trial) -> VerticalAxis | None:
    markers = trial.markers
    if markers.shape[1] < 3 or not np.isfinite(markers).any():
        return None
    with _quiet():
        spread = np.nanmedian(np.nanmax(markers, axis=1) - np.nanmin(markers, axis=1), axis=0)
        k = int(np.nanargmax(spread))
        side = np.nanmedian(markers[..., k])
    vector = np.zeros(3)
    vector[k] = 1.0 if side >= 0 else -1.0
    return VerticalAxis(_axis_name(vector), f"the markers span most along {'xyz'[k]} in a frame "
                                            f"({spread[k] * 1000:.0f} mm), on its "
                                            f"{'positive' if side >= 0 else 'negative'} side")


@contextlib.contextmanager
def _quiet():
    """All-NaN slices are expected here (missing markers): no RuntimeWarning."""
    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def vertical_axis(trial: Trial, up: str | None = None) -> VerticalAxis:
    """The lab's up axis: ``up`` if given, else from the plates, the named markers or the markers' layout."""
    if up is not None:
        rotation_to_z_up(up)
        return VerticalAxis(up, "given (--up)")
    for detect in (lambda: _from_plates(trial.force_plates), lambda: _from_markers(trial),
                   lambda: _from_layout(trial)):
        found = detect()
        if found is not None:
            return found
    return VerticalAxis("z", "no plates or markers to tell: the C3D convention (+Z up)")


def _turned(rotation: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """``vectors @ rotation.T`` in an array laid out as ``vectors`` (numpy's reductions round by memory layout, so
    a turned copy of a trial gives the original's numbers to the last bit only with the same strides)."""
    out = np.empty_like(vectors)
    np.matmul(vectors, rotation.T, out=out)
    return out


def to_z_up(trial: Trial, axis: str) -> Trial:
    """``trial`` turned so that the lab axis ``axis`` is +Z: markers, plates (wrenches, COP, corners, plate axes).

    The plates' ``origin`` is in plate axes and stays.  A trial already Z-up is returned as it is."""
    if axis == "z":
        return trial
    return turned_trial(trial, rotation_to_z_up(axis))


def turned_trial(trial: Trial, rotation: np.ndarray) -> Trial:
    """``trial`` in lab axes turned by ``rotation`` (new = rotation @ old): markers, plates (wrenches, COP, corners,
    plate axes); ``lab_rotation`` records the turn."""
    plates = trial.force_plates
    if plates is not None:
        plates = replace(plates, force=_turned(rotation, plates.force), moment=_turned(rotation, plates.moment),
                         cop=_turned(rotation, plates.cop), free_moment=_turned(rotation, plates.free_moment),
                         corners=_turned(rotation, plates.corners), centre=_turned(rotation, plates.centre),
                         rotation=np.einsum("ij,pjk->pik", rotation, plates.rotation))
    applied = rotation if trial.lab_rotation is None else rotation @ trial.lab_rotation
    return replace(trial, markers=_turned(rotation, trial.markers), force_plates=plates, lab_rotation=applied)
