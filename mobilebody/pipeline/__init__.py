"""The pipeline: a session loaded once → markers filtered → a kinematic model → inverse dynamics → files.

    session = load_session("walk.c3d", static="static.c3d")                 # each file read once
    result = process(session, KinematicsOptions(model="mobilebody"))        # filter, kinematics, kinetics
    result.kinematics.result.angles["LKneeAngles"]                          # (T, 3), rad
    result.kinetics.kinetics.vicon_outputs()["LKneeMoment"]                 # (T, 3), N·m/kg
    write_kinematics("out", session.motion, result.kinematics)              # outputs.c3d, angles.csv

It sits above ``model`` and ``mri`` and below ``report``, ``validation`` and the command line, which take its
results instead of re-reading files.
"""

from .output import (
                  kinematics_outputs,
                  smoothing_outputs,
                  write_kinematics,
                  write_smoothed,
)
from .run import (
                  KinematicsOptions,
                  KinematicsRun,
                  KineticsRun,
                  PipelineResult,
                  calibrated_parameters,
                  process,
                  process_static,
                  run_kinematics,
                  run_kinetics,
)
from .session import Session, load_session, static_session

__all__ = ["Session", "load_session", "static_session", "KinematicsOptions", "KinematicsRun", "KineticsRun", "PipelineResult",
           "calibrated_parameters", "run_kinematics", "run_kinetics", "process", "process_static",
           "write_kinematics",
           "kinematics_outputs", "write_smoothed", "smoothing_outputs"]
