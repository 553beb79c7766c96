"""The ``mobilebody`` command line: thin wrappers that parse arguments, call the library and write files.

Exit status: 0 success, 1 bad input or failed computation (one line on stderr naming the file and the problem),
2 usage error.  ``--debug`` shows the full traceback instead of the one-line message.

Each subcommand is a pair of functions ``_args_<name>(parser)`` and ``_run_<name>(args) -> int`` registered in
``COMMANDS``; new commands (``kinematics``, ``smooth``, ``synth``, ``report``, ``simulate``) slot in the same way.

Start-up (issue 30): the module and its parser load the standard library and light project modules only, no
NumPy, ezc3d or readers, so ``mobilebody --help`` is quick; each ``_run_<name>`` imports what its command needs
(``info`` a trial reader and NumPy, the others their stages), and ``tests/test_cli_startup.py`` keeps it so.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

from . import __version__
from .constants import STANDARD_GRAVITY, UP_AXES
from .errors import DataQualityWarning, MobileBodyError, OutputPathError
from .io import read_trial  # light: it imports its C3D or TRC reader when called
from .io._atomic import atomic_output, check_output_paths
from .io.marker_maps import SHIPPED_MAPS


# ----------------------------------------------------------------------------------------------------- info
def _args_info(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="a .c3d or .trc trial, or an OpenSim .mot/.sto table")
    parser.add_argument("--point-unit", help="override POINT:UNITS of a C3D file (mm, cm or m)")
    parser.add_argument("--all-points", action="store_true",
                        help="also list model-computed points (segment points such as PELO, LFEO)")
    _up_argument(parser)


def _up_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--up", choices=UP_AXES,
                        help="the lab's up axis in the files (default: detected from the plates, else the markers)")
    if "motion" in {a.dest for a in parser._actions}:
        parser.add_argument("--grf", type=Path, help="OpenSim ground reactions for a trial without plates: an "
                                                     "ExternalLoads .xml, or its .mot")
        parser.add_argument("--markers", help="a marker map (.toml/.json: our name = the file's label, virtual "
                                              "markers, clusters) or a shipped one: " + ", ".join(SHIPPED_MAPS))


def _table_info(path: Path) -> str:
    """The summary of an OpenSim ``.mot``/``.sto`` table: its columns, rows and time span."""
    # deferred: the OpenSim reader loads NumPy; `mobilebody --help` does not need it
    from .io import read_mot

    table = read_mot(path)
    time = table.time
    span = f"{time[0]:.3f}-{time[-1]:.3f} s" if time.size else "no rows"
    # the mean rate: .mot times are often printed rounded, so single intervals mislead
    rate = f", {(time.size - 1) / (time[-1] - time[0]):.4g} Hz" if time.size > 1 and time[-1] > time[0] else ""
    lines = [f"{path}: OpenSim table {table.name!r}, {table.data.shape[0]} rows, {span}{rate}; angles in "
             f"{'degrees' if table.in_degrees else 'radians'}", f"columns ({len(table.columns)}):"]
    lines += [f"  {name}" for name in table.columns]
    return "\n".join(lines)


def _run_info(args: argparse.Namespace) -> int:
    # deferred: io.vertical loads NumPy; `mobilebody --help` does not need it
    from .io.vertical import to_z_up, vertical_axis

    if args.file.suffix.lower() in (".mot", ".sto"):
        print(_table_info(args.file))
        return 0
    options = {"point_unit": args.point_unit} if args.point_unit and args.file.suffix.lower() == ".c3d" else {}
    trial = read_trial(args.file, **options)
    vertical = vertical_axis(trial, args.up)
    print(format_info(to_z_up(trial, vertical.axis), all_points=args.all_points))
    print(f"up axis: {vertical.axis} ({vertical.reason})" + ("" if vertical.axis == "z" else
                                                            "; the trial is shown turned to +Z up"))
    return 0


def format_info(trial, all_points: bool = False) -> str:
    """Human-readable summary of a trial (the text of ``mobilebody info``)."""
    # NumPy here, not at the top: `mobilebody --help` starts without it
    import numpy as np

    lines = [f"file       {trial.source}"]
    last = trial.first_frame + trial.n_frames - 1
    lines.append(f"markers    {trial.rate:g} Hz, frames {trial.first_frame}-{last} ({trial.n_frames}), "
                 f"duration {trial.duration:.3f} s")
    labels = trial.labels if all_points else trial.measured_labels
    presence = trial.presence()
    index = {name: i for i, name in enumerate(trial.labels)}
    hidden = len(trial.labels) - len(labels)
    lines.append(f"points     {len(labels)} markers" + (f" (+{hidden} model-computed points, --all-points)"
                                                          if hidden else ""))
    for name in labels:
        gap = 100.0 * (1.0 - presence[index[name]])
        n_gaps = len(trial.gaps(name)) if gap > 0 else 0
        note = "no data" if gap == 100.0 else (f"{gap:5.1f} % missing in {n_gaps} gap{'s' if n_gaps != 1 else ''}"
                                               if gap > 0 else "complete")
        lines.append(f"  {name:24s} {note}")
    if trial.outputs:
        lines.append(f"outputs    {len(trial.outputs)} model outputs: " + ", ".join(sorted(trial.outputs)))
    if trial.analog.size:
        lines.append(f"analog     {trial.analog.shape[1]} channels at {trial.analog_rate:g} Hz")
    plates = trial.force_plates
    if plates is not None:
        lines.append(f"plates     {plates.n_plates} force plates")
        weight = None
        if trial.subject is not None and trial.subject.get("Bodymass"):
            weight = trial.subject["Bodymass"] * STANDARD_GRAVITY
        for p in range(plates.n_plates):
            fz = plates.vertical_force[:, p]
            peak = float(np.nanmax(fz)) if np.isfinite(fz).any() else float("nan")
            extra = f" ({peak / weight:.2f} body weight)" if weight else ""
            size = np.ptp(plates.corners[p], axis=0)
            lines.append(f"  plate {p + 1}: TYPE {plates.types[p]}, {size[0] * 1000:.0f} x {size[1] * 1000:.0f} mm, "
                         f"peak vertical force {peak:.1f} N{extra}")
    if trial.events:
        lines.append(f"events     {len(trial.events)}")
        for event in trial.events:
            lines.append(f"  {event.time:8.3f} s  frame {event.frame:6d}  {event.context} {event.label}")
    else:
        lines.append("events     none")
    subject = trial.subject
    if subject is not None and subject.values:
        title = f" ({subject.name})" if subject.name else ""
        lines.append(f"subject{title}")
        for key, value in subject.values.items():
            kind = subject.quantities.get(key)
            if kind == "length":
                text = f"{value * 1000:.4g} mm"
            elif kind == "angle":
                text = f"{np.degrees(value):.4g} deg"
            elif kind == "mass":
                text = f"{value:.4g} kg"
            else:
                text = f"{value:.6g}"
            lines.append(f"  {key:26s} {text}")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------- smooth
def _args_smooth(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="a .c3d or .trc trial")
    parser.add_argument("--out", type=Path, required=True, help="output folder (smoothed.c3d, derivatives.npz)")
    parser.add_argument("--noise", default="estimate",
                        help="measurement noise σ in mm, or 'estimate' (default: maximum likelihood)")
    parser.add_argument("--max-gap", type=float, default=0.2, help="longest gap bridged, s (default 0.2)")
    parser.add_argument("--order", type=int, choices=(3, 4), default=3,
                        help="3: position/velocity/acceleration states (default); 4: adds jerk")
    parser.add_argument("--point-unit", help="override POINT:UNITS (mm, cm or m)")


def _noise(text: str):
    """``--noise``: 'estimate' or a positive number of mm (returned in m)."""
    if text == "estimate":
        return text
    try:
        noise = float(text) * 1e-3
    except ValueError:
        raise OutputPathError(f"--noise must be a number of mm or 'estimate', got {text!r}") from None
    if not noise > 0:
        raise OutputPathError(f"--noise must be positive, got {text}")
    return noise


def _run_smooth(args: argparse.Namespace) -> int:
    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .pipeline import smoothing_outputs, write_smoothed

    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .preprocess import smooth_trial

    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .report.console import smoothing_lines

    noise = _noise(args.noise)
    check_output_paths(smoothing_outputs(args.out), _inputs(args))
    options = {"point_unit": args.point_unit, "force_plates": False} if args.file.suffix.lower() == ".c3d" else {}
    trial = read_trial(args.file, **options)
    if not trial.labels:
        raise OutputPathError(f"{args.file}: no marker points to smooth")
    result = smooth_trial(trial, measurement_noise=noise, max_gap=args.max_gap, order=args.order)
    c3d_path, npz_path = write_smoothed(args.out, trial, result, _inputs(args))
    for line in smoothing_lines(trial, result, args.max_gap):
        print(line)
    print(f"wrote {c3d_path} and {npz_path}")
    return 0


# ----------------------------------------------------------------------------------------------- kinematics
def _args_kinematics(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("motion", type=Path, help="the motion trial (.c3d); give the static trial itself for its "
                                                   "own outputs")
    parser.add_argument("--static", type=Path, help="static calibration trial (.c3d)")
    parser.add_argument("--model", choices=("pig", "mobilebody"), default="pig",
                        help="pig: Plug-in-Gait (default); mobilebody: chains from the feet, hip-centre closure")
    parser.add_argument("--subject", type=Path, help="subject measurements: .vsk, .mp, .json or .toml "
                                                     "(default: the C3D PROCESSING group)")
    parser.add_argument("--hjc", choices=("davis", "harrington", "ctt", "score"),
                        help="hip joint centre: the davis (default for pig) or harrington regression; with "
                             "--model mobilebody also the centre transformation technique ctt (its default) or "
                             "SCoRE")
    parser.add_argument("--marker-diameter", type=float, help="marker diameter in mm (default: subject, else 14)")
    parser.add_argument("--flat-foot", choices=("none", "both", "left", "right"),
                        help="Plug-in-Gait flat-foot option (default: subject's Left/RightFootFlat, else none)")
    parser.add_argument("--no-kinetics", action="store_true",
                        help="skip inverse dynamics (default: joint moments and powers when the trial has plates)")
    parser.add_argument("--mri", type=Path, help="MobileBody only: fuse MRI landmarks (an image stack, a bone "
                                                 "surface file or folder, or a landmarks.json) into the model")
    parser.add_argument("--mri-series", help="with --mri DICOM_DIR holding several series: the one to use (UID or "
                                             "SeriesNumber)")
    parser.add_argument("--mri-orientation", help="axes of the MRI source as three letters, e.g. RAS (+x right, "
                                                  "+y anterior, +z superior; default: recorded in the file, else RAS)")
    parser.add_argument("--mri-side", choices=("L", "R"), default="R", help="the leg the MRI shows (default R)")
    parser.add_argument("--mri-flexed", type=Path, help="with --mri: a second scan of the leg with the knee flexed "
                                                        "(image stack or bone surfaces); the knee then follows the "
                                                        "ab/adduction and rotation the two scans show")
    parser.add_argument("--wand-axes", action="store_true",
                        help="MobileBody only: without medial markers, turn the knee and ankle axes to Plug-in-Gait's "
                             "thigh and tibia wands (default: the closure's knee axis and the foot's ankle axis)")
    _filter_argument(parser)
    _up_argument(parser)
    parser.add_argument("--out", type=Path, required=True, help="output folder (outputs.c3d, angles.csv, "
                                                                "kinetics.csv)")


def _filter_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--filter", choices=("kalman", "butterworth", "none"), default="kalman",
                        help="marker filter before the models: kalman (default; self-tuned smoother, gaps <= 0.2 s "
                             "bridged, its derivatives feed the inverse dynamics), butterworth (residual-analysis "
                             "cut-off), none (the markers as stored: Plug-in-Gait then reproduces Nexus)")


def _options(args: argparse.Namespace, model: str | None = None):
    """The pipeline options of a command's arguments."""
    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .pipeline import KinematicsOptions

    diameter = args.marker_diameter / 1000.0 if args.marker_diameter is not None else None
    return KinematicsOptions(model=model or getattr(args, "model", "pig"), filter=args.filter,
                             hjc=getattr(args, "hjc", None), marker_diameter=diameter, flat_foot=args.flat_foot,
                             mri=getattr(args, "mri", None), mri_orientation=getattr(args, "mri_orientation", None),
                             mri_side=getattr(args, "mri_side", "R"), mri_flexed=getattr(args, "mri_flexed", None),
                             mri_series=getattr(args, "mri_series", None),
                             wand_axes=getattr(args, "wand_axes", False))


