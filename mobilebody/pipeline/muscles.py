"""The muscle job: an OpenSim model and a motion in, muscle lengths, moment arms, forces and joint loads out.

``osim_job`` reads what OpenSim's StaticOptimization and JointReaction tools read (model, coordinates ``.mot``/``.sto``,
optionally a force set of reserve/residual actuators, ground reactions and their ExternalLoads ``.xml``);
``run_muscles`` analyses it (geometry always; static optimisation and joint reactions when there are loads);
``write_muscle_outputs`` writes the CSVs, all or none.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import InputFileError, MobileBodyError
from ..io._atomic import OutputSet
from ..io.csv import write_csv
from ..io.opensim import ExternalForce, Table, opensim_axes, read_external_loads, read_mot
from ..io.osim import OsimModel, osim_model, read_force_set, read_osim
from ..model.muscles.analysis import MuscleAnalysis, StaticOptimisationFailed, muscle_analysis
from ..model.muscles.dynamics import CoordinateKinematics, ExternalLoads, coordinate_kinematics, external_loads
from ..model.muscles.optimisation import reserve_actuators
from ..model.muscles.paths import MuscleGeometry, muscle_geometry, muscle_paths
from ..model.muscles.scaling import scale_model
from ..model.muscles.skeleton import skeleton
from ..preprocess.butterworth import lowpass
from ..preprocess.emg import ON_FRACTION, emg_envelope, emg_muscle, on_states
from .opensim_export import (
    COORDINATES,
    ID_CUTOFF,
    SCALED_BODIES,
    fit_gait2392,
    fitted_gait2392,
    grf_table,
    loaded_span,
    opensim_coordinates,
)
from .run import KinematicsOptions, process, process_static
from .session import load_session

__all__ = ["MuscleJob", "MuscleResult", "osim_job", "c3d_job", "run_muscles", "write_muscle_outputs",
           "muscle_output_names", "contact_force_bw", "EmgRecording", "EmgComparison", "emg_comparison", "UNMEASURED"]


@dataclass(frozen=True)
class MuscleJob:
    """A model (its actuators included) and a motion at the analysed times, with the external loads if any."""

    model: OsimModel
    kinematics: CoordinateKinematics
    loads: ExternalLoads | None
    inputs: tuple[Path, ...]
    emg: EmgRecording | None = None

    @property
    def body_weight(self) -> float:
        """The model's weight (N): its total mass under its gravity."""
        return float(sum(b.mass for b in self.model.bodies) * np.linalg.norm(self.model.gravity))


@dataclass(frozen=True)
class MuscleResult:
    """The geometry of every frame, and the static optimisation and joint reactions when the job has loads (with
    the EMG on/off comparison when the session has EMG channels)."""

    job: MuscleJob
    geometry: MuscleGeometry
    analysis: MuscleAnalysis | None
    emg: EmgComparison | None = None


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
    return MuscleResult(job, analysis.geometry, analysis, emg_comparison(job, analysis))


def muscle_output_names(with_loads: bool, with_emg: bool = False) -> tuple[str, ...]:
    """The data files a run writes."""
    geometry = ("muscle_lengths.csv", "muscle_speeds.csv", "moment_arms.csv")
    loads = ("inverse_dynamics.csv", "muscle_forces.csv", "activations.csv", "joint_reactions.csv")
    return geometry + (loads if with_loads else ()) + (("emg_on_off.csv", "emg_comparison.json")
                                                       if with_loads and with_emg else ())


def contact_force_bw(result: MuscleResult) -> dict[str, np.ndarray]:
    """Each reported joint's reaction force magnitude (T,) in body weights: the joint contact force."""
    reactions = result.analysis.reactions
    weight = result.job.body_weight
    return {joint: np.linalg.norm(reactions.force[:, j], axis=1) / weight for j, joint in enumerate(reactions.joints)}


