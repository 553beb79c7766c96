"""The pipeline's stages on a loaded :class:`~mobilebody.pipeline.session.Session`: filter → kinematics → kinetics.

``process`` strings them together; each stage is also callable on its own and returns a frozen value.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputFileError, MobileBodyError, SubjectParameterError
from ..kinematics import PigParameters, calibrate, plug_in_gait
from ..kinematics.footup import REQUIRED as FOOTUP_MARKERS
from ..kinematics.footup import footup
from ..kinematics.motion import SegmentMotion, transmit_motion
from ..kinematics.pig import REQUIRED_MARKERS as PIG_MARKERS
from ..kinematics.quality import angle_issues
from ..model.inverse_dynamics import PigKinetics, leg_inverse_dynamics
from ..preprocess.filtering import FilteredMarkers, filter_markers
from ..preprocess.quality import QualityIssue, marker_issues
from ..trial import Trial
from .session import Session, static_session

__all__ = ["KinematicsOptions", "KinematicsRun", "KineticsRun", "PipelineResult", "calibrated_parameters",
           "run_kinematics", "run_kinetics", "process", "process_static"]

#: pelvis markers either model reads besides its required ones (the sacrum, or the two PSIS markers)
_SACRUM_MARKERS = ("SACR", "LPSI", "RPSI")
_FUNCTIONAL_HJC = ("ctt", "score")


@dataclass(frozen=True)
class KinematicsOptions:
    """How a trial is processed: the filter, the model and its options (the ``kinematics`` command's flags).

    ``marker_diameter`` in m; ``flat_foot`` one of ``none``, ``both``, ``left``, ``right`` (None: the subject's);
    ``hjc``: ``davis``/``harrington`` (Plug-in-Gait), also ``ctt``/``score`` (MobileBody); ``mri``: an MRI source
    for MobileBody (:func:`mobilebody.mri.sources.load_mri_source`), ``mri_flexed`` a second scan, knee flexed.
    """

    model: str = "pig"
    filter: str = "kalman"
    hjc: str | None = None
    marker_diameter: float | None = None
    flat_foot: str | None = None
    mri: str | Path | None = None
    mri_orientation: str | None = None
    mri_side: str = "R"
    mri_flexed: str | Path | None = None
    #: the series of a DICOM folder ``mri`` holding several (UID or SeriesNumber)
    mri_series: str | None = None
    #: MobileBody without medial markers: the knee/ankle axis turns from Plug-in-Gait's wands (off by default)
    wand_axes: bool = False


@dataclass(frozen=True)
class KinematicsRun:
    """A kinematic model on a session's filtered motion trial.

    ``trial`` is the filtered motion trial the model ran on; ``pose`` the model with its identified parameters
    held fixed (a map from a trial's markers to bones), used to transmit the markers' derivatives; ``bones`` the
    MRI's bone geometry (side → segment → :class:`~mobilebody.model.inverse_dynamics.BoneGeometry`) that scales
    the segments' mass properties in the kinetics (None without ``--mri``).
    """

    trial: Trial
    result: object
    static: bool
    subject_source: str
    filtered: FilteredMarkers
    pose: Callable[[Trial], object]
    model: str
    #: implausible input markers and output angles (per signal and frame ranges); missing angle stretches too
    quality: tuple[QualityIssue, ...] = ()
    bones: dict | None = None


@dataclass(frozen=True)
class KineticsRun:
    """Inverse dynamics of a kinematics run: joint loads and the segment motion they were computed from."""

    kinetics: PigKinetics
    motion: SegmentMotion | None


@dataclass(frozen=True)
class PipelineResult:
    """A session processed: kinematics, and kinetics when the trial has force plates (else None)."""

    session: Session
    kinematics: KinematicsRun
    kinetics: KineticsRun | None


def _flat_foot_option(value: str | None):
    options = {None: None, "none": (False, False), "both": (True, True), "left": (True, False),
               "right": (False, True)}
    if value not in options:
        raise MobileBodyError(f"unknown flat-foot option {value!r}: none, both, left or right")
    return options[value]


def calibrated_parameters(session: Session, options: KinematicsOptions) -> PigParameters:
    """Plug-in-Gait's parameters from the subject's measurements, calibrated on the static trial if there is one."""
    if options.hjc not in (None, "davis", "harrington") + _FUNCTIONAL_HJC:
        raise MobileBodyError(f"unknown hip joint centre method {options.hjc!r}: davis, harrington, ctt or score")
    if options.model == "pig" and options.hjc in _FUNCTIONAL_HJC:
        raise MobileBodyError(f"--hjc {options.hjc}: a functional hip centre needs --model mobilebody (Plug-in-Gait "
                              f"uses the davis or harrington regression)")
    regression = "davis" if options.hjc in (None,) + _FUNCTIONAL_HJC else options.hjc
    parameters = PigParameters.from_subject(session.subject, marker_diameter=options.marker_diameter,
                                            flat_foot=_flat_foot_option(options.flat_foot), hjc=regression)
    return calibrate(session.static, parameters) if session.static is not None else parameters


def _mobilebody_pose(session: Session, trial: Trial, parameters: PigParameters, options: KinematicsOptions):
    """The MobileBody model on ``trial``, its frozen map (MRI fused when asked) and the MRI's bone geometry (None
    without MRI)."""
    method = options.hjc or "ctt"
    if parameters.inter_asis == 0.0 and method not in _FUNCTIONAL_HJC:
        raise SubjectParameterError(f"{session.subject_source}: InterAsisDistance is 0; give --static or the distance")
    extra = {"wand_axes": options.wand_axes}
    bones = None
    if options.mri is not None:
        # deferred: mri loads cv2 (mri.segmentation), needed only with --mri
        from ..mri.fusion import footup_with_mri, mri_model

        # deferred: mri loads cv2 (mri.segmentation)
        from ..mri.sources import load_mri_source

        source = load_mri_source(options.mri, options.mri_orientation, options.mri_side, series=options.mri_series)
        fused = mri_model(source.landmarks, session.static, parameters, options.mri_side, source.orientation)
        if options.mri_flexed is not None:
            fused.knee_coupling[options.mri_side] = _knee_coupling(source, options)
        result = footup_with_mri(trial, parameters, fused, static=session.static, hjc=method, **extra)
        if fused.knee_coupling:
            extra["knee_secondary"] = fused.knee_coupling
        bones = fused.bone_geometry() or None
    else:
        result = footup(trial, parameters, static=session.static, hjc=method, **extra)

    def pose(t: Trial):
        return footup(t, parameters, static=session.static, hjc=method, frozen=result, **extra)

    return result, pose, bones


def _knee_coupling(extended, options: KinematicsOptions):
    """The knee coupling from the loaded extended-knee source and the flexed-knee scan of ``options``."""
    # deferred: mri loads cv2 (mri.segmentation), needed only with --mri-flexed
    from ..mri.registration import knee_coupling

    # deferred: mri loads cv2 (mri.segmentation)
    from ..mri.sources import load_mri_source

    if not extended.surfaces:
        raise InputFileError(extended.path, "the knee coupling needs this scan's bone surfaces (an image stack or "
                                            "surface files), not only its landmarks")
    flexed = load_mri_source(options.mri_flexed, options.mri_orientation, options.mri_side)
    if not flexed.surfaces:
        raise InputFileError(flexed.path, "a flexed-knee scan needs bone surfaces (an image stack or surface files)")
    if flexed.orientation != extended.orientation:
        raise InputFileError(flexed.path, f"orientation {flexed.orientation}, but the extended-knee scan "
                                          f"{extended.path} has {extended.orientation}")
    try:
        return knee_coupling(extended.surfaces, flexed.surfaces, extended.landmarks, options.mri_side,
                             extended.orientation)
    except MobileBodyError as error:
        raise InputFileError(flexed.path, f"knee coupling: {error}") from None


def run_kinematics(session: Session, options: KinematicsOptions = KinematicsOptions()) -> KinematicsRun:
    """Filter the motion trial and run the chosen kinematic model on it."""
    if options.model not in ("pig", "mobilebody"):
        raise MobileBodyError(f"unknown model {options.model!r}: pig or mobilebody")
    if (options.mri is not None or options.mri_flexed is not None) and options.model != "mobilebody":
        raise MobileBodyError("--mri needs --model mobilebody (Plug-in-Gait takes no MRI parameters)")
    if options.mri_flexed is not None and options.mri is None:
        raise MobileBodyError("--mri-flexed needs --mri (the extended-knee scan it is registered onto)")
    parameters = calibrated_parameters(session, options)
    filtered = filter_markers(session.motion, options.filter)
    trial = filtered.trial
    bones = None
    if options.model == "pig":
        def pose(t: Trial):
            return plug_in_gait(t, parameters, static=session.is_static)

        result = pose(trial)
    else:
        result, pose, bones = _mobilebody_pose(session, trial, parameters, options)
    return KinematicsRun(trial, result, session.is_static, session.subject_source, filtered, pose, options.model,
                         _quality(session, trial, result), bones)


def _quality(session: Session, trial: Trial, result) -> tuple[QualityIssue, ...]:
    """The session's implausible input markers and the model's implausible output angles on ``trial``."""
    return marker_issues(session.motion) + angle_issues(result.angles, trial.first_frame, trial.rate)


def run_kinetics(run: KinematicsRun) -> KineticsRun | None:
    """Inverse dynamics of the legs when the trial has force plates (None otherwise, and for a static trial).

    With a filter that gives derivatives, the segments' velocities and accelerations are the markers' transmitted
    through the model (:func:`~mobilebody.kinematics.motion.transmit_motion`), with their σ; with the MRI's bone
    geometry (``run.bones``) the scanned thigh and shank take their mass properties from the bones."""
    plates = run.trial.force_plates_at_marker_rate()
    if run.static or plates is None:
        return None
    mass = run.result.parameters.body_mass
    if not mass > 0:
        raise SubjectParameterError(f"{run.trial.source}: Bodymass is {mass}: give it in --subject or use "
                                    f"--no-kinetics")
    motion = None
    if run.filtered.has_derivatives:
        used = FOOTUP_MARKERS if run.model == "mobilebody" else PIG_MARKERS
        present = [n for n in dict.fromkeys(used + _SACRUM_MARKERS) if n in run.trial.labels]
        motion = transmit_motion(run.pose, run.filtered, run.result, markers=("LTOE", "RTOE"), std_labels=present)
    return KineticsRun(leg_inverse_dynamics(run.trial, run.result, mass, plates, motion=motion, bones=run.bones),
                       motion)


def process(session: Session, options: KinematicsOptions = KinematicsOptions(), *,
            kinetics: bool = True) -> PipelineResult:
    """Filter → kinematics → kinetics (when asked and the trial has plates)."""
    if kinetics and not session.is_static and session.motion.force_plates is not None:
        # before any work: inverse dynamics cannot scale the segments without the mass
        session.subject.check_plausible(["Bodymass"], "inverse dynamics (or use --no-kinetics)")
    run = run_kinematics(session, options)
    return PipelineResult(session, run, run_kinetics(run) if kinetics else None)


def process_static(walk: PipelineResult, options: KinematicsOptions = KinematicsOptions()) -> PipelineResult:
    """The walk's static trial through the walk's kinematic model (no kinetics), e.g. to fit a model to the
    subject's standing pose.  Plug-in-Gait runs it as a static trial; MobileBody maps it with the model identified
    on the walk held fixed (``walk.kinematics.pose``): a standing static holds no knee or ankle motion, so
    identifying the axes on it alone leaves them free (a femur turned by 32° on one synthetic subject)."""
    session = static_session(walk.session)
    if walk.kinematics.model == "pig":
        return process(session, options, kinetics=False)
    filtered = filter_markers(session.motion, options.filter)
    result = walk.kinematics.pose(filtered.trial)
    run = KinematicsRun(filtered.trial, result, True, session.subject_source, filtered, walk.kinematics.pose,
                        walk.kinematics.model, _quality(session, filtered.trial, result), walk.kinematics.bones)
    return PipelineResult(session, run, None)
