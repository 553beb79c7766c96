"""Gait events and gait-cycle normalisation.

Events, in order of preference: the C3D's own (``EVENT`` group, Nexus/Workstation), from force plates (vertical
force crossing 20 N, the foot nearest the COP), or from marker kinematics (Zeni et al. 2008: foot strike where the
heel is furthest ahead of the sacrum along the progression axis, foot off where the toe is furthest behind).
Cycles run from one foot strike to the next of the same side and are resampled to 0–100 % (101 points);
``spatiotemporal`` gives a side's cadence, speed, stride and step, stance and double support over its cycles.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.signal import find_peaks

from ..constants import CONTACT_THRESHOLD
from ..trial import Trial

__all__ = ["GaitEvents", "gait_events", "cycles", "stance", "strike_impacts", "normalise", "mean_sd", "SpatioTemporal",
           "spatiotemporal"]


@dataclass(frozen=True)
class GaitEvents:
    """Foot strikes and foot offs per side as sample indices, and where they came from."""

    strikes: dict
    offs: dict
    source: str


def _progression_axis(trial: Trial) -> np.ndarray:
    labels = [n for n in ("LASI", "RASI") if n in trial.labels
              and np.isfinite(trial.markers[:, trial.labels.index(n), 0]).any()]
    block = trial.marker_set(labels) if labels else trial.markers
    path = block[:, 0]
    for j in range(1, block.shape[1]):      # the first available marker per frame
        path = np.where(np.isfinite(path), path, block[:, j])
    ok = np.isfinite(path).all(axis=1)
    travel = path[ok][-1] - path[ok][0] if ok.sum() > 1 else np.array([1.0, 0, 0])
    axis = np.zeros(3)
    k = int(np.argmax(np.abs(travel[:2])))
    axis[k] = np.sign(travel[k]) or 1.0
    return axis


def _from_events(trial: Trial) -> GaitEvents | None:
    strikes = {s: [] for s in "LR"}
    offs = {s: [] for s in "LR"}
    for event in trial.events:
        side = {"Left": "L", "Right": "R"}.get(event.context)
        if side is None:
            continue
        index = trial.index(event.frame)
        if not 0 <= index < trial.n_frames:
            continue
        if "Strike" in event.label:
            strikes[side].append(index)
        elif "Off" in event.label:
            offs[side].append(index)
    if not any(strikes.values()):
        return None
    return GaitEvents({s: np.array(sorted(v), int) for s, v in strikes.items()},
                      {s: np.array(sorted(v), int) for s, v in offs.items()}, "C3D events")


def _from_kinematics(trial: Trial) -> GaitEvents | None:
    axis = _progression_axis(trial)
    def present(name):
        return name in trial.labels and np.isfinite(trial.markers[:, trial.labels.index(name), 0]).any()

    if present("SACR"):
        sacrum = trial.marker("SACR")
    elif {"LPSI", "RPSI"} <= set(trial.labels):
        sacrum = 0.5 * (trial.marker("LPSI") + trial.marker("RPSI"))
    else:
        return None
    strikes, offs = {}, {}
    distance = max(int(0.5 * trial.rate), 1)
    for s in "LR":
        if not (present(s + "HEE") and present(s + "TOE")):
            return None
        heel = (trial.marker(s + "HEE") - sacrum) @ axis
        toe = (trial.marker(s + "TOE") - sacrum) @ axis
        strikes[s] = find_peaks(np.nan_to_num(heel, nan=-np.inf), distance=distance, prominence=0.05)[0]
        offs[s] = find_peaks(np.nan_to_num(-toe, nan=-np.inf), distance=distance, prominence=0.05)[0]
    if not any(len(v) for v in strikes.values()):
        return None
    return GaitEvents(strikes, offs, "marker kinematics (Zeni 2008)")


def _from_plates(trial: Trial) -> dict | None:
    """Strikes and offs on the force plates: vertical force crossing 20 N, side of the heel nearest the COP."""
    plates = trial.force_plates_at_marker_rate() if trial.force_plates is not None else None
    if plates is None or not all(s + "HEE" in trial.labels for s in "LR"):
        return None
    found = {"strikes": {"L": [], "R": []}, "offs": {"L": [], "R": []}}
    for p in range(plates.n_plates):
        loaded = np.nan_to_num(plates.vertical_force[:, p]) > CONTACT_THRESHOLD
        edges = np.diff(loaded.astype(int))
        for k in np.flatnonzero(edges == 1) + 1:
            window = slice(k, min(k + int(0.1 * trial.rate), trial.n_frames))
            cop = np.nanmean(plates.cop[window, p], axis=0)
            distance = {s: np.nanmean(np.linalg.norm(trial.marker(s + "HEE")[window, :2] - cop[:2], axis=1))
                        for s in "LR"}
            side = min(distance, key=distance.get)
            if not np.isfinite(distance[side]) or distance[side] > 0.3:
                continue
            found["strikes"][side].append(int(k))
            after = np.flatnonzero(edges[k:] == -1)
            if after.size:
                found["offs"][side].append(int(k + after[0] + 1))
    return found


def gait_events(trial: Trial, *, prefer: str = "c3d") -> GaitEvents:
    """Foot strikes and offs: the C3D's own events if present (``prefer="c3d"``); else marker kinematics, with
    the strikes and offs seen by the force plates taking the place of the kinematic ones within 0.15 s."""
    if prefer == "c3d":
        found = _from_events(trial)
        if found is not None:
            return found
    found = _from_kinematics(trial)
    plates = _from_plates(trial) if prefer in ("c3d", "plates") else None
    if found is not None and plates is not None and any(plates["strikes"].values()):
        tolerance = 0.15 * trial.rate
        merged = {}
        for key in ("strikes", "offs"):
            merged[key] = {}
            for s in "LR":
                kinematic = list(getattr(found, key)[s])
                for event in plates[key][s]:
                    kinematic = [k for k in kinematic if abs(k - event) > tolerance] + [event]
                merged[key][s] = np.array(sorted(kinematic), int)
        found = GaitEvents(merged["strikes"], merged["offs"], "force plates + marker kinematics")
    if found is None:
        return GaitEvents({"L": np.array([], int), "R": np.array([], int)},
                          {"L": np.array([], int), "R": np.array([], int)}, "none")
    return found


def cycles(events: GaitEvents, side: str, max_length: int | None = None) -> list[tuple[int, int]]:
    """Gait cycles (first, last sample) from consecutive foot strikes of ``side``."""
    s = events.strikes[side]
    out = [(int(a), int(b)) for a, b in zip(s[:-1], s[1:]) if b > a]
    if max_length is not None:
        out = [(a, b) for a, b in out if b - a <= max_length]
    return out


def stance(events: GaitEvents, n_frames: int, margin: int = 0) -> dict:
    """Per side, (T,) bool: the foot is in stance — from each strike to the next off; before a side's first event
    the opposite of that event (an off first means the foot stood until then); widened by ``margin`` samples at
    each end.  A side without events is in stance throughout (nothing says it swings)."""
    out = {}
    for side in "LR":
        marks = sorted([(int(i), True) for i in events.strikes[side]] + [(int(i), False) for i in events.offs[side]])
        if not marks:
            out[side] = np.ones(n_frames, bool)
            continue
        on = np.zeros(n_frames, bool)
        on[:max(marks[0][0], 0)] = not marks[0][1]
        for (i, standing), (j, _) in zip(marks, marks[1:] + [(n_frames, False)]):
            on[max(i, 0):min(j, n_frames)] = standing
        if margin > 0:
            on = np.convolve(on.astype(float), np.ones(2 * margin + 1), mode="same") > 0
        out[side] = on
    return out


def strike_impacts(events: GaitEvents, labels, n_frames: int) -> np.ndarray:
    """Impact samples (T, N) for the smoother (``smooth(..., impacts=)``): each foot strike of a side, for the
    points whose label starts with that side's letter (``LHEE``, ``RTIB``, ``L_knee``: Plug-in-Gait's and most
    labs' naming); points of neither side have none."""
    impacts = np.zeros((n_frames, len(labels)), bool)
    for side in "LR":
        points = [j for j, name in enumerate(labels) if name[:1].upper() == side]
        frames = np.asarray(events.strikes[side], int)
        impacts[np.ix_(frames[(frames >= 0) & (frames < n_frames)], points)] = True
    return impacts