def write_muscle_outputs(result: MuscleResult, out: str | Path, figures: Mapping[str, object] | None = None
                         ) -> list[Path]:
    """Write the run's CSVs (SI units; a ``time`` column first) and ``figures`` (name → a matplotlib figure,
    written as ``name.png``) into ``out``, all or none; returns the paths written."""
    out = Path(out)
    g = result.geometry
    time = result.job.kinematics.time
    emg = result.emg
    names = [out / n for n in muscle_output_names(result.analysis is not None, emg is not None)]
    pictures = {out / f"{name}.png": figure for name, figure in (figures or {}).items()}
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
        if emg is not None:
            on_off = {}
            for k, channel in enumerate(emg.channels):
                on_off[f"{channel}/emg_on"] = emg.emg_on[:, k].astype(int)
                on_off[f"{channel}/model_on"] = emg.model_on[:, k].astype(int)
            write_csv(outputs.stage(names[7]), {"time": time} | on_off)
            outputs.stage(names[8]).write_text(json.dumps(emg.as_json(), indent=1) + "\n", encoding="utf-8")
        for path, figure in pictures.items():
            figure.savefig(outputs.stage(path), format="png", dpi=110)
    return names + list(pictures)


# ------------------------------------------------------------------------------------------------ C3D sessions
#: coordinates a C3D session does not measure (our foot is one segment, the trunk has no markers): locked at 0
UNMEASURED = ("subtalar_angle_r", "subtalar_angle_l", "mtp_angle_r", "mtp_angle_l", "lumbar_extension",
              "lumbar_bending", "lumbar_rotation")


@dataclass(frozen=True)
class EmgRecording:
    """The EMG channels of a C3D session that name a model muscle: their envelopes at the analysed frames (T, K)."""

    channels: tuple[str, ...]
    muscles: tuple[str, ...]
    envelope: np.ndarray


def _emg_recording(trial, times: np.ndarray, muscle_names: tuple[str, ...]) -> EmgRecording | None:
    if trial.analog is None or not trial.analog_labels:
        return None
    found = [(k, label, f"{m[1]}_{m[0]}") for k, label in enumerate(trial.analog_labels)
             if (m := emg_muscle(label)) is not None and f"{m[1]}_{m[0]}" in muscle_names]
    if not found:
        return None
    columns = [k for k, _, _ in found]
    envelope = emg_envelope(trial.analog[:, columns], trial.analog_rate)
    analog_time = np.arange(envelope.shape[0]) / trial.analog_rate
    at = np.column_stack([np.interp(times, analog_time, envelope[:, i]) for i in range(len(columns))])
    return EmgRecording(tuple(label for _, label, _ in found), tuple(m for _, _, m in found), at)


