"""The bundled real trials (``data/`` of the repository), by name.

Set ``MOBILEBODY_DATA`` to use a data folder elsewhere.  Each sub-folder has a README with the source, the
licence and the quirks of its files.
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import InputFileError

__all__ = ["data_dir", "path", "BUNDLED", "STATIC_TRIALS"]

#: Name -> path relative to the data folder.
BUNDLED: dict[str, str] = {
    "pycgm-static": "pycgm/Static_trial.c3d",
    "pycgm-movement": "pycgm/Movement_trial.c3d",
    "btk-a-static": "btkdata/PiG_Calibration-FlatFoot-Full.c3d",
    "btk-a-motion": "btkdata/PiG_Motion-FlatFoot-Full.c3d",
    "btk-b-static-ff": "btkdata/PiG_Calibration3_FF.c3d",
    "btk-b-motion-ff": "btkdata/PiG_Motion3_FF.c3d",
    "btk-b-static-noff": "btkdata/PiG_Calibration3_noFF.c3d",
    "btk-b-motion-noff": "btkdata/PiG_Motion3_noFF.c3d",
    "btk-c-static": "btkdata/FunctionalStatic.c3d",
    "btk-c-walk": "btkdata/FunctionalWalk.c3d",
    "c3dorg-09-raw": "c3d-org/sample09/VER4C3D.c3d",
    "c3dorg-09-pig": "c3d-org/sample09/PlugInC3D.c3d",
    "c3dorg-03-raw": "c3d-org/sample03/gait-raw.c3d",
    "c3dorg-03-pig": "c3d-org/sample03/gait-pig.c3d",
    "ist-static": "c3d-org/sample00-innovative-sports-training/Static_Pose.c3d",
    "ist-gait": "c3d-org/sample00-innovative-sports-training/Gait_with_EMG.c3d",
    "qualisys-static": "c3d-org/sample26-qualisys/Standing_Hybrid_1.c3d",
    "qualisys-walk": "c3d-org/sample26-qualisys/Walking_Hybrid_1_1.c3d",
    "opensim-static": "opensim-models/Gait2354_Simbody/subject01_static.trc",
    "opensim-walk": "opensim-models/Gait2354_Simbody/subject01_walk1.trc",
    "opensim-walk-grf": "opensim-models/Gait2354_Simbody/subject01_walk1_grf.mot",
    "opensim-walk-id": "opensim-models/Gait2354_Simbody/OutputReference/ResultsInverseDynamics/inverse_dynamics.sto",
    "gait2392-subject01": "opensim-models/Gait2392_Simbody/subject01_simbody.osim",
    "gait2392-walk-ik": "opensim-models/Gait2392_Simbody/subject01_walk1_ik.mot",
    "jr-model": "opensim-models/Estimating_Joint_Reaction_Loads/subject01_simbody_adjusted_StaticOp.osim",
    "jr-kinematics": "opensim-models/Estimating_Joint_Reaction_Loads/subject01_walk1_Kinematics.sto",
    "jr-grf": "opensim-models/Estimating_Joint_Reaction_Loads/subject01_walk1_grf.mot",
    "jr-loads": "opensim-models/Estimating_Joint_Reaction_Loads/foot_floor_loads.xml",
    "jr-force-set": "opensim-models/Estimating_Joint_Reaction_Loads/gait2392_SO_weak_Residual_Actuators.xml",
    "gait2392-paths-reference": "opensim-models/reference/gait2392_paths.npz",
    "gait2392-dynamics-reference": "opensim-models/reference/gait2392_dynamics.npz",
    "pycgm-vsk": "pycgm/Test.vsk",
    "c3dorg-09-mp": "c3d-org/sample09/42798.mp",
}

#: Trials in which the subject stands still (quiet-standing checks).
STATIC_TRIALS = ("pycgm-static", "btk-a-static", "btk-b-static-ff", "btk-b-static-noff", "btk-c-static",
                 "ist-static", "qualisys-static", "opensim-static")


def data_dir() -> Path:
    """The data folder: ``$MOBILEBODY_DATA`` or ``data/`` next to the package."""
    env = os.environ.get("MOBILEBODY_DATA")
    folder = Path(env) if env else Path(__file__).resolve().parent.parent / "data"
    if not folder.is_dir():
        raise InputFileError(folder, "data folder not found (set MOBILEBODY_DATA to the folder of the trials)")
    return folder


def path(name: str) -> Path:
    """Absolute path of a bundled file by name (see ``BUNDLED``)."""
    if name not in BUNDLED:
        raise KeyError(f"unknown dataset {name!r}; known: {', '.join(BUNDLED)}")
    return data_dir() / BUNDLED[name]