def _inputs(args: argparse.Namespace) -> list[Path]:
    """Every input file a command was given: none of them is ever written."""
    names = ("motion", "file", "static", "subject", "mri", "mri_flexed", "foot_mri", "markers", "grf")
    return [getattr(args, n) for n in names if getattr(args, n, None) is not None]


def _run_kinematics(args: argparse.Namespace) -> int:
    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .pipeline import kinematics_outputs, load_session, process, write_kinematics

    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .report.console import kinematics_lines, quality_warnings

    check_output_paths(kinematics_outputs(args.out), _inputs(args))
    session = load_session(args.motion, args.static, args.subject, up=args.up, markers=args.markers,
                           grf=args.grf)
    result = process(session, _options(args), kinetics=not args.no_kinetics)
    if not args.no_kinetics and not session.is_static and session.motion.force_plates is None:
        print(f"{args.motion}: no force plates: kinetics skipped")
    kinetics = result.kinetics.kinetics if result.kinetics is not None else None
    c3d_path, csv_path = write_kinematics(args.out, session.motion, result.kinematics,
                                          kinetics.vicon_outputs() if kinetics is not None else None, _inputs(args))
    for line in kinematics_lines(result, str(args.motion)):
        print(line)
    for line in quality_warnings(result):
        print(f"mobilebody kinematics: warning: {line}", file=sys.stderr)
    print(f"wrote {c3d_path} and {csv_path}" + (" and model.json" if args.model == "mobilebody" else "")
          + (" and kinetics.csv" if kinetics is not None else ""))
    return 0


