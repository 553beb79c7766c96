"""Running a kinematic model on files, and writing its outputs as Nexus does (C3D points and a CSV table).

This is the library side of ``mobilebody kinematics``: subject measurements are taken from ``--subject`` if
given, else from the static trial's PROCESSING group, else from the motion trial's; the static trial calibrates
the model (InterAsisDistance, AsisTrocanterDistance when zero, StaticPlantFlex, StaticRotOff).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MobileBodyError, SubjectParameterError
from ..io import NewPoint, read_c3d, read_subject, write_c3d, write_csv
from ..io._atomic import check_not_input
from ..trial import Trial
from .pig import ANGLE_NAMES, PigParameters, PigResult, calibrate, plug_in_gait

__all__ = ["KinematicsRun", "run_pig", "write_kinematics"]


@dataclass(frozen=True)
class KinematicsRun:
    trial: Trial
    result: PigResult
    static: bool
    subject_source: str


def _flat_foot_option(value: str | None):
    return {None: None, "none": (False, False), "both": (True, True), "left": (True, False),
            "right": (False, True)}[value]


def run_pig(motion: str | Path, static: str | Path | None = None, subject: str | Path | None = None, *,
            hjc: str | None = None, marker_diameter: float | None = None, flat_foot: str | None = None,
            model: str = "pig", mri: str | Path | None = None, mri_orientation: str | None = None,
            mri_side: str = "R", mri_flexed: str | Path | None = None) -> KinematicsRun:
    """Calibrate Plug-in-Gait on ``static`` (if given) and run it on ``motion``.

    When ``motion`` and ``static`` are the same file, the static trial's own outputs are computed (Nexus's
    static processing: the anatomical foot straight from the heel).  ``hjc``: Plug-in-Gait takes ``"davis"``
    (default) or ``"harrington"``; MobileBody also ``"ctt"`` (default) or ``"score"`` (the regressions then serve
    its prior and plausibility check).  ``mri`` (MobileBody only): an MRI source
    (:func:`mobilebody.mri.sources.load_mri_source`) whose hip centres and femur lengths are fused into the model;
    ``mri_flexed``: a second scan of the same leg with the knee flexed, whose femur and tibia, registered onto
    ``mri``'s, give the knee's coupled ab/adduction and rotation (:func:`mobilebody.mri.registration.knee_coupling`).
    """
    motion = Path(motion)
    trial = read_c3d(motion, force_plates=False)
    static_trial = read_c3d(static, force_plates=False) if static is not None else None
    if subject is not None:
        measured = read_subject(subject)
    else:
        candidates = [t.subject for t in (static_trial, trial) if t is not None and t.subject is not None]
        if not candidates or not candidates[0].values:
            raise SubjectParameterError(f"{motion}: no subject measurements: give --subject FILE "
                                        f"(.vsk, .mp, .json, .toml) or a C3D with a PROCESSING group")
        measured = candidates[0]
    functional = ("ctt", "score")
    if hjc not in (None, "davis", "harrington") + functional:
        raise MobileBodyError(f"unknown hip joint centre method {hjc!r}: davis, harrington, ctt or score")
    if model == "pig" and hjc in functional:
        raise MobileBodyError(f"--hjc {hjc}: a functional hip centre needs --model mobilebody (Plug-in-Gait uses "
                              f"the davis or harrington regression)")
    parameters = PigParameters.from_subject(measured, marker_diameter=marker_diameter,
                                            flat_foot=_flat_foot_option(flat_foot),
                                            hjc="davis" if hjc in (None,) + functional else hjc)
    if static_trial is not None:
        parameters = calibrate(static_trial, parameters)
    is_static = static is not None and Path(static).resolve() == motion.resolve()
    if model == "pig":
        result = plug_in_gait(trial, parameters, static=is_static)
    elif (mri is not None or mri_flexed is not None) and model != "mobilebody":
        raise SubjectParameterError(f"{mri}: MRI fusion needs the MobileBody model")
    elif model == "mobilebody":
        from .footup import footup

        hjc_method = hjc or "ctt"
        if parameters.inter_asis == 0.0 and hjc_method not in functional:
            raise SubjectParameterError(f"{measured.source}: InterAsisDistance is 0; give --static or the distance")
        if mri is not None:
            from ..mri.fusion import footup_with_mri, mri_model
            from ..mri.sources import load_mri_source

            source = load_mri_source(mri, mri_orientation, mri_side)
            fused = mri_model(source.landmarks, static_trial, parameters, mri_side, source.orientation)
            if mri_flexed is not None:
                fused.knee_coupling[mri_side] = _knee_coupling(source, mri_flexed, mri_orientation, mri_side)
            result = footup_with_mri(trial, parameters, fused, static=static_trial, hjc=hjc_method)
        else:
            result = footup(trial, parameters, static=static_trial, hjc=hjc_method)
    else:
        raise ValueError(f"Expected `model` 'pig' or 'mobilebody', got {model!r}")
    return KinematicsRun(trial, result, is_static, measured.source)


def _knee_coupling(extended, flexed_path: str | Path, orientation: str | None, side: str):
    """The knee coupling from the loaded extended-knee source and a flexed-knee scan at ``flexed_path``."""
    from ..errors import InputFileError
    from ..mri.registration import knee_coupling
    from ..mri.sources import load_mri_source

    if not extended.surfaces:
        raise InputFileError(extended.path, "the knee coupling needs this scan's bone surfaces (an image stack or "
                                            "surface files), not only its landmarks")
    flexed = load_mri_source(flexed_path, orientation, side)
    if not flexed.surfaces:
        raise InputFileError(flexed.path, "a flexed-knee scan needs bone surfaces (an image stack or surface files)")
    if flexed.orientation != extended.orientation:
        raise InputFileError(flexed.path, f"orientation {flexed.orientation}, but the extended-knee scan "
                                          f"{extended.path} has {extended.orientation}")
    try:
        return knee_coupling(extended.surfaces, flexed.surfaces, extended.landmarks, side, extended.orientation)
    except MobileBodyError as error:
        raise InputFileError(flexed.path, f"knee coupling: {error}") from None


def write_kinematics(out_dir: str | Path, source: str | Path, run: KinematicsRun,
                     kinetics: dict[str, np.ndarray] | None = None) -> tuple[Path, Path]:
    """Write ``out_dir/outputs.c3d`` (the source with the model outputs added under Vicon's names; points the
    source already had under those names are kept with the suffix ``_input``) and ``out_dir/angles.csv``.

    ``kinetics`` (label → (T, 3), per kilogram in SI, e.g. from
    :meth:`mobilebody.model.inverse_dynamics.PigKinetics.vicon_outputs`) adds the joint forces, moments and
    powers under Vicon's names and units (N/kg, N·mm/kg, W/kg) and writes ``out_dir/kinetics.csv``."""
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
    write_c3d(c3d_path, source, points, keep_existing_as="_input")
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
    model = getattr(result, "model", None)
    if model:
        import json

        from ..io._atomic import atomic_output

        document = {"model": "mobilebody", "source": str(source), "first_frame": int(trial.first_frame),
                    "units": "m, deg for axis_twist_deg", **model, "flags": getattr(result, "flags", {})}
        with atomic_output(out_dir / "model.json") as temporary:
            temporary.write_text(json.dumps(document, indent=1, default=float) + "\n")
    return c3d_path, csv_path