def c3d_job(motion: str | Path, static: str | Path, *, subject: str | Path | None = None,
            force_sets: Sequence[str | Path] = (), options: KinematicsOptions = KinematicsOptions()) -> MuscleJob:
    """A C3D walk on Gait2392 fitted to its static: the generic model's knee and ankle frames on our joint centres
    and each segment scaled by our joint-centre distances (as ``mobilebody export opensim`` sets up ScaleTool,
    done here by :func:`~mobilebody.model.muscles.scaling.scale_model`), the mass the subject's; our joint angles
    as its coordinates (the unmeasured subtalar, MTP and lumbar joints locked at zero) and the plates' ground
    reactions on the feet.  Without ``force_sets``, weak reserve actuators on every joint and residuals on the
    pelvis complete the actuators (:func:`~mobilebody.model.muscles.optimisation.reserve_actuators`)."""
    session = load_session(motion, static, subject)
    if session.static is None or session.is_static:
        raise MobileBodyError(f"{motion}: a muscle analysis of a C3D session needs the walk and its static (--static)")
    session.subject.check_plausible(["Bodymass"], "the model's mass and the muscle forces")
    walk = process(session, options)
    static_run = process_static(walk, options)
    rotation = opensim_axes(walk.kinematics.result.progression[:, 0])
    static_rotation = opensim_axes(static_run.kinematics.result.progression[:, 0])
    fit = fit_gait2392(static_run.kinematics.result, static_run.kinematics.trial, static_rotation)
    generic = osim_model(fitted_gait2392(fit).getroot(), "gait2392_thelen2003muscle.osim (fitted)")
    model = scale_model(generic, {body: fit.scales[factor] for body, factor in SCALED_BODIES.items()},
                        walk.kinematics.result.parameters.body_mass)
    model = replace(model, name=f"gait2392 fitted to {Path(static).name}", source=str(motion),
                    coordinates=tuple(replace(c, locked=True, default=0.0) if c.name in UNMEASURED else c
                                      for c in model.coordinates))
    for path in force_sets:
        model = model.with_actuators(read_force_set(path))
    if not force_sets:
        model = model.with_actuators(reserve_actuators(model))
    trial = walk.kinematics.trial
    q = opensim_coordinates(walk.kinematics.result, rotation, fit)
    time = np.arange(q.shape[0]) / trial.rate
    grf, loaded = grf_table(trial, rotation)
    span = loaded_span(trial, loaded, np.all(np.isfinite(q), axis=1))
    # the spline runs over every measured frame, so the span's ends have neighbours on both sides
    measured = np.flatnonzero(np.all(np.isfinite(q), axis=1))
    around = slice(max(measured[0], span.start - 10), min(measured[-1] + 1, span.stop + 10))
    # the coordinates are low-passed at OpenSim's 6 Hz (its tutorials' setting before ID and SO) whatever the marker
    # filter: the swing leg's hip moments come from the pelvis's accelerations, and at 12 Hz their ripple gives set
    # A's swing hip 4.7 BW contact spikes (3.6 at 6 Hz)
    q = q.copy()
    q[measured[0]:measured[-1] + 1] = lowpass(q[measured[0]:measured[-1] + 1], trial.rate, ID_CUTOFF)
    table = Table(("time",) + COORDINATES, np.column_stack([time, q])[around], {"inDegrees": "no"},
                  "MobileBody joint angles", str(motion))
    kinematics = coordinate_kinematics(model, table, time[span])
    forces = [ExternalForce(f"{s}_foot", f"calcn_{s}", f"ground_force_{s}_v", f"ground_force_{s}_p",
                            f"ground_torque_{s}_") for s in "rl"]
    loads = external_loads(replace(grf, source=str(motion)), forces, skeleton(model), kinematics.time)
    inputs = tuple(Path(p) for p in (motion, static, subject, *force_sets) if p)
    return MuscleJob(model, kinematics, loads, inputs, _emg_recording(trial, kinematics.time, model.muscle_names))


@dataclass(frozen=True)
class EmgComparison:
    """Per EMG channel: the fraction of frames where the EMG's and the model's on/off states agree, beside the
    better constant guess (always on or always off) on the same frames."""

    channels: tuple[str, ...]
    muscles: tuple[str, ...]
    agreement: np.ndarray
    constant: np.ndarray
    emg_on: np.ndarray  # (T, K)
    model_on: np.ndarray

    def as_json(self) -> dict:
        return {"on_fraction_of_peak": ON_FRACTION, "channels": {
            channel: {"muscle": muscle, "agreement": round(float(a), 4), "constant_baseline": round(float(c), 4),
                      "emg_on_fraction": round(float(e), 4), "model_on_fraction": round(float(m), 4)}
            for channel, muscle, a, c, e, m in zip(self.channels, self.muscles, self.agreement, self.constant,
                                                   self.emg_on.mean(axis=0), self.model_on.mean(axis=0))}}


def emg_comparison(job: MuscleJob, analysis: MuscleAnalysis) -> EmgComparison | None:
    """The model's activations on and off where the EMG says (:func:`~mobilebody.preprocess.emg.on_states`)."""
    emg = job.emg
    if emg is None:
        return None
    so = analysis.optimisation
    activation = so.activations[:, [so.actuators.index(m) for m in emg.muscles]]
    emg_on, model_on = on_states(emg.envelope), on_states(activation)
    on_fraction = emg_on.mean(axis=0)
    return EmgComparison(emg.channels, emg.muscles, (emg_on == model_on).mean(axis=0),
                         np.maximum(on_fraction, 1 - on_fraction), emg_on, model_on)