# ------------------------------------------------------------------------------------------------------ mri
def _args_mri(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", choices=("landmarks",), help="landmarks: functional landmarks of each bone")
    parser.add_argument("source", type=Path, help="a folder of DICOM MR slices, an image stack (.npz, .npy, a "
                                                  "folder of slices with stack.json), a bone surface file (.vtp "
                                                  ".stl .obj .ply .npz .xyz …) or a folder of per-bone files")
    parser.add_argument("--series", help="the series of a DICOM folder holding several (SeriesInstanceUID or "
                                         "SeriesNumber; the error lists them)")
    parser.add_argument("--orientation", help="axes of the source as three letters, e.g. RAS (+x right, +y "
                                              "anterior, +z superior; default: recorded in the file, else RAS)")
    parser.add_argument("--side", choices=("L", "R"), default="R", help="the leg the scan shows (default R)")
    parser.add_argument("--unit", choices=("auto", "mm", "m"), default="auto", help="surface file units")
    parser.add_argument("--out", type=Path, required=True, help="output folder (landmarks.json, PNG per fit)")


def _run_mri(args: argparse.Namespace) -> int:
    import json

    # deferred: mri loads cv2 (mri.segmentation)
    from .mri.fusion import landmarks_to_json

    # deferred: mri loads cv2 (mri.segmentation)
    from .mri.sources import load_mri_source

    # deferred: the figures load matplotlib
    from .report.mri import landmark_figures

    target = args.out / "landmarks.json"
    check_output_paths([target], [args.source])
    source = load_mri_source(args.source, args.orientation, args.side, args.unit, series=args.series)
    document = landmarks_to_json(source.landmarks, str(args.source), source.orientation)
    with atomic_output(target) as temporary:
        temporary.write_text(json.dumps(document, indent=1) + "\n")
    written = [target.name]
    for name, figure in landmark_figures(source).items():
        with atomic_output(args.out / f"{name}.png") as temporary:
            figure.savefig(temporary, format="png", dpi=110)
        written.append(f"{name}.png")
    print(f"{args.source}: {source.kind}, orientation {source.orientation}; bones: "
          + ", ".join(f"{b} ({len(m.landmarks)} landmarks)" for b, m in source.landmarks.items()))
    for bone, marks in source.landmarks.items():
        for name in ("femoral_head_centre", "condyle_centre", "ankle_centre", "RHJC", "LHJC"):
            if name in marks.landmarks:
                mark = marks.landmarks[name]
                print(f"  {bone} {name}: " + ", ".join(f"{v * 1000:.2f}" for v in mark.value)
                      + f" mm (± {mark.uncertainty * 1000:.2f} mm)")
        for note in marks.extra.get("notes", []):
            print(f"  {bone}: {note}")
    print(f"wrote {', '.join(written)} to {args.out}")
    return 0


# ---------------------------------------------------------------------------------------------------- synth
def _args_synth(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=0, help="random seed of the subject (default 0)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--sta-scale", type=float, default=1.0, help="soft-tissue artefact scale (default 1)")
    parser.add_argument("--strides", type=int, default=8, help="number of strides to walk (default 8)")
    parser.add_argument("--noise", type=float, default=0.5, help="marker noise, mm (default 0.5)")
    parser.add_argument("--no-mri", action="store_true", help="skip the MRI phantom (mri/mri.npz)")
    parser.add_argument("--flexed-scan", type=float, metavar="DEG",
                        help="also a flexed-knee MRI phantom at DEG degrees of knee flexion (mri_flexed/mri.npz)")
    parser.add_argument("--exact", action="store_true",
                        help="Plug-in-Gait's assumptions hold exactly: no artefact, noise, misplacement, hip-centre "
                             "error, oblique ankle or subtalar motion")


def _run_synth(args: argparse.Namespace) -> int:
    # NumPy here, not at the top: `mobilebody --help` starts without it
    import numpy as np

    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .synthetic import generate, write_session

    if args.strides < 2:
        raise OutputPathError(f"--strides must be at least 2, got {args.strides}")
    if args.sta_scale < 0 or args.noise < 0:
        raise OutputPathError("--sta-scale and --noise must not be negative")
    check_output_paths([args.out / "walk.c3d"], [])
    options = dict(sta_scale=0.0, noise=0.0, exact_landmarks=True, hip_error=False, oblique_ankle=False,
                   subtalar=False) if args.exact else dict(sta_scale=args.sta_scale, noise=args.noise / 1000.0)
    session = generate(args.seed, strides=args.strides, **options)
    paths = write_session(session, args.out)
    if not args.no_mri:
        # deferred: synthetic.mri imports mri, which loads cv2
        from .synthetic.mri import KNEE_SCAN_BONES, mri_phantom, write_phantom

        paths["mri"] = write_phantom(mri_phantom(session), args.out / "mri")
        if args.flexed_scan is not None:
            paths["mri_flexed"] = write_phantom(mri_phantom(session, knee_flexion=np.radians(args.flexed_scan),
                                                            bones=KNEE_SCAN_BONES),
                                                args.out / "mri_flexed")
    s = session.subject
    print(f"synthetic subject {args.seed}: {s.body_mass:.1f} kg, {s.height * 1000:.0f} mm, "
          f"{session.walk.n_frames} walking frames ({session.walk.duration:.2f} s), "
          f"STA scale {session.sta_scale:g}, noise {session.noise * 1000:g} mm")
    for key, path in paths.items():
        print(f"  {key:10s} {path}")
    return 0


# --------------------------------------------------------------------------------------------------- report
def _args_report(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("motion", type=Path, help="the motion trial (.c3d)")
    parser.add_argument("--static", type=Path, help="static calibration trial (.c3d)")
    parser.add_argument("--subject", type=Path, help="subject measurements (.vsk, .mp, .json, .toml)")
    parser.add_argument("--marker-diameter", type=float, help="marker diameter in mm")
    parser.add_argument("--flat-foot", choices=("none", "both", "left", "right"), help="Plug-in-Gait flat-foot option")
    _filter_argument(parser)
    _up_argument(parser)
    parser.add_argument("--opensim", type=Path, help="a project `mobilebody export opensim` wrote for this trial, "
                                                     "after OpenSim ran it: its IK (ik.mot) and ID "
                                                     "(inverse_dynamics.sto) are drawn beside ours, and its "
                                                     "static optimisation beside ours on the same files")
    parser.add_argument("--out", type=Path, required=True, help="output PDF")


def _run_report(args: argparse.Namespace) -> int:
    # deferred: the OpenSim reader loads NumPy; `mobilebody --help` does not need it
    from .io import read_mot

    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .pipeline import load_session, process

    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .pipeline.opensim_tools import SO_TOOL, compare_static_optimisation

    # deferred: the report loads matplotlib and the stages SciPy
    from .report.trial_report import trial_report

    if args.out.suffix.lower() != ".pdf":
        raise OutputPathError(f"{args.out}: the report is a PDF: give an output name ending in .pdf")
    check_output_paths([args.out], _inputs(args))
    session = load_session(args.motion, args.static, args.subject, up=args.up, markers=args.markers,
                           grf=args.grf)
    opensim, static_optimisation = None, None
    if args.opensim is not None:
        inverse_dynamics = args.opensim / "inverse_dynamics.sto"
        opensim = (read_mot(args.opensim / "ik.mot"), read_mot(inverse_dynamics) if inverse_dynamics.exists() else None)
        if (args.opensim / SO_TOOL[1]).exists():
            static_optimisation = compare_static_optimisation(args.opensim)
    pig = process(session, _options(args, "pig"))
    mobilebody = process(session, _options(args, "mobilebody"), kinetics=opensim is not None)
    path, pages = trial_report(pig, mobilebody, args.out, opensim, static_optimisation)
    print(f"wrote {path} ({pages} pages)")
    return 0


# ----------------------------------------------------------------------------------------------------- foot
def _plate_trial_arguments(parser: argparse.ArgumentParser) -> None:
    """Motion trial on force plates, its static trial and the Plug-in-Gait options (``foot``, ``simulate``)."""
    parser.add_argument("motion", type=Path, help="the motion trial (.c3d) with force plates")
    parser.add_argument("--static", type=Path, required=True, help="static trial (.c3d): the feet's neutral pose")
    parser.add_argument("--subject", type=Path, help="subject measurements (.vsk, .mp, .json, .toml)")
    parser.add_argument("--marker-diameter", type=float, help="marker diameter in mm")
    parser.add_argument("--flat-foot", choices=("none", "both", "left", "right"), help="Plug-in-Gait flat-foot option")
    _filter_argument(parser)
    _up_argument(parser)


def _plate_trial(args: argparse.Namespace, purpose: str, model: str = "pig"):
    """``model`` (Plug-in-Gait or MobileBody) on the motion trial (with its kinetics) and on the static trial (through
    the walk's model: :func:`~mobilebody.pipeline.process_static`), the plates at marker rate and the kinetics."""
    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .pipeline import load_session, process, process_static

    session = load_session(args.motion, args.static, args.subject, up=args.up, markers=args.markers,
                           grf=args.grf)
    if session.motion.force_plates is None:
        raise MobileBodyError(f"{args.motion}: no force plates: {purpose}")
    frames = session.motion.frames
    for option in ("start", "stop"):
        frame = getattr(args, option, None)
        if frame is not None and not frames[0] <= frame <= frames[-1]:
            raise MobileBodyError(f"--{option} {frame}: {args.motion} holds frames {frames[0]}-{frames[-1]}")
    if getattr(args, "start", None) is not None and args.stop - args.start < 10:
        raise MobileBodyError(f"--start {args.start} --stop {args.stop}: simulate at least 10 frames")
    result = process(session, _options(args, model))
    static_run = process_static(result, _options(args, model)).kinematics
    plates = session.motion.force_plates_at_marker_rate()
    return result.kinematics, static_run, plates, result.kinetics.kinetics


def _args_foot(parser: argparse.ArgumentParser) -> None:
    _plate_trial_arguments(parser)
    parser.add_argument("--side", choices=("L", "R", "both"), default="both", help="which foot (default both)")
    parser.add_argument("--model", choices=("mobilebody", "pig"), default="mobilebody",
                        help="the kinematic model whose foot frame and ankle centre are measured (default mobilebody)")
    parser.add_argument("--sagittal-only", action="store_true",
                        help="identify the sagittal element only (eq. 25 on ankle height and hind-foot angle)")
    parser.add_argument("--foot-mri", type=Path, help="an MRI of the foot (DICOM folder, .npz/.npy, slice folder): its "
                                                 "contact geometry is the 3-D element's prior")
    parser.add_argument("--foot-mri-side", choices=("L", "R"), default="R", help="the foot the scan shows (default R)")
    parser.add_argument("--foot-mri-orientation", help="the scan's axes (e.g. RAS; DICOM states its own)")
    parser.add_argument("--out", type=Path, required=True,
                        help="output folder (foot_parameters.json, foot_stance.csv, foot_hind_angle.png)")


def _undetermined_warning(side: str, names: Sequence[str]) -> None:
    if names:
        warnings.warn(f"{side} foot: {', '.join(names)}: standard deviation larger than the value (the stance does "
                      f"not determine them; the element keeps them near its start)", DataQualityWarning, stacklevel=2)


def _foot_prior(args: argparse.Namespace):
    """The MRI's contact geometry (``--foot-mri``) as the prior of the ``--foot-mri-side`` foot, else None."""
    if args.foot_mri is None:
        return None
    # deferred: mri loads cv2 (mri.segmentation), needed only with --foot-mri
    from .mri.foot import foot_prior

    # deferred: mri loads cv2 (mri.segmentation)
    from .mri.sources import load_mri_source

    source = load_mri_source(args.foot_mri, args.foot_mri_orientation, args.foot_mri_side)
    if "foot" not in source.landmarks:
        raise MobileBodyError(f"{args.foot_mri}: no foot bones (talus, calcaneus) found in the scan")
    return foot_prior(source.landmarks["foot"], args.foot_mri_side, str(args.foot_mri))


def _run_foot(args: argparse.Namespace) -> int:
    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .model.foot import identify_stance, stance_data

    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .model.foot_spatial import identify_spatial_stance, spatial_stance_data

    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .report.foot import FootStance, foot_lines, foot_outputs, write_foot

    check_output_paths(foot_outputs(args.out), _inputs(args))
    prior = _foot_prior(args)
    run, static_run, plates, kinetics = _plate_trial(args, "the foot is identified from stance on a plate",
                                                     args.model)
    feet = []
    for side in ("L", "R") if args.side == "both" else (args.side,):
        measured = (run.trial, run.result, kinetics, static_run.trial, static_run.result, side)
        spatial_stance = None if args.sagittal_only else spatial_stance_data(*measured)
        stance = stance_data(*measured) if spatial_stance is None else spatial_stance.sagittal
        print(f"identifying the {side} foot from {len(stance.frames)} stance instants (eq. 25) …", file=sys.stderr,
              flush=True)
        fit = identify_stance(stance, kinetics.body_mass)
        _undetermined_warning(side, fit.poorly_determined)
        spatial = None
        if spatial_stance is not None:
            side_prior = prior if side == args.foot_mri_side else None
            print(f"… and in 3-D, all six pose values{' with the MRI prior' if side_prior is not None else ''} …",
                  file=sys.stderr, flush=True)
            spatial = identify_spatial_stance(spatial_stance, kinetics.body_mass, side_prior)
            if spatial.undetermined:
                warnings.warn(f"{side} foot, 3-D: {'; '.join(spatial.undetermined)}", DataQualityWarning,
                              stacklevel=1)
        feet.append(FootStance(side, stance, fit, spatial))
    paths = write_foot(args.out, feet, run.trial, kinetics, str(args.motion), str(args.static), _inputs(args))
    for line in foot_lines(feet):
        print(line)
    print(f"wrote {', '.join(map(str, paths))}")
    return 0


# ------------------------------------------------------------------------------------------------- simulate
def _args_simulate(parser: argparse.ArgumentParser) -> None:
    _plate_trial_arguments(parser)
    parser.add_argument("--start", type=int, help="first frame (Vicon numbering; default: a gait cycle on a plate)")
    parser.add_argument("--stop", type=int, help="last frame")
    parser.add_argument("--step", type=float, default=2.0, help="time step, ms (default 2)")
    parser.add_argument("--out", type=Path, required=True,
                        help="output folder (foot_parameters.json, simulation.json, simulation.csv, simulation.png)")


def _simulation_progress():
    """A ``progress(t, duration)`` for :func:`~mobilebody.model.simulate.simulate_walk`: one stderr line, rewritten,
    with the simulated share, the solver's wall time and the real-time factor so far (from the first step)."""
    started = []

    def show(t: float, duration: float) -> None:
        if not started:
            started.append(time.perf_counter())
        wall = time.perf_counter() - started[0]
        rate = f", real-time factor {t / wall:.1f}" if wall > 0 and t > 0 else ""
        print(f"\r  simulated {t:5.2f} of {duration:.2f} s ({100 * t / duration:3.0f} %), {wall:5.1f} s{rate}   ",
              end="", file=sys.stderr, flush=True)

    return show


def _run_simulate(args: argparse.Namespace) -> int:
    # deferred: the simulation loads Exudyn and SciPy
    from .model.simulate import (
        identified_feet,
        neutral_foot_rotation,
        simulate_walk,
        simulation_window,
    )

    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .report.simulation import (
        simulation_lines,
        simulation_outputs,
        write_simulation,
    )

    if (args.start is None) != (args.stop is None):
        raise MobileBodyError("give both --start and --stop (Vicon frame numbers), or neither")
    if not args.step > 0:
        raise MobileBodyError(f"--step must be a positive time step in ms, got {args.step}")
    check_output_paths(simulation_outputs(args.out), _inputs(args))
    run, static_run, plates, kinetics = _plate_trial(args, "the simulation is driven by inverse dynamics")
    trial, mass = run.trial, kinetics.body_mass
    print("identifying both feet from their plate stances (eq. 25) …", file=sys.stderr, flush=True)
    feet, notes = identified_feet(trial, run.result, kinetics, static_run.trial, static_run.result, mass)
    for side in "LR":
        _undetermined_warning(side, notes[side].get("poorly_determined", ()))
    rotation = {s: neutral_foot_rotation(static_run.trial, static_run.result, s) for s in "LR"}
    if args.start is not None:
        start, stop, side = args.start - trial.first_frame, args.stop - trial.first_frame, "-"
    else:
        start, stop, side = simulation_window(trial, plates)
    print(f"simulating frames {trial.frames[start]}–{trial.frames[stop]} "
          f"({trial.time[stop] - trial.time[start]:.2f} s{'' if side == '-' else f', a {side} gait cycle'})")
    result = simulate_walk(trial, run.result, mass, feet, start=start, stop=stop, plates=plates,
                           step=args.step / 1000.0, foot_rotation=rotation, progress=_simulation_progress())
    print(file=sys.stderr)
    paths = write_simulation(args.out, result, feet, notes, (trial.frames[start], trial.frames[stop]), mass,
                             args.motion, _inputs(args))
    for line in simulation_lines(result, notes):
        print(line)
    print(f"wrote {', '.join(p.name for p in paths)} to {args.out}")
    return 0


# ------------------------------------------------------------------------------------------------- validate
def _args_validate(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("reports"), help="output folder (default: reports/)")
    parser.add_argument("--data", type=Path, default=None, help="data folder (default: the bundled data/)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--jobs", type=int, default=1, help="run the studies in N worker processes (default 1)")


def _run_validate(args: argparse.Namespace) -> int:
    # deferred: the validation loads every stage and matplotlib
    from .validation import run_validation

    if args.jobs < 1:
        raise MobileBodyError(f"--jobs {args.jobs}: at least 1")
    check_output_paths([args.out / "summary.json"], [])
    result = run_validation(out=args.out, data=args.data, progress=not args.quiet, jobs=args.jobs)
    print(f"wrote {result.pdf} ({result.n_pages} pages), {len(result.pngs)} PNG files and {result.summary_json}")
    return 0


# ---------------------------------------------------------------------------------------------------- batch
def _args_batch(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("root", type=Path, nargs="?", help="the archive: a folder of sessions (a folder per patient "
                                                           "and visit with static and walking trials)")
    parser.add_argument("--out", type=Path, help="output folder: per-session outputs mirroring ROOT, manifest.csv/"
                                                 ".json, scores.csv, archive.sqlite, session reports")
    parser.add_argument("--summary", type=Path, metavar="DIR", help="print the overview of the archive database in "
                                                                    "DIR (a finished or running batch) and stop")
    parser.add_argument("--model", choices=("pig", "mobilebody"), default="pig",
                        help="kinematic model (default pig; a folder's batch.toml may override it)")
    parser.add_argument("--jobs", type=int, help="worker processes (default: all cores)")
    parser.add_argument("--scheduler", nargs="+", default=["local"], metavar="local|dask [ADDRESS]",
                        help="local: a process pool (default); dask: a Dask LocalCluster of --jobs workers, or "
                             "the cluster at ADDRESS (e.g. tcp://10.0.0.1:8786)")
    parser.add_argument("--normative", type=Path, help="normative data (.json or .csv in degrees, format in "
                                                       "mobilebody.io.normative; default: the bundled synthetic "
                                                       "adults)")
    parser.add_argument("--no-kinetics", action="store_true", help="skip inverse dynamics")
    parser.add_argument("--no-reports", action="store_true", help="skip the per-session PDF reports")
    parser.add_argument("--retry-failed", action="store_true",
                        help="process again the trials whose earlier run failed (default: only what changed)")
    _filter_argument(parser)


def _progress_bar(done: int, failed: int, left: int, eta: float | None) -> None:
    total = done + left
    width = 30
    filled = int(round(width * done / total)) if total else width
    text = (f"[{'#' * filled}{'.' * (width - filled)}] {done}/{total} done, {failed} failed, {left} left"
            + (f", ETA {eta:.0f} s" if eta is not None and left else ""))
    if sys.stderr.isatty():
        print(f"\r{text}", end="\n" if not left else "", file=sys.stderr, flush=True)
    else:
        print(text, file=sys.stderr, flush=True)


def _run_batch_summary(directory: Path) -> int:
    # deferred: sqlite3 and the archive module are needed only here
    from .pipeline.archive import open_archive

    with open_archive(directory / "archive.sqlite", create=False) as archive:
        overview = archive.overview()
    counts = overview["counts"]
    print(f"{directory / 'archive.sqlite'}: {counts['subjects']} subjects, {counts['sessions']} sessions, "
          f"{counts['trials']} trials ({counts['ok']} processed, {counts['failed']} failed or not run)")
    if overview["meta"].get("normative"):
        print(f"normative data: {overview['meta']['normative']}")
    print(f"{'subject':<20} {'session':<32} {'trials':>6} {'ok':>4} {'GPS (deg)':>9}")
    for subject, session, trials, ok, gps in overview["sessions"]:
        print(f"{subject:<20} {session:<32} {trials:>6} {ok or 0:>4} "
              f"{'' if gps is None else f'{gps:.2f}':>9}")
    return 0


def _run_batch(args: argparse.Namespace) -> int:
    if args.summary is not None:
        return _run_batch_summary(args.summary)
    if args.root is None or args.out is None:
        raise MobileBodyError("batch needs ROOT and --out DIR (or --summary DIR)")
    scheduler, *address = args.scheduler
    if scheduler not in ("local", "dask") or len(address) > 1 or (scheduler == "local" and address):
        raise MobileBodyError(f"--scheduler {' '.join(args.scheduler)}: local, dask, or dask ADDRESS")
    if args.jobs is not None and args.jobs < 1:
        raise MobileBodyError(f"--jobs {args.jobs}: at least 1")
    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .pipeline.batch import BatchSettings, run_batch

    if args.normative is not None:
        # deferred: with the batch's other stages
        from .io.normative import read_normative

        read_normative(args.normative)          # a bad file stops the run before any work
    settings = BatchSettings(model=args.model, filter=args.filter, kinetics=not args.no_kinetics,
                             normative=args.normative)
    result = run_batch(args.root, args.out, settings, jobs=args.jobs, scheduler=scheduler,
                       address=address[0] if address else None, retry_failed=args.retry_failed,
                       progress=_progress_bar)
    reports = []
    if not args.no_reports:
        # deferred: the report loads matplotlib
        from .report.session_report import session_reports

        reports = session_reports(result, settings.normative_path())
    computed, reused = len(result.computed), sum(o.reused for o in result.outcomes)
    print(f"{len(result.outcomes)} trials: {len(result.outcomes) - len(result.failed)} ok, {len(result.failed)} "
          f"failed or not run; {computed} processed now, {reused} unchanged since the last run "
          f"({result.seconds:.1f} s)")
    for outcome in result.failed:
        print(f"mobilebody batch: {outcome.status}: {outcome.error}", file=sys.stderr)
    print(f"wrote {', '.join(str(p) for p in result.manifest)}, {result.out / 'archive.sqlite'}"
          + (f" and {len(reports)} session reports" if reports else ""))
    return 1 if result.failed else 0


# ----------------------------------------------------------------------------------------------------- view
def _args_view(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", type=Path, nargs="+", metavar="OUT_DIR_OR_C3D",
                        help="a trial (.c3d) or a `kinematics` output folder; several outputs of one trial (e.g. "
                             "its pig and mobilebody folders) are overlaid, one colour each")
    parser.add_argument("--out", type=Path, help="the HTML player (default: view.html beside the first input)")
    parser.add_argument("--video", type=Path, help="also render the scene off-screen to FILE.mp4 (or .gif)")
    parser.add_argument("--stride", type=int, default=1, help="video: every N-th frame (default 1)")


def _run_view(args: argparse.Namespace) -> int:
    # deferred: the viewer reads trials and renders with OpenCV only for this command
    from .report.viewer import scene_of, write_video, write_viewer

    first = args.inputs[0]
    out = args.out or ((first if first.is_dir() else first.parent) / "view.html")
    if out.suffix.lower() != ".html":
        raise OutputPathError(f"{out}: the player is an .html file")
    if args.video is not None and args.video.suffix.lower() not in (".mp4", ".gif"):
        raise OutputPathError(f"{args.video}: the video is an .mp4 or .gif file")
    if args.stride < 1:
        raise MobileBodyError(f"--stride {args.stride}: at least 1")
    inputs = [p / "outputs.c3d" if p.is_dir() else p for p in args.inputs]
    check_output_paths([out] + ([args.video] if args.video else []), inputs)
    scene = scene_of(*args.inputs)
    write_viewer(scene, out)
    print(f"wrote {out}: {scene.n_frames} frames, {scene.markers.shape[1]} markers, "
          + ", ".join(f"{name} ({len(bones)} segments)" for name, bones, _ in scene.models))
    if args.video is not None:
        try:
            path, frames = write_video(scene, args.video, stride=args.stride)
        except OSError as error:
            raise OutputPathError(str(error)) from None
        print(f"wrote {path}: {frames} frames at {scene.rate / args.stride:g} per second")
    return 0


# --------------------------------------------------------------------------------------------------- export
def _args_export(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("target", choices=("opensim",), help="opensim: a project OpenSim 4 runs as it is")
    parser.add_argument("motion", type=Path, help="the walk (.c3d) with force plates")
    parser.add_argument("--static", type=Path, required=True, help="its static calibration trial (.c3d)")
    parser.add_argument("--model", choices=("pig", "mobilebody"), default="pig",
                        help="the kinematic model whose joint centres and angles are exported (default pig)")
    parser.add_argument("--subject", type=Path, help="subject measurements: .vsk, .mp, .json or .toml")
    parser.add_argument("--hjc", choices=("davis", "harrington", "ctt", "score"), help="hip joint centre (see "
                                                                                       "kinematics)")
    parser.add_argument("--marker-diameter", type=float, help="marker diameter in mm (default: subject, else 14)")
    parser.add_argument("--flat-foot", choices=("none", "both", "left", "right"), help="Plug-in-Gait flat-foot option")
    _filter_argument(parser)
    _up_argument(parser)
    parser.add_argument("--scaling", choices=("manual", "measurements"), default="manual",
                        help="ScaleTool applies our scale factors (manual, default) or measures the same marker "
                             "pairs on the static itself (measurements)")
    parser.add_argument("--run", action="store_true", help="also run OpenSim's ScaleTool, IK and ID on the project "
                                                           "(needs the opensim package) and compare with ours: "
                                                           "comparison.json")
    parser.add_argument("--static-optimisation", action="store_true",
                        help="with --run, also OpenSim's static optimisation (setup_so.xml), compared with ours on "
                             "the same files")
    parser.add_argument("--out", type=Path, required=True, help="the project folder")


def _run_export(args: argparse.Namespace) -> int:
    import json

    # NumPy here, not at the top: `mobilebody --help` starts without it
    import numpy as np

    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .pipeline import load_session

    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .pipeline.opensim_export import OpenSimProject, export_session

    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .pipeline.opensim_tools import compare_opensim, compare_static_optimisation, run_opensim

    if args.static_optimisation and not args.run:
        raise MobileBodyError("--static-optimisation runs OpenSim's static optimisation: it needs --run")
    outputs = [args.out / name for name in OpenSimProject.FILES] + ([args.out / "comparison.json"] if args.run else [])
    check_output_paths(outputs, _inputs(args))
    session = load_session(args.motion, args.static, args.subject, up=args.up, markers=args.markers, grf=args.grf)
    project, walk = export_session(session, args.out, _options(args), _inputs(args), scaling=args.scaling)
    print(f"wrote the OpenSim project {args.out}: {len(project.markers)} markers, {project.time_range[1]:.2f} s; "
          f"run setup_scale.xml, setup_ik.xml, setup_id.xml in that order (then setup_so.xml)")
    if not args.run:
        return 0
    results = run_opensim(args.out, static_optimisation=args.static_optimisation)
    comparison = compare_opensim(project, results, walk)
    summary = comparison.as_json()
    if args.static_optimisation:
        summary["static_optimisation"] = compare_static_optimisation(args.out, results.activations).as_json()
    with atomic_output(args.out / "comparison.json") as path:
        path.write_text(json.dumps(summary, indent=2), encoding="utf-8")
    print(f"OpenSim IK marker error: {summary['marker_rms_mm']:.1f} mm RMS, {summary['marker_max_mm']:.1f} mm max")
    for name, moment in comparison.moment_rms.items():
        print(f"  {name:15s} angle {np.degrees(comparison.angle_rms[name]):5.2f} deg RMS from ours; stance moment "
              f"{moment:.3f} N m/kg RMS from ours (ours {comparison.moment_size[name]:.3f})")
    if args.static_optimisation:
        so = summary["static_optimisation"]
        print(f"OpenSim's static optimisation, {so['muscles']} muscles: activations "
              f"{100 * so['relative_to_peak_median']:.2f} % (median), {100 * so['relative_to_peak_max']:.1f} % "
              f"(largest, {so['worst_muscle']}) of its peak RMS from ours on the same files")
    print(f"wrote {args.out / 'comparison.json'}")
    return 0


# -------------------------------------------------------------------------------------------------- muscles
def _args_muscles(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", type=Path, nargs="+", metavar="INPUT",
                        help="MODEL.osim COORDINATES.mot (an OpenSim model and its motion, .mot/.sto in degrees or "
                             "radians as its header says), or MOTION.c3d with --static")
    parser.add_argument("--grf", type=Path, help="ground reactions (.mot) for the OpenSim inputs")
    parser.add_argument("--external-loads", type=Path, help="the ExternalLoads .xml assigning the --grf columns to "
                                                            "bodies")
    parser.add_argument("--force-set", type=Path, action="append", default=[],
                        help="reserve/residual actuators (.xml ForceSet) added to the model (repeatable)")
    parser.add_argument("--start", type=float, help="first time analysed (s; default the motion's first)")
    parser.add_argument("--end", type=float, help="last time analysed (s; default the motion's last)")
    parser.add_argument("--step", type=int, default=1, help="analyse every STEP-th frame (OpenSim's step_interval)")
    parser.add_argument("--static", type=Path, help="the static trial of a C3D motion (the model is scaled to it)")
    parser.add_argument("--subject", type=Path, help="subject measurements of a C3D session: .vsk, .mp, .json, .toml")
    parser.add_argument("--out", type=Path, required=True, help="output folder")


def _run_muscles(args: argparse.Namespace) -> int:
    # NumPy here, not at the top: `mobilebody --help` starts without it
    import numpy as np

    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .pipeline.muscles import (
        contact_force_bw,
        muscle_output_names,
        osim_job,
        run_muscles,
        write_muscle_outputs,
    )

    # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
    from .preprocess.emg import ON_FRACTION

    # deferred: the figures load matplotlib
    from .report.muscles import muscle_figures

    if args.inputs[0].suffix.lower() == ".c3d":
        # deferred: the stages load SciPy; `mobilebody --help` and `info` do not need them
        from .pipeline.muscles import c3d_job

        if len(args.inputs) != 1 or args.static is None:
            raise MobileBodyError("a C3D motion takes one file and its --static trial: mobilebody muscles "
                                  "MOTION.c3d --static STATIC.c3d --out DIR")
        job = c3d_job(args.inputs[0], args.static, subject=args.subject, force_sets=args.force_set)
    else:
        if len(args.inputs) != 2:
            raise MobileBodyError("OpenSim inputs are a model and its motion: mobilebody muscles MODEL.osim "
                                  "COORDINATES.mot --out DIR")
        job = osim_job(args.inputs[0], args.inputs[1], grf=args.grf, external_loads_path=args.external_loads,
                       force_sets=args.force_set, start=args.start, end=args.end, step=args.step)
    check_output_paths([args.out / n for n in muscle_output_names(job.loads is not None, job.emg is not None)],
                       job.inputs)
    result = run_muscles(job)
    written = write_muscle_outputs(result, args.out, muscle_figures(result))
    g = result.geometry
    print(f"{job.model.name}: {len(g.muscles)} muscles, {int(g.spans.sum())} muscle-coordinate pairs, "
          f"{g.lengths.shape[0]} frames ({job.kinematics.time[0]:.3f}–{job.kinematics.time[-1]:.3f} s)")
    if result.analysis is not None:
        so = result.analysis.optimisation
        residual = np.abs(so.residual).max()
        print(f"static optimisation: {so.iterations} iterations, largest unproduced generalised force "
              f"{residual:.2g} N·m")
        for joint, force in contact_force_bw(result).items():
            at = job.kinematics.time[np.nanargmax(force)]
            print(f"  {joint}: contact force peak {np.nanmax(force):.2f} BW at {at:.3f} s")
        emg = result.emg
        if emg is not None:
            print(f"EMG on/off against the activations (on above {ON_FRACTION:.0%} of each one's peak):")
            for channel, muscle, agree, constant in zip(emg.channels, emg.muscles, emg.agreement, emg.constant):
                print(f"  {channel} ({muscle}): agree {agree:.0%} of frames (a constant guess {constant:.0%})")
    print(f"wrote {', '.join(p.name for p in written)} to {args.out}")
    return 0


COMMANDS: dict[str, tuple[str, Callable, Callable]] = {
    "info": ("summarise a trial: markers and gaps, force plates, events, subject", _args_info, _run_info),
    "kinematics": ("joint angles and segment points of a kinematic model (Plug-in-Gait): outputs.c3d, angles.csv",
                   _args_kinematics, _run_kinematics),
    "synth": ("synthetic subject with exact ground truth: static.c3d, walk.c3d, subject.json, truth.npz",
              _args_synth, _run_synth),
    "smooth": ("Kalman/RTS smoothing of all points: smoothed.c3d (gaps bridged) and derivatives.npz",
               _args_smooth, _run_smooth),
    "report": ("single-trial PDF: gait-cycle curves of all joint angles, both models; ground reactions",
               _args_report, _run_report),
    "foot": ("identify the two-segment elastic foot (eq. 25) from stance on force plates: parameters, curves",
             _args_foot, _run_foot),
    "mri": ("MRI bones: functional landmarks (paper §4) of an image stack or bone surfaces: landmarks.json, PNGs",
            _args_mri, _run_mri),
    "simulate": ("forward dynamics of the 24-DOF model with two elastic feet on the floor, tracking the measured "
                 "walk: GRF compared", _args_simulate, _run_simulate),
    "view": ("see the walk: a self-contained HTML 3-D player (markers, bones, GRF, events), optionally a video",
             _args_view, _run_view),
    "export": ("a C3D session as an OpenSim project (markers, GRF, a Gait2392 model fitted to the static, setups); "
               "--run runs OpenSim and compares", _args_export, _run_export),
    "muscles": ("muscle lengths, moment arms, static-optimisation forces and joint contact loads of an OpenSim model "
                "and motion, or of a C3D session on a scaled Gait2392", _args_muscles, _run_muscles),
    "batch": ("a lab's archive: every walk under ROOT processed (process pool or Dask), resumable; manifest, "
              "SQLite archive, GPS/MAP scores and session reports", _args_batch, _run_batch),
    "validate": ("scripted validation run on the bundled data; PDF/PNG reports and summary.json",
                 _args_validate, _run_validate),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mobilebody", description="Gait-laboratory kinematics and dynamics "
                                     "built from the feet upward (Tändl et al. 2009).")
    parser.add_argument("--version", action="version", version=f"mobilebody {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (help_text, add_arguments, _) in COMMANDS.items():
        add_arguments(sub.add_parser(name, help=help_text, description=help_text))
    return parser


def _one_line_warning(command: str):
    """Warnings as the errors are shown: one line naming the file, without the source line that raised them."""
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"mobilebody {command}: warning: {message}", file=sys.stderr if file is None else file)

    return show


def _terminated(signum, frame) -> None:
    """SIGTERM unwinds like SIGINT, so the outputs' temporary files are removed and no partial set is left."""
    raise SystemExit(128 + signum)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    logging.basicConfig(level=logging.DEBUG if args.debug else logging.WARNING, format="%(levelname)s %(message)s")
    signal.signal(signal.SIGTERM, _terminated)
    run = COMMANDS[args.command][2]
    try:
        with warnings.catch_warnings():
            # the data-quality warnings are part of the command's report: always shown, one line each
            warnings.simplefilter("always", DataQualityWarning)
            if not args.debug:
                warnings.showwarning = _one_line_warning(args.command)
            return run(args)
    except MobileBodyError as exc:
        if args.debug:
            raise
        print(f"mobilebody {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:   # output piped into e.g. `head`
        return 0
    except KeyboardInterrupt:
        print(f"mobilebody {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
