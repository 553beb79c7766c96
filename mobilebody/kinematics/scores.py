"""Clinical gait scores: Gait Variable Scores, the Gait Profile Score and the Movement Analysis Profile.

As Baker et al. 2009 (Gait & Posture 30:265) define them:

- a gait cycle's **GVS** of one of the nine kinematic variables is the RMS difference, over 51 points (every 2 %
  of the cycle), between the variable and the reference population's mean curve;
- the **MAP** is the nine GVS per side (the three pelvic ones once, from the left side), each the mean over the
  trial's or session's cycles of that side;
- a side's **GPS** is the RMS of its nine MAP values (the pelvis from that side's cycles), the **overall GPS** the
  RMS of the fifteen (pelvis once, from the left).

pyCGM2 (``Processing/scores.py``) differs in the last step: its GPS is the *mean* of a cycle's GVS, not their RMS,
so it reads lower whenever the GVS differ (the mean never exceeds the RMS); it also averages the per-cycle GPS.
Scores are held in radians (SI inside); the report and the archive show degrees.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..io.normative import Normative
from ..preprocess.gait import normalise

__all__ = ["GPS_VARIABLES", "PELVIC_VARIABLES", "GaitScores", "gait_scores", "variable_curves"]

#: the nine kinematic variables of the GPS: (name, Vicon angle without side, component X/Y/Z = 0/1/2)
GPS_VARIABLES = (("pelvic tilt", "PelvisAngles", 0), ("pelvic obliquity", "PelvisAngles", 1),
                 ("pelvic rotation", "PelvisAngles", 2), ("hip flexion", "HipAngles", 0),
                 ("hip abduction", "HipAngles", 1), ("hip rotation", "HipAngles", 2),
                 ("knee flexion", "KneeAngles", 0), ("ankle dorsiflexion", "AnkleAngles", 0),
                 ("foot progression", "FootProgressAngles", 2))
PELVIC_VARIABLES = tuple(name for name, angle, _ in GPS_VARIABLES if angle == "PelvisAngles")
#: Baker's 51 points: every 2 % of a cycle normalised to 101 points
_GPS_POINTS = slice(0, 101, 2)


@dataclass(frozen=True)
class GaitScores:
    """GVS per cycle, MAP and GPS of a trial or a session against a :class:`~mobilebody.io.normative.Normative` (rad).

    ``gvs[side]`` is ``(cycles, 9)`` in the order of :data:`GPS_VARIABLES` (NaN where a cycle lacks the
    variable); ``map[side]`` the mean over cycles ``(9,)``; ``gps[side]`` the side's GPS, ``overall_gps`` the
    fifteen-variable one; ``cycle_gps[side]`` each cycle's GPS (RMS of its nine GVS), for the spread."""

    normative: str
    gvs: Mapping[str, np.ndarray]
    map: Mapping[str, np.ndarray]
    gps: Mapping[str, float]
    overall_gps: float
    cycle_gps: Mapping[str, np.ndarray]

    @property
    def variables(self) -> tuple[str, ...]:
        return tuple(name for name, _, _ in GPS_VARIABLES)

    def overall_variables(self) -> list[tuple[str, str, float]]:
        """The fifteen (side, variable, MAP value) of the overall GPS: pelvis once (left), the rest per side."""
        out = []
        for side in "LR":
            for k, name in enumerate(self.variables):
                if side == "R" and name in PELVIC_VARIABLES:
                    continue
                out.append((side, name, float(self.map[side][k])))
        return out


def variable_curves(angles: Mapping[str, np.ndarray], spans: Mapping[str, list[tuple[int, int]]]
                    ) -> dict[str, np.ndarray]:
    """The nine GPS variables per side over each cycle: side → ``(cycles, 101, 9)`` (rad)."""
    out = {}
    for side in "LR":
        columns = [normalise(angles[f"{side}{angle}"][:, component], spans[side])
                   for _, angle, component in GPS_VARIABLES]
        out[side] = np.stack(columns, axis=-1) if spans[side] else np.zeros((0, 101, len(GPS_VARIABLES)))
    return out


def _rms(values: np.ndarray, axis: int) -> np.ndarray:
    return np.sqrt(np.mean(np.square(values), axis=axis))


def _nanmean(values: np.ndarray) -> np.ndarray:
    """Mean over axis 0 ignoring NaN; NaN where every entry is (no warning)."""
    count = np.isfinite(values).sum(axis=0)
    total = np.nansum(values, axis=0)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def gait_scores(curves: Mapping[str, np.ndarray], normative: Normative) -> GaitScores:
    """GVS, MAP and GPS (Baker et al. 2009) of cycle curves ``side → (cycles, 101, 9)`` from
    :func:`variable_curves` (several trials' cycles stacked give the session's scores)."""
    reference = np.stack([normative.variable(angle, component)[0] for _, angle, component in GPS_VARIABLES], axis=-1)
    gvs, mapped, gps, cycle_gps = {}, {}, {}, {}
    for side in "LR":
        if curves[side].shape[0] == 0:
            empty = np.zeros((0, len(GPS_VARIABLES)))
            gvs[side], cycle_gps[side], mapped[side] = empty, np.zeros(0), np.full(len(GPS_VARIABLES), np.nan)
            gps[side] = np.nan
            continue
        difference = curves[side][:, _GPS_POINTS, :] - reference[_GPS_POINTS]
        gvs[side] = _rms(difference, axis=1)                              # (cycles, 9)
        cycle_gps[side] = _rms(gvs[side], axis=1)                         # NaN when a variable is missing
        mapped[side] = _nanmean(gvs[side])
        gps[side] = float(_rms(mapped[side], axis=0))
    pelvic = [k for k, (name, _, _) in enumerate(GPS_VARIABLES) if name in PELVIC_VARIABLES]
    right = [k for k in range(len(GPS_VARIABLES)) if k not in pelvic]
    fifteen = np.concatenate([mapped["L"], mapped["R"][right]])
    return GaitScores(normative.name, gvs, mapped, gps, float(_rms(fifteen, axis=0)), cycle_gps)
