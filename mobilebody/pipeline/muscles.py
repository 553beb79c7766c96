"""The muscle job: an OpenSim model and a motion in, muscle lengths, moment arms, forces and joint loads out.

``osim_job`` reads what OpenSim's StaticOptimization and JointReaction tools read (model, coordinates ``.mot``/``.sto``,
optionally a force set of reserve/residual actuators, ground reactions and their ExternalLoads ``.xml``);
``run_muscles`` analyses it (geometry always; static optimisation and joint reactions when there are loads);
``write_muscle_outputs`` writes the CSVs, all or none.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputFileError, MobileBodyError
from ..io._atomic import OutputSet
from ..io.csv import write_csv
from ..io.opensim import read_external_loads, read_mot
from ..io.osim import OsimModel, read_force_set, read_osim
from ..model.muscles.analysis import MuscleAnalysis, StaticOptimisationFailed, muscle_analysis
from ..model.muscles.dynamics import CoordinateKinematics, ExternalLoads, coordinate_kinematics, external_loads
from ..model.muscles.paths import MuscleGeometry, muscle_geometry, muscle_paths
from ..model.muscles.skeleton import skeleton

__all__ = ["MuscleJob", "MuscleResult", "osim_job", "run_muscles", "write_muscle_outputs", "muscle_output_names",
           "contact_force_bw"]


@dataclass(frozen=True)
class MuscleJob:
    """A model (its actuators included) and a motion at the analysed times, with the external loads if any."""

    model: OsimModel
    kinematics: CoordinateKinematics
    loads: ExternalLoads | None
    inputs: tuple[Path, ...]

    @property
    def body_weight(self) -> float:
        """The model's weight (N): its total mass under its gravity."""
        return float(sum(b.mass for b in self.model.bodies) * np.linalg.norm(self.model.gravity))


@dataclass(frozen=True)
class MuscleResult:
    """The geometry of every frame, and the static optimisation and joint reactions when the job has loads."""

    job: MuscleJob
    geometry: MuscleGeometry
    analysis: MuscleAnalysis | None


def _times(table_time: np.ndarray, start: float | None, end: float | None, step: int) -> np.ndarray:
    if step < 1:
        raise ValueError(f"the frame step must be at least 1, not {step}")
    first = table_time[0] if start is None else start
    last = table_time[-1] if end is None else end
    chosen = table_time[(table_time >= first - 1e-9) & (table_time <= last + 1e-9)][::step]
    if chosen.size == 0:
        raise ValueError(f"no frames between {first:.3f} and {last:.3f} s (the motion spans "
                         f"{table_time[0]:.3f}–{table_time[-1]:.3f} s)")
    return chosen


def osim_job(model_path: str | Path, coordinates_path: str | Path, *, grf: str | Path | None = None,
             external_loads_path: str | Path | None = None, force_sets: Sequence[str | Path] = (),
             start: float | None = None, end: float | None = None, step: int = 1) -> MuscleJob:
    """Read a muscle job from OpenSim files: frames of the coordinates table from ``start`` to ``end`` (s), every
    ``step``-th (OpenSim's ``step_interval``); ``force_sets`` are appended to the model's actuators."""
    if (grf is None) != (external_loads_path is None):
        raise MobileBodyError("ground reactions need both --grf (the .mot) and --external-loads (the .xml that "
                              "assigns its columns to bodies)")
    model = read_osim(model_path)
    for path in force_sets:
        model = model.with_actuators(read_force_set(path))
    table = read_mot(coordinates_path)
    known = {c.name for c in model.coordinates}
    if not known & {c.split("/")[-2] if c.endswith("/value") else c for c in table.columns}:
        raise InputFileError(coordinates_path, f"none of its columns is a coordinate of {Path(model_path).name}")
    try:
        times = _times(table.time, start, end, step)
    except ValueError as error:
        raise InputFileError(coordinates_path, str(error)) from None
    kinematics = coordinate_kinematics(model, table, times)
    loads = None
    if grf is not None:
        forces, _ = read_external_loads(external_loads_path)
        loads = external_loads(read_mot(grf), forces, skeleton(model), times)
    inputs = tuple(Path(p) for p in (model_path, coordinates_path, grf, external_loads_path, *force_sets) if p)
    return MuscleJob(model, kinematics, loads, inputs)


def run_muscles(job: MuscleJob) -> MuscleResult:
    """Geometry of every frame; with loads, static optimisation and joint reactions as well."""
    paths = muscle_paths(job.model)
    if job.loads is None:
        return MuscleResult(job, muscle_geometry(paths, job.kinematics.q, job.kinematics.u), None)
    try:
        analysis = muscle_analysis(job.model, job.kinematics, job.loads, paths=paths)
    except StaticOptimisationFailed as error:
        raise MobileBodyError(str(error)) from None
    return MuscleResult(job, analysis.geometry, analysis)


def muscle_output_names(with_loads: bool) -> tuple[str, ...]:
    """The CSV files a run writes."""
    geometry = ("muscle_lengths.csv", "muscle_speeds.csv", "moment_arms.csv")
    return geometry + (("inverse_dynamics.csv", "muscle_forces.csv", "activations.csv", "joint_reactions.csv")
                       if with_loads else ())


def contact_force_bw(result: MuscleResult) -> dict[str, np.ndarray]:
    """Each reported joint's reaction force magnitude (T,) in body weights: the joint contact force."""
    reactions = result.analysis.reactions
    weight = result.job.body_weight
    return {joint: np.linalg.norm(reactions.force[:, j], axis=1) / weight for j, joint in enumerate(reactions.joints)}


def write_muscle_outputs(result: MuscleResult, out: str | Path, figures: Mapping[str, object] = {}) -> list[Path]:
    """Write the run's CSVs (SI units; a ``time`` column first) and ``figures`` (name → a matplotlib figure,
    written as ``name.png``) into ``out``, all or none; returns the paths written."""
    out = Path(out)
    g = result.geometry
    time = result.job.kinematics.time
    names = [out / n for n in muscle_output_names(result.analysis is not None)]
    pictures = {out / f"{name}.png": figure for name, figure in figures.items()}
    with OutputSet(names + list(pictures), result.job.inputs) as outputs:
        write_csv(outputs.stage(names[0]), {"time": time} | dict(zip(g.muscles, g.lengths.T)), precision=9)
        write_csv(outputs.stage(names[1]), {"time": time} | dict(zip(g.muscles, g.speeds.T)), precision=9)
        arms = {f"{g.muscles[m]}/{g.coordinates[c]}": g.moment_arms[:, m, c] for m, c in np.argwhere(g.spans)}
        write_csv(outputs.stage(names[2]), {"time": time} | arms, precision=9)
        if result.analysis is not None:
            a = result.analysis
            so, jr = a.optimisation, a.reactions
            write_csv(outputs.stage(names[3]), {"time": time} | dict(zip(g.coordinates, a.generalized_forces.T)))
            write_csv(outputs.stage(names[4]), {"time": time} | dict(zip(so.actuators, so.forces.T)))
            write_csv(outputs.stage(names[5]), {"time": time} | dict(zip(so.actuators, so.activations.T)))
            values = np.concatenate([jr.force, jr.moment, jr.point], axis=2)       # (T, J, 9): f, m, p
            write_csv(outputs.stage(names[6]), {"time": time} | dict(zip(jr.column_names,
                                                                          values.reshape(len(time), -1).T)))
        for path, figure in pictures.items():
            figure.savefig(outputs.stage(path), format="png", dpi=110)
    return names + list(pictures)
