"""The outputs of ``mobilebody foot``: the identified feet (JSON), their stance curves (CSV) and the hind-foot
angle measured against simulated (PNG), written as one set."""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..io import write_csv
from ..io._atomic import OutputSet
from ..model.foot import FootIdentification, StanceData, contact_forces, geometry
from ..model.foot_spatial import POSE_VALUES, SpatialIdentification

__all__ = ["FootStance", "FOOT_OUTPUTS", "foot_outputs", "write_foot", "foot_lines"]

#: what ``mobilebody foot`` writes into its output folder
FOOT_OUTPUTS = ("foot_parameters.json", "foot_stance.csv", "foot_hind_angle.png")


@dataclass(frozen=True)
class FootStance:
    """One foot identified from its plate stance (eq. 25): the stance data, the fit and its contact forces (N)."""

    side: str
    stance: StanceData
    fit: FootIdentification
    spatial: SpatialIdentification | None = None     # eq. 25 in 3-D over the same instants

    @property
    def contact(self) -> tuple[np.ndarray, np.ndarray]:
        """Hind- and fore-foot contact forces at the fitted poses, N."""
        points = geometry(self.fit.foot, np.column_stack([self.stance.ankle_x, self.fit.pose[:, 0]]),
                          self.fit.pose[:, 1], self.fit.pose[:, 2])
        return contact_forces(self.fit.foot, points)


def foot_outputs(out_dir: str | Path) -> list[Path]:
    return [Path(out_dir) / name for name in FOOT_OUTPUTS]


def _document(feet: Sequence[FootStance], motion: str, static: str) -> dict:
    document = {"source": motion, "static": static, "units": "SI (m, rad, N·m/rad)",
                "std": "null where the stance does not determine the parameter"}
    for foot in feet:
        fit = foot.fit
        document[foot.side] = {"parameters": dict(zip(fit.names, fit.foot.design(fit.names).tolist())),
                               "std": dict(zip(fit.names, [float(x) if np.isfinite(x) else None for x in fit.std])),
                               "hind_angle_rms_deg": float(np.degrees(fit.angle_rms)),
                               "ankle_height_rms_m": fit.height_rms, "instants": int(len(foot.stance.frames)),
                               "evaluations": fit.evaluations}
        if foot.spatial is not None:
            document[foot.side]["spatial"] = _spatial_document(foot.spatial)
    return document


def _spatial_document(fit: SpatialIdentification) -> dict:
    """Eq. 25 in 3-D: the six pose values' RMS (mm and deg; the held ones are the measurement's by construction),
    the parameters with their σ and the prior's, and what the stance leaves undetermined."""
    def finite(values):
        return [float(x) if np.isfinite(x) else None for x in values]

    return {"pose_rms": {k: float(v * (1000.0 if k.startswith("ankle") else np.degrees(1.0)))
                         for k, v in fit.pose_rms.items()},
            "pose_rms_units": {k: "mm" if k.startswith("ankle") else "deg" for k in POSE_VALUES},
            "held": list(fit.held), "parameters": dict(zip(fit.names, fit.foot.design(fit.names).tolist())),
            "std": dict(zip(fit.names, finite(fit.std))), "prior_std": dict(zip(fit.names, finite(fit.prior_std))),
            "radii_m": {"hind": fit.foot.hind_radius, "fore": fit.foot.fore_radius},
            "undetermined": list(fit.undetermined), "evaluations": fit.evaluations}


