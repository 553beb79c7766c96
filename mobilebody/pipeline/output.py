"""The pipeline's outputs, written as Nexus writes them: model outputs as C3D points, CSV tables, model.json."""

from __future__ import annotations

import json
import tempfile
from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..io import NewPoint, write_c3d, write_csv, write_trial
from ..io._atomic import OutputSet
from ..kinematics.conventions import ANGLE_NAMES
from .run import KinematicsRun

__all__ = ["write_kinematics", "kinematics_outputs", "write_smoothed", "smoothing_outputs"]

#: what ``mobilebody kinematics`` writes into its output folder (kinetics.csv with plates, model.json for MobileBody)
KINEMATICS_OUTPUTS = ("outputs.c3d", "angles.csv", "kinetics.csv", "model.json")


def kinematics_outputs(out_dir: str | Path) -> list[Path]:
    """The output files of :func:`write_kinematics` in ``out_dir``, to check against the inputs before any work."""
    return [Path(out_dir) / name for name in KINEMATICS_OUTPUTS]


def write_kinematics(out_dir: str | Path, session_motion, run: KinematicsRun,
                     kinetics: dict[str, np.ndarray] | None = None,
                     inputs: Iterable[str | Path | None] = ()) -> tuple[Path, Path]:
    """Write ``out_dir/outputs.c3d`` (the motion trial ``session_motion``'s file, from its bytes as read, with the
    model outputs added under Vicon's names; points the source already had under those names are kept with the
    suffix ``_input``) and ``out_dir/angles.csv``, as one set (all or none, no file of ``inputs`` written over).

    ``kinetics`` (label → (T, 3), per kilogram in SI, e.g. from
    :meth:`mobilebody.model.inverse_dynamics.PigKinetics.vicon_outputs`) adds the joint forces, moments and
    powers under Vicon's names and units (N/kg, N·mm/kg, W/kg) and writes ``out_dir/kinetics.csv``."""
    source = Path(session_motion.source)
    c3d_path, csv_path, kinetics_path, model_path = kinematics_outputs(out_dir)
    with OutputSet(kinematics_outputs(out_dir), [source, *inputs]) as out:
        result = run.result
        points = [NewPoint(name, result.angles[name], "angle", "Plug-in-Gait (MobileBody)") for name in ANGLE_NAMES]
        # positions go back into the file's own lab frame (the session turned it to +Z up)
        back = np.eye(3) if session_motion.lab_rotation is None else session_motion.lab_rotation
        points += [NewPoint(name, values @ back, "marker", "Plug-in-Gait bone (MobileBody)")
                   for name, values in result.segment_points.items()]
        kinetics = kinetics or {}
        kinds = {"Force": "force", "Moment": "moment", "Power": "power"}
        points += [NewPoint(name, values, next(k for suffix, k in kinds.items() if name.endswith(suffix)),
                            "Plug-in-Gait kinetics (MobileBody)") for name, values in kinetics.items()]
        _write_outputs_c3d(out.stage(c3d_path), session_motion, points, back)
        trial = run.trial
        write_csv(out.stage(csv_path), _xyz_columns(trial, {name: np.degrees(result.angles[name])
                                                             for name in ANGLE_NAMES}), precision=8)
        if kinetics:
            # Vicon's N·mm/kg for moments
            scaled = {name: values * (1000.0 if name.endswith("Moment") else 1.0) for name, values in kinetics.items()}
            write_csv(out.stage(kinetics_path), _xyz_columns(trial, scaled), precision=8)
        model = result.model
        if model is not None:
            document = {"model": "mobilebody", "source": str(source), "first_frame": int(trial.first_frame),
                        "units": "m, rad; deg where a key says so", **model.as_json(),
                        "flags": dict(result.flags)}
            out.stage(model_path).write_text(json.dumps(document, indent=1, default=float) + "\n")
    return c3d_path, csv_path


def _write_outputs_c3d(path: Path, motion, points: list, back: np.ndarray) -> None:
    """The motion trial's C3D with ``points`` added; a trial read from another format (TRC) becomes a new C3D of
    its markers in the file's own frame first."""
    if motion.file_bytes is not None:
        write_c3d(path, motion, points, keep_existing_as="_input")
        return
    with tempfile.TemporaryDirectory(prefix="mobilebody-") as folder:
        base = write_trial(Path(folder) / "markers.c3d", replace(motion, markers=motion.markers @ back,
                                                                 force_plates=None, lab_rotation=None))
        write_c3d(path, base, points, keep_existing_as="_input")


def _xyz_columns(trial, series: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Frame, time and each (T, 3) series as ``name_X``, ``name_Y``, ``name_Z`` columns."""
    columns = {"frame": trial.frames, "time": trial.time}
    for name, values in series.items():
        for k, axis in enumerate("XYZ"):
            columns[f"{name}_{axis}"] = values[:, k]
    return columns


#: what ``mobilebody smooth`` writes into its output folder
SMOOTHING_OUTPUTS = ("smoothed.c3d", "derivatives.npz")


def smoothing_outputs(out_dir: str | Path) -> list[Path]:
    """The output files of :func:`write_smoothed` in ``out_dir``."""
    return [Path(out_dir) / name for name in SMOOTHING_OUTPUTS]


def write_smoothed(out_dir: str | Path, trial, result, inputs: Iterable[str | Path | None] = ()) -> tuple[Path, Path]:
    """``out_dir/smoothed.c3d`` (the trial's file with its markers replaced by the smoothed ones; a new C3D for a
    TRC) and ``out_dir/derivatives.npz`` (positions, velocities, accelerations and their σ, SI), as one set."""
    c3d_path, npz_path = smoothing_outputs(out_dir)
    arrays = {"labels": np.array(trial.labels), "rate": trial.rate, "first_frame": trial.first_frame,
              "position": result.position, "velocity": result.velocity, "acceleration": result.acceleration,
              "position_std": result.position_std, "velocity_std": result.velocity_std,
              "acceleration_std": result.acceleration_std, "process_noise": result.process_noise,
              "measurement_noise": result.measurement_noise, "cutoff_hz": result.cutoff,
              "noise_slope": result.noise_slope,
              "units": np.array("position m, velocity m/s, acceleration m/s^2, process_noise m^2/s^4 per sample, "
                                "measurement_noise m, rate Hz, noise_slope: exponent of the noise spectrum "
                                "(below -4: stored low-pass filtered)")}
    if result.jerk is not None:
        arrays.update(jerk=result.jerk, jerk_std=result.jerk_std)
    with OutputSet([c3d_path, npz_path], [trial.source, *inputs]) as out:
        if trial.file_bytes is None:
            write_trial(out.stage(c3d_path), replace(trial, markers=result.position))
        else:
            write_c3d(out.stage(c3d_path), trial, [NewPoint(label, result.position[:, j], "marker")
                                                   for j, label in enumerate(trial.labels)], replace=True)
        np.savez_compressed(out.stage(npz_path), **arrays)
    return c3d_path, npz_path
