"""A gait session loaded once: the motion trial with its plates, the static trial, the subject's measurements.

Each subject measurement is the first non-zero one of ``--subject`` (a subject file or a C3D), the static trial's
PROCESSING group and the motion trial's (Nexus 1.x leaves a static's PROCESSING at zeros); the session's
``subject_source`` says which file gave which.  When the static and the motion trial are the same file it is read once and the session is
the static's own processing (Nexus's: the anatomical foot straight from the heel).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..constants import DEFAULT_MARKER_DIAMETER
from ..errors import InputFileError, SubjectParameterError
from ..io import read_mot, read_subject, read_trial
from ..io.marker_maps import MarkerMap, map_markers, read_marker_map
from ..io.opensim import grf_force_plates, read_external_loads
from ..io.vertical import VerticalAxis, to_z_up, vertical_axis
from ..preprocess.clusters import carry_landmarks
from ..subject import Subject, first_measured
from ..trial import Trial

__all__ = ["Session", "load_session", "static_session"]


@dataclass(frozen=True)
class Session:
    """The inputs of one trial's processing, each file read once.

    Attributes
    ----------
    motion : Trial
        The motion trial, force plates decoded.
    static : Trial or None
        The static calibration trial (the same object as ``motion`` when ``is_static``).
    subject : Subject
        The measurements used (SI).
    subject_source : str
        Where they came from (a file name).
    is_static : bool
        The motion trial is the static trial itself.
    vertical : VerticalAxis
        The lab's up axis in the files and why; both trials are held turned to +Z up.
    """

    motion: Trial
    static: Trial | None
    subject: Subject
    subject_source: str
    is_static: bool = False
    vertical: VerticalAxis = VerticalAxis("z", "the C3D convention (+Z up)")


def load_session(motion: str | Path, static: str | Path | None = None, subject: str | Path | None = None, *,
                 up: str | None = None, markers: str | Path | MarkerMap | None = None,
                 grf: str | Path | None = None) -> Session:
    """Read the motion trial (with plates), the static trial and the subject file, each once, and turn both trials
    so that +Z is up: ``up`` names the files' up axis (``x``, ``-y``, …), else it is detected on the motion trial
    (its plates, then its markers; :func:`~mobilebody.io.vertical.vertical_axis`) and holds for the static too.

    Trials are C3D or TRC files.  ``markers``, a marker map (file, shipped name or :class:`MarkerMap`), renames
    the files' markers to the models' and carries the static's landmarks on their clusters into the walk.
    ``grf``: ground reactions from OpenSim (an ExternalLoads ``.xml`` naming its ``.mot``, or the ``.mot``, with
    the ``.xml`` of the same name beside it if there is one), for a trial without plates of its own."""
    motion = Path(motion)
    motion_trial = read_trial(motion)
    if grf is not None:
        motion_trial = _with_grf(motion_trial, Path(grf))
    is_static = static is not None and Path(static).resolve() == motion.resolve()
    static_trial = motion_trial if is_static else read_trial(static, force_plates=False) if static is not None \
        else None
    if markers is not None:
        motion_trial, static_trial = _mapped(motion_trial, static_trial, markers, is_static)
    measured = first_measured([read_subject(subject) if subject is not None else None]
                              + [t.subject for t in (static_trial, motion_trial) if t is not None]
                              + [measured_from_markers(static_trial) if static_trial is not None else None])
    if not measured.values:
        raise SubjectParameterError(f"{motion}: no subject measurements: give --subject FILE "
                                    f"(.vsk, .mp, .json, .toml, .c3d) or a C3D with a PROCESSING group")
    if static_trial is not None and not is_static:
        _check_static(static_trial, motion_trial)
    vertical = vertical_axis(motion_trial, up)
    motion_trial = to_z_up(motion_trial, vertical.axis)
    static_trial = motion_trial if is_static else to_z_up(static_trial, vertical.axis) if static_trial else None
    return Session(motion_trial, static_trial, measured, measured.source_summary(), is_static, vertical)


def _with_grf(trial: Trial, path: Path) -> Trial:
    """``trial`` with OpenSim's ground reactions as its force plates."""
    if path.suffix.lower() == ".xml":
        forces, datafile = read_external_loads(path)
        if datafile is None:
            raise InputFileError(path, "the ExternalLoads file names no datafile: give the .mot with --grf")
    else:
        forces, datafile = (read_external_loads(path.with_suffix(".xml"))[0] if path.with_suffix(".xml").is_file()
                            else ()), path
    plates, rate = grf_force_plates(read_mot(datafile), forces)
    ratio = rate / trial.rate
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise InputFileError(datafile, f"ground reactions at {rate:g} Hz: not a whole multiple of the markers' "
                                       f"{trial.rate:g} Hz")
    return replace(trial, force_plates=plates, analog_rate=rate)


