"""The pipeline's outputs, written as Nexus writes them: model outputs as C3D points, CSV tables, model.json."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..io import NewPoint, write_c3d, write_csv
from ..io._atomic import atomic_output, check_not_input
from ..kinematics.conventions import ANGLE_NAMES
from .run import KinematicsRun

__all__ = ["write_kinematics"]


def write_kinematics(out_dir: str | Path, session_motion, run: KinematicsRun,
                     kinetics: dict[str, np.ndarray] | None = None) -> tuple[Path, Path]:
    """Write ``out_dir/outputs.c3d`` (the motion trial ``session_motion``'s file, from its bytes as read, with the model outputs added under Vicon's names; points the
    source already had under those names are kept with the suffix ``_input``) and ``out_dir/angles.csv``.

    ``kinetics`` (label → (T, 3), per kilogram in SI, e.g. from
    :meth:`mobilebody.model.inverse_dynamics.PigKinetics.vicon_outputs`) adds the joint forces, moments and
    powers under Vicon's names and units (N/kg, N·mm/kg, W/kg) and writes ``out_dir/kinetics.csv``."""
    source = Path(session_motion.source)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    c3d_path, csv_path = out_dir / "outputs.c3d", out_dir / "angles.csv"
    check_not_input(c3d_path, [source])
    check_not_input(csv_path, [source])
    result = run.result
    points = [NewPoint(name, result.angles[name], "angle", "Plug-in-Gait (MobileBody)") for name in ANGLE_NAMES]
    points += [NewPoint(name, values, "marker", "Plug-in-Gait bone (MobileBody)")
               for name, values in result.segment_points.items()]
    kinetics = kinetics or {}
    kinds = {"Force": "force", "Moment": "moment", "Power": "power"}
    points += [NewPoint(name, values, next(k for suffix, k in kinds.items() if name.endswith(suffix)),
                        "Plug-in-Gait kinetics (MobileBody)") for name, values in kinetics.items()]
    write_c3d(c3d_path, session_motion, points, keep_existing_as="_input")
    trial = run.trial
    columns = {"frame": trial.frames, "time": trial.time}
    for name in ANGLE_NAMES:
        degrees = np.degrees(result.angles[name])
        for k, axis in enumerate("XYZ"):
            columns[f"{name}_{axis}"] = degrees[:, k]
    write_csv(csv_path, columns, precision=8)
    if kinetics:
        check_not_input(out_dir / "kinetics.csv", [source])
        table = {"frame": trial.frames, "time": trial.time}
        for name, values in kinetics.items():
            scale = 1000.0 if name.endswith("Moment") else 1.0          # Vicon's N·mm/kg
            for k, axis in enumerate("XYZ"):
                table[f"{name}_{axis}"] = values[:, k] * scale
        write_csv(out_dir / "kinetics.csv", table, precision=8)
    model = result.model
    if model is not None:
        document = {"model": "mobilebody", "source": str(source), "first_frame": int(trial.first_frame),
                    "units": "m, rad; deg where a key says so", **model.as_json(),
                    "flags": dict(result.flags)}
        with atomic_output(out_dir / "model.json") as temporary:
            temporary.write_text(json.dumps(document, indent=1, default=float) + "\n")
    return c3d_path, csv_path