def normalise(values: np.ndarray, spans: list[tuple[int, int]], points: int = 101) -> np.ndarray:
    """Resample ``values`` (T, ...) over each span to ``points`` samples (0–100 %): (cycles, points, ...)."""
    values = np.asarray(values, dtype=float)
    out = np.full((len(spans), points) + values.shape[1:], np.nan)
    grid = np.linspace(0.0, 1.0, points)
    flat = values.reshape(values.shape[0], -1)
    for c, (a, b) in enumerate(spans):       # loop over cycles (a handful), vectorised over samples
        t = np.linspace(0.0, 1.0, b - a + 1)
        segment = flat[a:b + 1]
        resampled = np.stack([np.interp(grid, t, segment[:, j]) for j in range(flat.shape[1])], axis=-1)
        out[c] = resampled.reshape((points,) + values.shape[1:])
    return out


def mean_sd(normalised: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard deviation over cycles (axis 0), NaN-aware."""
    if normalised.shape[0] == 0:
        shape = normalised.shape[1:]
        return np.full(shape, np.nan), np.full(shape, np.nan)
    return np.nanmean(normalised, axis=0), (np.nanstd(normalised, axis=0) if normalised.shape[0] > 1
                                            else np.zeros(normalised.shape[1:]))


@dataclass(frozen=True)
class SpatioTemporal:
    """One side's spatio-temporal parameters, means over its gait cycles (SI: s, m, m/s; percentages of the cycle).

    ``cadence`` is in steps per minute (two steps per stride), as clinicians read it; ``cycles`` is how many
    cycles the means are over (0: every field NaN).
    """

    side: str
    cycles: int
    stride_time: float
    stride_length: float
    step_time: float
    step_length: float
    cadence: float
    speed: float
    stance_percent: float
    double_support_percent: float

    #: the fields with their units, in the order tables list them
    FIELDS = (("cadence", "steps/min"), ("speed", "m/s"), ("stride_time", "s"), ("stride_length", "m"),
              ("step_time", "s"), ("step_length", "m"), ("stance_percent", "%"), ("double_support_percent", "%"))


def _first_after(times: np.ndarray, after: int, before: int) -> float:
    """The first event in ``times`` in ``[after, before)``, NaN when there is none."""
    inside = times[(times >= after) & (times < before)]
    return float(inside[0]) if inside.size else np.nan


def spatiotemporal(trial: Trial, events: GaitEvents, side: str, max_length: int | None = None) -> SpatioTemporal:
    """Spatio-temporal parameters of ``side`` from its gait cycles (strike to strike) and the heel markers.

    Stride length is the heel's horizontal travel between the cycle's two strikes; step length the distance along
    the progression axis from the other heel at its last strike to this heel at this side's strike (Nexus's
    definition: the two steps add up to the stride), step time the time between those strikes.  Stance is strike to this side's foot off; double support the two spans in the
    cycle with both feet down (this strike to the other side's off, the other's strike to this side's off)."""
    other = "R" if side == "L" else "L"
    spans = cycles(events, side, max_length)
    heel = trial.marker(side + "HEE") if side + "HEE" in trial.labels else None
    other_heel = trial.marker(other + "HEE") if other + "HEE" in trial.labels else None
    axis = _progression_axis(trial)
    rows = []
    for a, b in spans:     # a handful of cycles per trial
        duration = (b - a) / trial.rate
        off = _first_after(events.offs[side], a, b)
        other_off = _first_after(events.offs[other], a, b)
        other_strike = _first_after(events.strikes[other], a, b)
        before = events.strikes[other][(events.strikes[other] < b) & (events.strikes[other] > a)]
        step_time = (b - before[-1]) / trial.rate if before.size else np.nan
        stride_length = step_length = np.nan
        if heel is not None:
            stride_length = float(np.linalg.norm(heel[b, :2] - heel[a, :2]))
            if other_heel is not None and before.size:
                step_length = float((heel[b] - other_heel[before[-1]]) @ axis)
        stance = (off - a) / (b - a) * 100.0
        double = ((other_off - a) + (off - other_strike)) / (b - a) * 100.0
        rows.append((duration, stride_length, step_time, step_length, stance, double))
    if not rows:
        return SpatioTemporal(side, 0, *([np.nan] * 8))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)      # a parameter no cycle has stays NaN
        stride_time, stride_length, step_time, step_length, stance, double = np.nanmean(np.array(rows), axis=0)
    return SpatioTemporal(side, len(rows), float(stride_time), float(stride_length), float(step_time),
                          float(step_length), float(120.0 / stride_time), float(stride_length / stride_time), float(stance),
                          float(double))