def _mapped(motion: Trial, static: Trial | None, markers, is_static: bool) -> tuple[Trial, Trial | None]:
    """Both trials under the map's names; the walk's missing landmarks carried on their clusters."""
    marker_map = markers if isinstance(markers, MarkerMap) else read_marker_map(markers)
    mapped_motion = map_markers(motion, marker_map)
    if static is None or is_static:
        return mapped_motion, mapped_motion if is_static else None
    mapped_static = map_markers(static, marker_map)
    if marker_map.clusters:
        mapped_motion = carry_landmarks(mapped_motion, motion, mapped_static, static, marker_map.clusters)
    return mapped_motion, mapped_static


def measured_from_markers(static: Trial, marker_diameter: float = DEFAULT_MARKER_DIAMETER) -> Subject:
    """Knee and ankle widths and leg lengths measured on a static trial with medial markers: the lateral–medial
    marker distance less one marker diameter (the bone's width, as a calliper gives it), and ASIS to medial
    malleolus (as a tape measure gives the leg length).  Empty without medial markers."""
    values, origins = {}, {}
    source = f"{static.source} (markers)"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for side, prefix in (("L", "Left"), ("R", "Right")):
            for name, lateral, medial, minus in (("KneeWidth", "KNE", "KNM", marker_diameter),
                                                 ("AnkleWidth", "ANK", "MMA", marker_diameter),
                                                 ("LegLength", "ASI", "MMA", 0.0)):
                if side + lateral in static.labels and side + medial in static.labels:
                    distance = np.nanmean(np.linalg.norm(static.marker(side + lateral) - static.marker(side + medial),
                                                         axis=1)) - minus
                    if np.isfinite(distance):
                        values[prefix + name] = float(distance)
                        origins[prefix + name] = source
    return Subject(values, {k: "length" for k in values}, source, "", origins)


#: a static trial's pelvis stays within this (m): standing still sways by centimetres, a walk travels metres
STATIC_PELVIS_TRAVEL = 0.5


def pelvis_travel(trial: Trial) -> float | None:
    """How far the pelvis (mean of the ASIS markers, else of every marker) moves during ``trial``, m."""
    names = [n for n in ("LASI", "RASI") if n in trial.labels]
    markers = np.stack([trial.marker(n) for n in names], axis=1) if names else trial.markers
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        centre = np.nanmean(markers, axis=1)
        spread = np.nanmax(centre, axis=0) - np.nanmin(centre, axis=0)
    return float(np.linalg.norm(spread)) if np.all(np.isfinite(spread)) else None


def _check_static(static: Trial, motion: Trial) -> None:
    """A static trial stands still: one whose pelvis travels like a walk is a mistake (motion and static swapped)."""
    travel = pelvis_travel(static)
    if travel is not None and travel > STATIC_PELVIS_TRAVEL:
        moving = pelvis_travel(motion)
        hint = " (motion and static swapped?)" if moving is not None and moving < STATIC_PELVIS_TRAVEL else ""
        raise SubjectParameterError(f"{static.source}: the pelvis travels {travel:.2f} m in this static trial: "
                                    f"a static trial stands still{hint}")


def static_session(session: Session) -> Session:
    """The session's static trial processed as its own trial (its outputs, the feet's neutral pose)."""
    if session.static is None:
        raise SubjectParameterError(f"{session.motion.source}: no static trial: give --static")
    return Session(session.static, session.static, session.subject, session.subject_source, True, session.vertical)