def _table(feet: Sequence[FootStance], trial, kinetics) -> dict[str, np.ndarray]:
    columns: dict[str, list] = {}
    for foot in feet:
        stance, fit, frames = foot.stance, foot.fit, foot.stance.frames
        hind, fore = foot.contact
        for name, values in (("frame", trial.frames[frames]), ("time", trial.time[frames]),
                             ("hind_angle_measured_deg", np.degrees(stance.hind_angle)),
                             ("hind_angle_simulated_deg", np.degrees(fit.pose[:, 1])),
                             ("fore_angle_simulated_deg", np.degrees(fit.pose[:, 2])),
                             ("ankle_height_measured_m", stance.height), ("ankle_height_simulated_m", fit.pose[:, 0]),
                             ("hind_contact_N", hind), ("fore_contact_N", fore),
                             ("grf_vertical_measured_N", kinetics.grf[foot.side][frames, 2]),
                             *_spatial_columns(foot),
                             ("right_foot", np.full(len(frames), int(foot.side == "R")))):
            columns.setdefault(name, []).extend(np.asarray(values).tolist())
    return {name: np.array(values) for name, values in columns.items()}


def _spatial_columns(foot: FootStance) -> list[tuple[str, np.ndarray]]:
    """The 3-D fit's measured and simulated ankle height, roll and pitch of K (NaN without one)."""
    n = len(foot.stance.frames)
    measured, simulated = ((foot.spatial.measured, foot.spatial.simulated) if foot.spatial is not None
                           else (np.full((n, 6), np.nan),) * 2)
    return [("ankle_height_measured_3d_m", measured[:, 2]), ("ankle_height_simulated_3d_m", simulated[:, 2]),
            ("roll_measured_3d_deg", np.degrees(measured[:, 3])),
            ("roll_simulated_3d_deg", np.degrees(simulated[:, 3])),
            ("pitch_measured_3d_deg", np.degrees(measured[:, 4])),
            ("pitch_simulated_3d_deg", np.degrees(simulated[:, 4]))]


def _figure(feet: Sequence[FootStance], trial):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 3.2 * len(feet)))
    for k, foot in enumerate(feet):
        ax = fig.add_subplot(len(feet), 1, k + 1)
        time = trial.time[foot.stance.frames]
        ax.plot(time, np.degrees(foot.stance.hind_angle), "k", lw=2, alpha=0.5, label="measured")
        ax.plot(time, np.degrees(foot.fit.pose[:, 1]), "tab:blue", ls="--", label="simulated (static equilibrium)")
        ax.set_ylabel(f"{foot.side} hind-foot angle (deg)")
        ax.legend(fontsize=7)
        ax.set_xlabel("time (s)")
    return fig


def write_foot(out_dir: str | Path, feet: Sequence[FootStance], trial, kinetics, motion: str, static: str,
               inputs: Iterable[str | Path | None] = ()) -> list[Path]:
    """``foot_parameters.json``, ``foot_stance.csv`` and ``foot_hind_angle.png`` in ``out_dir``, as one set."""
    paths = foot_outputs(out_dir)
    with OutputSet(paths, [motion, static, *inputs]) as out:
        out.stage(paths[0]).write_text(json.dumps(_document(feet, motion, static), indent=1) + "\n")
        write_csv(out.stage(paths[1]), _table(feet, trial, kinetics), precision=8)
        _figure(feet, trial).savefig(out.stage(paths[2]), format="png", dpi=100)
    return paths


def foot_lines(feet: Sequence[FootStance]) -> list[str]:
    lines = []
    for foot in feet:
        lines.append(f"{foot.side} foot: {len(foot.stance.frames)} stance instants, hind-foot angle RMS "
                     f"{np.degrees(foot.fit.angle_rms):.2f} deg, ankle height RMS {foot.fit.height_rms * 1000:.1f} mm")
        if foot.spatial is not None:
            r = foot.spatial.pose_rms
            mm = "/".join(f"{r[k] * 1000:.1f}" for k in ("ankle_x", "ankle_y", "ankle_z"))
            lines.append(f"{foot.side} foot in 3-D, eq. 25's six pose values RMS: ankle x/y/z {mm} mm, roll/pitch/"
                         f"yaw {np.degrees(r['roll']):.2f}/{np.degrees(r['pitch']):.2f}/{np.degrees(r['yaw']):.2f} deg "
                         f"(x, y and yaw held: friction carries them)")
    return lines
