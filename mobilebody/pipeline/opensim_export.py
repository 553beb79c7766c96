"""A C3D session handed to OpenSim: markers, ground reactions, a Gait2392 model to scale, setup files.

:func:`export_opensim` writes a project folder OpenSim runs as it is (``opensim-cmd run-tool setup_scale.xml``,
then ``setup_ik.xml``, then ``setup_id.xml``, or the same three in the GUI):

- ``static.trc``, ``walk.trc``: the filtered markers in OpenSim's frame (X along the walk, Y up, Z to the right;
  millimetres), with the chosen model's virtual joint centres ``LHJC`` … ``RAJC`` and axis points (knee axis
  lateral/medial ``LKAL``/``LKAM``, ankle axis ``LAAL``/``LAAM`` …) added;
- ``grf.mot`` and ``external_loads.xml``: force, centre of pressure and free moment of each foot from the plates as
  :func:`~mobilebody.model.inverse_dynamics.assign_plates` gives them to our inverse dynamics, at the marker rate;
- ``gait2392.osim`` (OpenSim's generic model) and ``markers_gait2392.xml``, our markers placed on its bodies;
- ``setup_scale.xml``: ScaleTool scales each segment by the distance of our joint centres (pelvis: the hip centres
  apart; thigh: hip to knee centre; shank: knee to ankle centre; foot: heel to toe) — as factors computed here
  (``scaling="manual"``, the default) or as the same marker pairs ScaleTool measures on the static
  (``"measurements"``) — keeps the mass distribution at the subject's mass, and places the markers on the static
  (the joint centres and landmarks fixed), writing ``scaled.osim``;
- ``setup_ik.xml`` and ``setup_id.xml``: IK of the walk on ``scaled.osim``, tracking the chosen model's segments
  (its joint centres and knee axis points, the pelvis and foot markers: :data:`MARKER_BODIES`; MTP and lumbar
  joints held at zero: Plug-in-Gait's foot is one segment and a lower-body marker set does not see the trunk) and
  ID with the ground reactions, the coordinates low-pass filtered at 12 Hz (6 Hz for markers exported unfiltered);
- ``setup_so.xml`` and ``reserve_actuators.xml``: OpenSim's static optimisation over the span where every foot on
  the ground stands on a plate, with our reserve set;
- ``coordinates.mot``: our own joint angles on the model's coordinates (a starting point, and the comparison).

The lab frame is turned about the vertical only (``OpenSimProject.rotation``), with its origin kept, so a point
exported and read back is the same point; the static is turned to face +X on its own (``static_rotation``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import MobileBodyError
from ..io._atomic import OutputSet
from ..io.opensim import (
    ExternalForce,
    Table,
    opensim_axes,
    write_external_loads,
    write_mot,
    write_trc,
)
from ..io.osim import osim_model, write_force_set
from ..model.inverse_dynamics import assign_plates
from ..model.kinetostatics import axis_rotation
from ..model.muscles.optimisation import reserve_actuators
from ..preprocess.gait import gait_events, stance
from ..trial import Trial
from .run import KinematicsOptions, PipelineResult, process, process_static
from .session import Session

__all__ = ["OpenSimProject", "export_opensim", "export_session", "MARKER_BODIES", "COORDINATES", "opensim_coordinates",
           "ground_reactions", "grf_table", "JOINT_CENTRES", "fit_gait2392", "Gait2392Fit", "body_frames",
           "marker_locations", "marker_body", "write_fitted_gait2392", "fitted_gait2392", "SCALED_BODIES",
           "HELD_AT_ZERO", "SCALINGS", "SCALE_PAIRS", "SEGMENT_LANDMARKS", "segment_landmarks"]

#: the virtual markers a project adds: the kinematic model's joint centres, and its segment landmarks: the knee axis's
#: lateral and medial points (``KAL``/``KAM``, where the femoral epicondyles lie) on the femur's flexion axis at half
#: the knee width from the knee centre, and the ankle axis's (``AAL``/``AAM``, the malleoli) on the tibia's ankle axis
#: at half the ankle width from the ankle centre.  Their names are not the anatomical markers' of other protocols
#: (CAST's ``FLE``/``FME``/``FAL``/``TAM``), which a trial may hold
JOINT_CENTRES = ("HJC", "KJC", "AJC")
#: landmark -> (the joint centre it sits beside, the segment frame whose lateral axis (Y, pointing left) it lies
#: on, the subject's width, +1 lateral / -1 medial)
SEGMENT_LANDMARKS = {"KAL": ("KJC", "femur", "knee_width", 1.0), "KAM": ("KJC", "femur", "knee_width", -1.0),
                     "AAL": ("AJC", "tibia", "ankle_width", 1.0), "AAM": ("AJC", "tibia", "ankle_width", -1.0)}

#: our marker (the side's letter dropped) -> (Gait2392 body, sided; IK weight; fixed when ScaleTool places the
#: markers). Every location is the static's, expressed in the body the model puts there (:func:`body_frames`).
#: IK tracks the chosen model's segments: its joint centres and knee axis points, the pelvis markers and the
#: foot's. The joint centres weigh most: IK then keeps the model's joints on ours, and OpenSim's moments about them
#: (set A's right hip: 0.12 N·m/kg RMS from ours at weight 10, 0.08 at 30). The knee axis points carry the femur's
#: turn about its long axis. The limb markers the segments are built from (wands, knee and ankle markers) and the
#: ankle axis points are placed but weigh 0 (not tracked): their information reaches IK through the joint centres
#: and knee axis points, while the one-axis knee turns the tibia with the femur, so any knee rotation or
#: ab/adduction of our model (Plug-in-Gait's, the thigh's soft tissue) becomes an error on them, largest on the
#: wands' long lever arm.
MARKER_BODIES = {
    "ASI": ("pelvis", 10.0, False), "PSI": ("pelvis", 10.0, False), "SACR": ("pelvis", 10.0, False),
    "HJC": ("femur", 30.0, True), "THI": ("femur", 0.0, False), "KNE": ("femur", 0.0, False),
    "KJC": ("femur", 30.0, True), "TIB": ("tibia", 0.0, False), "ANK": ("tibia", 0.0, False),
    "AJC": ("tibia", 30.0, True), "HEE": ("calcn", 5.0, False), "TOE": ("calcn", 5.0, False),
    "KAL": ("femur", 10.0, True), "KAM": ("femur", 10.0, True),
    "AAL": ("tibia", 0.0, True), "AAM": ("tibia", 0.0, True),
}
#: the generic Gait2392's joint locations (m, parent body frame, right side; the left is mirrored in z): the hip
#: in the pelvis, the knee (tibia origin at zero flexion) in the femur, the ankle in the tibia, the subtalar joint in
#: the talus; and the generic foot's heel-to-toe-marker length (Gait2354's heel marker to the second metatarsal head)
GENERIC_HIP = np.array([-0.0707, -0.0661, 0.0835])
GENERIC_KNEE = np.array([-0.0045, -0.3958, 0.0])
GENERIC_ANKLE = np.array([0.0, -0.43, 0.0])
GENERIC_SUBTALAR = np.array([-0.04877, -0.04195, 0.00792])
GENERIC_FOOT_LENGTH = 0.19
#: the right ankle's axis in the tibia (the left's is mirrored: -x, -y)
ANKLE_AXIS = np.array([-0.10501355, -0.17402245, 0.97912632])

#: Gait2392 coordinates, the order of ``coordinates.mot``
COORDINATES = ("pelvis_tilt", "pelvis_list", "pelvis_rotation", "pelvis_tx", "pelvis_ty", "pelvis_tz",
               "hip_flexion_r", "hip_adduction_r", "hip_rotation_r", "knee_angle_r", "ankle_angle_r",
               "subtalar_angle_r", "mtp_angle_r", "hip_flexion_l", "hip_adduction_l", "hip_rotation_l",
               "knee_angle_l", "ankle_angle_l", "subtalar_angle_l", "mtp_angle_l", "lumbar_extension",
               "lumbar_bending", "lumbar_rotation")
#: coordinates IK holds at zero: the foot is one segment and the trunk is not measured
HELD_AT_ZERO = ("mtp_angle_r", "mtp_angle_l", "lumbar_extension", "lumbar_bending", "lumbar_rotation")
#: and in the static, where the markers are placed with the foot as our one segment
HELD_IN_STATIC = HELD_AT_ZERO + ("subtalar_angle_r", "subtalar_angle_l")
#: model bodies -> the scale factor (of :class:`Gait2392Fit`) ScaleTool applies to them
SCALED_BODIES = {"pelvis": "pelvis", "torso": "pelvis", "femur_r": "femur_r", "femur_l": "femur_l",
                 "tibia_r": "tibia_r", "talus_r": "tibia_r", "tibia_l": "tibia_l", "talus_l": "tibia_l",
                 "calcn_r": "calcn_r", "toes_r": "calcn_r", "calcn_l": "calcn_l", "toes_l": "calcn_l"}
#: how ScaleTool may scale: ``manual`` applies the factors computed here (:class:`Gait2392Fit`), ``measurements``
#: has ScaleTool measure the same distances itself, as marker pairs on the static (:data:`SCALE_PAIRS`)
SCALINGS = ("manual", "measurements")
#: the scale factors (of :class:`Gait2392Fit`) -> the marker pairs ScaleTool measures for them: the same distances
#: :func:`fit_gait2392` scales by (hip centres apart; hip to knee centre; knee to ankle centre; heel to toe)
SCALE_PAIRS = {"pelvis": (("LHJC", "RHJC"),)} | {
    f"{part}_{side.lower()}": ((side + a, side + b),)
    for side in "RL" for part, (a, b) in (("femur", ("HJC", "KJC")), ("tibia", ("KJC", "AJC")),
                                          ("calcn", ("HEE", "TOE")))}
#: the ID tool's low-pass cut-off of the IK coordinates (Hz) for markers exported as stored (``--filter none``),
#: OpenSim's example setting; and for markers our filter has smoothed, where only the IK's frame-to-frame jitter is
#: left to remove: 6 Hz again would lag the kinematics behind the unfiltered ground reactions (set A's right hip
#: moment 0.21 N·m/kg RMS from ours at 6 Hz, 0.12 at 12 Hz; no filter lets IK jitter through: 0.19 from the truth
#: on a synthetic hip where 12 Hz gives 0.05)
ID_CUTOFF = 6.0
ID_CUTOFF_SMOOTHED = 12.0
#: the static optimisation's: none (IK's coordinates as written, which our own static optimisation then reproduces
#: on the same files, :func:`~mobilebody.pipeline.opensim_tools.compare_static_optimisation`), or the ID's 6 Hz for
#: markers exported unfiltered
SO_CUTOFF_SMOOTHED = -1.0
#: the PiG segment axes (X forward, Y left, Z up) -> the Gait2392 body axes (X forward, Y up, Z right)
PIG_TO_OPENSIM_BODY = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class OpenSimProject:
    """The files of an exported project (all in ``folder``) and the frame they are written in.

    ``rotation`` is ``R_opensim_lab``: a point ``p`` of the (+Z-up) lab is ``rotation @ p`` in the walk's files;
    ``static_rotation`` the same for ``static.trc``, turned so that the static, too, faces OpenSim's +X.
    ``time_range`` is the walk's span (s, the first frame at 0); ``stance`` the frames each foot is loaded.
    """

    folder: Path
    model: str
    rotation: np.ndarray
    markers: tuple[str, ...]
    time_range: tuple[float, float]
    stance: dict
    body_mass: float
    fit: Gait2392Fit
    static_rotation: np.ndarray

    FILES = ("static.trc", "walk.trc", "grf.mot", "external_loads.xml", "gait2392.osim", "markers_gait2392.xml",
             "setup_scale.xml", "setup_ik.xml", "setup_id.xml", "setup_so.xml", "reserve_actuators.xml",
             "coordinates.mot", "README.txt")

    def path(self, name: str) -> Path:
        return self.folder / name


def _markers_with_virtual_points(run_trial: Trial, result) -> tuple[tuple[str, ...], np.ndarray]:
    """The measured markers (not the model outputs a C3D may hold), the model's joint centres and its segment
    landmarks (:func:`segment_landmarks`), (T, N, 3)."""
    measured = [name for name in run_trial.labels if name not in run_trial.modelled]
    virtual = {s + c: result.joint_centres[s + c] for s in "LR" for c in JOINT_CENTRES} | segment_landmarks(result)
    clash = sorted(set(measured) & set(virtual))
    if clash:
        raise MobileBodyError(f"{run_trial.source}: marker(s) {', '.join(clash)} have the names of the virtual points "
                              f"the OpenSim export adds; rename them (--markers MAP)")
    markers = np.concatenate([run_trial.markers[:, [run_trial.labels.index(n) for n in measured]],
                              np.stack(list(virtual.values()), axis=1)], axis=1)
    return tuple(measured) + tuple(virtual), markers


def segment_landmarks(result) -> dict[str, np.ndarray]:
    """The kinematic model's segment landmarks (:data:`SEGMENT_LANDMARKS`), lab (T, 3) each: ``LKAL`` … ``RAAM``."""
    landmarks = {}
    for i, side in enumerate("LR"):
        lateral = 1.0 if side == "L" else -1.0          # the segment frames' Y points to the subject's left
        for name, (centre, segment, width, sense) in SEGMENT_LANDMARKS.items():
            half = 0.5 * getattr(result.parameters, width)[i]
            axis = result.frames[f"{side} {segment}"][:, :, 1]
            landmarks[side + name] = result.joint_centres[side + centre] + (lateral * sense * half) * axis
    return landmarks


def ground_reactions(trial: Trial) -> tuple[dict, dict, dict, dict]:
    """Force, centre of pressure and free moment of each foot (lab, marker rate) as our inverse dynamics takes them:
    ``(force, cop, free_moment)`` dicts by side of (T, 3), the COP NaN where the foot is unloaded, and the frames
    each foot is loaded (``{side: (T,) bool}``)."""
    plates = trial.force_plates_at_marker_rate()
    if plates is None:
        raise MobileBodyError(f"{trial.source}: no force plates: an OpenSim project needs ground reactions")
    ground, cops, _ = assign_plates(trial, plates)
    return ground["force"], cops, ground["free_moment"], {s: ground["active"][s] > 0 for s in "LR"}


def loaded_span(trial, loaded: dict, measured: np.ndarray) -> slice:
    """The longest run of frames whose ground reactions are all known: every foot in stance (by the gait events)
    stands on a force plate, and every joint angle is measured.  Outside it a foot on the floor off the plates
    would leave the model holding itself up by its muscles."""
    events = gait_events(trial)
    standing = stance(events, measured.size)
    complete = measured.copy()
    for side in "LR":
        # a frame's slack either side of a strike or off: events and plate thresholds differ by a sample or two
        near = np.convolve(loaded[side].astype(float), np.ones(5), mode="same") > 0
        complete &= ~standing[side] | near
    runs = np.flatnonzero(np.diff(np.concatenate([[0], complete.astype(int), [0]])))
    starts, stops = runs[::2], runs[1::2]
    if starts.size == 0 or np.max(stops - starts) < 0.2 * trial.rate:
        raise MobileBodyError(f"{trial.source}: no span of 0.2 s where every foot on the ground stands on a force "
                              f"plate (events: {events.source}); the muscles cannot be solved without the loads")
    best = int(np.argmax(stops - starts))
    return slice(int(starts[best]), int(stops[best]))


def grf_table(trial: Trial, rotation: np.ndarray) -> tuple[Table, dict]:
    """The ``grf.mot`` table of a trial (OpenSim's frame ``rotation``; zeros where a foot is unloaded) and the
    frames each foot is loaded."""
    force, cop, free, loaded = ground_reactions(trial)
    columns, data = ["time"], [np.arange(trial.n_frames) / trial.rate]
    for s in "rl":
        side = s.upper()
        on = loaded[side][:, None]
        for prefix, values in ((f"ground_force_{s}_v", force[side]), (f"ground_force_{s}_p", cop[side]),
                               (f"ground_torque_{s}_", free[side])):
            values = np.where(on, np.nan_to_num(values) @ rotation.T, 0.0)
            columns += [prefix + a for a in "xyz"]
            data += list(values.T)
    table = Table(tuple(columns), np.column_stack(data), {"inDegrees": "no"}, "ground reactions (MobileBody)")
    return table, loaded


def _mirrored(v: np.ndarray, side: str) -> np.ndarray:
    return v * (1.0, 1.0, 1.0 if side == "R" else -1.0)


def _opensim_frame(rotation: np.ndarray, R_lab_segment: np.ndarray) -> np.ndarray:
    """A Plug-in-Gait segment frame (T, 3, 3) as a Gait2392 body's axes in OpenSim's frame."""
    return np.einsum("ij,tjk,kl->til", rotation, R_lab_segment, PIG_TO_OPENSIM_BODY)


@dataclass(frozen=True)
class Gait2392Fit:
    """Gait2392 fitted to a subject's static: each scaled body's factor (:data:`SCALED_BODIES`) and, per side, the
    ankle's joint frame in the tibia: its location (m, the generic tibia's frame, which ScaleTool scales) at our
    ankle centre, and its turn (rad) about the tibia's long axis, the static's angle from the femur's flexion axis
    to our tibia's. Both hold what the model's one-axis knee does not have (knee ab/adduction and rotation, tibial
    torsion), so that the model's ankle is our ankle centre and its axis our tibia's. ``knee_offset``: the knee
    joint's frame in the femur (m, generic femur), which puts the model's knee at zero flexion on our knee centre.
    """

    scales: dict
    ankle_turn: dict
    ankle_location: dict
    knee_offset: dict


def _length(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.nanmedian(np.linalg.norm(a - b, axis=1)))


def fit_gait2392(result, trial: Trial, rotation: np.ndarray) -> Gait2392Fit:
    """The model of a static (median over the frames): pelvis scaled by the hip-centre distance, femur by hip to
    knee centre, tibia by knee to ankle centre, foot by heel to toe marker, each over the generic model's same
    distance; the ankle turned by our tibia's axial rotation from the flexed femur."""
    jc = result.joint_centres
    scales = {"pelvis": _length(jc["LHJC"], jc["RHJC"]) / (2.0 * GENERIC_HIP[2])}
    turn, location, offset = {}, {}, {}
    for side in "LR":
        s = side.lower()
        scales[f"femur_{s}"] = _length(jc[side + "HJC"], jc[side + "KJC"]) / np.linalg.norm(GENERIC_KNEE)
        scales[f"tibia_{s}"] = _length(jc[side + "KJC"], jc[side + "AJC"]) / np.linalg.norm(GENERIC_ANKLE)
        scales[f"calcn_{s}"] = _length(trial.marker(side + "HEE"), trial.marker(side + "TOE")) / GENERIC_FOOT_LENGTH
        relative = np.swapaxes(_model_tibia(result, rotation, side), 1, 2) @ _opensim_frame(
            rotation, result.frames[f"{side} tibia"])
        turn[side] = float(np.nanmedian(np.arctan2(relative[:, 0, 2], relative[:, 2, 2])))
        R_femur = _opensim_frame(rotation, result.frames[f"{side} femur"])
        R_tibia = _model_tibia(result, rotation, side)
        hip, knee, ankle = (jc[side + name] @ rotation.T for name in ("HJC", "KJC", "AJC"))
        on_femur = np.nanmedian(np.einsum("tji,tj->ti", R_femur, knee - hip), axis=0) / scales[f"femur_{s}"]
        offset[side] = on_femur - _mirrored(GENERIC_KNEE, side)
        on_tibia = np.einsum("tji,tj->ti", R_tibia, ankle - hip - R_femur @ (on_femur * scales[f"femur_{s}"]))
        location[side] = np.nanmedian(on_tibia, axis=0) / scales[f"tibia_{s}"]
    if not all(np.isfinite(v) and v > 0 for v in scales.values()) or not all(map(np.isfinite, turn.values())) \
            or not all(np.isfinite(v).all() for v in (*location.values(), *offset.values())):
        raise MobileBodyError(f"{trial.source}: the static gives no joint-centre or foot lengths to scale the model by")
    return Gait2392Fit(scales, turn, location, offset)


def _model_tibia(result, rotation: np.ndarray, side: str) -> np.ndarray:
    """The tibia's axes in the model: the femur's flexed about the knee axis (Z) by our knee flexion."""
    R_femur = _opensim_frame(rotation, result.frames[f"{side} femur"])
    return R_femur @ axis_rotation(np.array([0.0, 0.0, 1.0]), -result.angles[side + "KneeAngles"][:, 0])


def body_frames(result, rotation: np.ndarray, fit: Gait2392Fit) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Where the fitted Gait2392 puts each body in our kinematics (OpenSim's frame): body -> (``R`` (T, 3, 3) with
    the body's axes as columns, origin (T, 3)).

    The pelvis and femurs are our segments (the hip is a ball joint), the femur's origin our hip centre and the
    pelvis's placed by the model's hip location from the hip centres' midpoint. Below, the model's joints rule: the
    tibia is the femur flexed about the model's knee axis by our knee flexion, its origin the fit's knee; the
    talus and calcaneus (subtalar angle zero) the tibia turned by the fit's ankle turn, then about the model's ankle
    axis by our dorsiflexion, at the fit's ankle (our ankle centre in the static) and the model's subtalar joint."""
    scales = fit.scales
    jc = {name: p @ rotation.T for name, p in result.joint_centres.items()}
    R_pelvis = _opensim_frame(rotation, result.frames["pelvis"])
    middle = 0.5 * (jc["LHJC"] + jc["RHJC"])
    hip = GENERIC_HIP * (1.0, 1.0, 0.0) * scales["pelvis"]
    frames = {"pelvis": (R_pelvis, middle - R_pelvis @ hip)}
    for side in "LR":
        s = side.lower()
        R_femur = _opensim_frame(rotation, result.frames[f"{side} femur"])
        R_tibia = _model_tibia(result, rotation, side)
        ankle_axis = ANKLE_AXIS * ((1.0, 1.0, 1.0) if side == "R" else (-1.0, -1.0, 1.0))
        R_foot = R_tibia @ axis_rotation(np.array([0.0, 1.0, 0.0]), np.array(fit.ankle_turn[side])) @ axis_rotation(
            ankle_axis, result.angles[side + "AnkleAngles"][:, 0])
        knee = jc[side + "HJC"] + R_femur @ ((_mirrored(GENERIC_KNEE, side) + fit.knee_offset[side])
                                             * scales[f"femur_{s}"])
        ankle = knee + R_tibia @ (fit.ankle_location[side] * scales[f"tibia_{s}"])
        subtalar = ankle + R_foot @ (_mirrored(GENERIC_SUBTALAR, side) * scales[f"tibia_{s}"])
        frames |= {f"femur_{s}": (R_femur, jc[side + "HJC"]), f"tibia_{s}": (R_tibia, knee),
                   f"calcn_{s}": (R_foot, subtalar)}
    return frames


def opensim_coordinates(result, rotation: np.ndarray, fit: Gait2392Fit) -> np.ndarray:
    """Our joint angles on Gait2392's coordinates (T, 23), rad and m, in the order of :data:`COORDINATES`.

    The pelvis's rotations are the Z-X-Y body-fixed angles of our pelvis frame in OpenSim's axes, its translation
    the model pelvis's origin (:func:`body_frames`); the hip's three, the knee's flexion (negative in OpenSim) and
    the ankle's dorsiflexion are our clinical angles, whose sequences and signs Gait2392 shares on both sides;
    subtalar, MTP and lumbar angles are zero.
    """
    R, origin = body_frames(result, rotation, fit)["pelvis"]
    # R = Rz(tilt) Rx(list) Ry(rotation): R[2,1] = sin(list)
    tilt = np.arctan2(-R[:, 0, 1], R[:, 1, 1])
    lst = np.arcsin(np.clip(R[:, 2, 1], -1.0, 1.0))
    rot = np.arctan2(-R[:, 2, 0], R[:, 2, 2])
    q = np.zeros((R.shape[0], len(COORDINATES)))
    q[:, :6] = np.column_stack([tilt, lst, rot, origin])
    for s, side in (("r", "R"), ("l", "L")):
        hip, knee, ankle = (result.angles[side + n] for n in ("HipAngles", "KneeAngles", "AnkleAngles"))
        for name, values in ((f"hip_flexion_{s}", hip[:, 0]), (f"hip_adduction_{s}", hip[:, 1]),
                             (f"hip_rotation_{s}", hip[:, 2]), (f"knee_angle_{s}", -knee[:, 0]),
                             (f"ankle_angle_{s}", ankle[:, 0])):
            q[:, COORDINATES.index(name)] = values
    return q


def _marker_tasks(parent: ET.Element, markers: tuple[str, ...], weights: dict, held: tuple[str, ...]) -> None:
    tasks = ET.SubElement(ET.SubElement(parent, "IKTaskSet", name="mobilebody"), "objects")
    for name in markers:
        task = ET.SubElement(tasks, "IKMarkerTask", name=name)
        ET.SubElement(task, "apply").text = "true" if weights.get(name, 0.0) > 0 else "false"
        ET.SubElement(task, "weight").text = f"{weights.get(name, 0.0):g}"
    for name in held:
        task = ET.SubElement(tasks, "IKCoordinateTask", name=name)
        ET.SubElement(task, "apply").text = "true"
        ET.SubElement(task, "weight").text = "1000"
        ET.SubElement(task, "value_type").text = "manual_value"
        ET.SubElement(task, "value").text = "0"


def marker_body(name: str) -> tuple[str, float, bool] | None:
    """(Gait2392 body, IK weight, fixed) of one of our markers, or None for a marker the model does not carry."""
    if name in MARKER_BODIES:
        return MARKER_BODIES[name]
    if name[:1] not in ("L", "R") or name[1:] not in MARKER_BODIES:
        return None
    body, weight, fixed = MARKER_BODIES[name[1:]]
    return (body if body == "pelvis" else f"{body}_{name[0].lower()}"), weight, fixed


def _document(tag: str, name: str) -> tuple[ET.Element, ET.Element]:
    root = ET.Element("OpenSimDocument", Version="40000")
    return root, ET.SubElement(root, tag, name=name)


def _write(root: ET.Element, path: Path) -> None:
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)


def marker_locations(static: PipelineResult, rotation: np.ndarray, fit: Gait2392Fit) -> dict:
    """Each carried marker's location on the generic Gait2392 body (m; ScaleTool scales it with the body): its
    median over the static of ``R_bodyᵀ (p − origin) / scale``, so that the scaled model in our segments' pose puts
    every marker where the static has it."""
    trial = static.kinematics.trial
    names, markers = _markers_with_virtual_points(trial, static.kinematics.result)
    frames = body_frames(static.kinematics.result, rotation, fit)
    locations = {}
    for k, name in enumerate(names):
        carried = marker_body(name)
        if carried is None:
            continue
        R, origin = frames[carried[0]]
        local = np.einsum("tji,tj->ti", R, markers[:, k] @ rotation.T - origin)
        seen = np.isfinite(local).all(axis=1)
        if not seen.any():          # a marker the static does not hold (or its body's frames lack)
            continue
        location = np.median(local[seen], axis=0) / fit.scales[SCALED_BODIES[carried[0]]]
        if np.all(np.isfinite(location)):
            locations[name] = (carried[0], location, carried[1], carried[2])
    return locations


def write_fitted_gait2392(fit: Gait2392Fit, path: Path) -> None:
    """Write :func:`fitted_gait2392` to ``path``."""
    fitted_gait2392(fit).write(path, encoding="UTF-8", xml_declaration=True)


def fitted_gait2392(fit: Gait2392Fit) -> ET.ElementTree:
    """OpenSim's generic Gait2392 with each knee's and ankle's joint frame where the fit puts them: at our knee
    centre (zero flexion) and ankle centre, the ankle's turned about the tibia's long axis."""
    with resources.as_file(resources.files("mobilebody.io") / "opensim_models"
                           / "gait2392_thelen2003muscle.osim") as generic:
        tree = ET.parse(generic, ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    for side in "LR":
        s = side.lower()
        frame = tree.getroot().find(f".//CustomJoint[@name='ankle_{s}']/frames/"
                                    f"PhysicalOffsetFrame[@name='tibia_{s}_offset']")
        frame.find("orientation").text = f"0 {fit.ankle_turn[side]:.8f} 0"
        frame.find("translation").text = " ".join(f"{v:.8f}" for v in fit.ankle_location[side])
        knee = tree.getroot().find(f".//CustomJoint[@name='knee_{s}']/frames/"
                                   f"PhysicalOffsetFrame[@name='femur_{s}_offset']")
        knee.find("translation").text = " ".join(f"{v:.8f}" for v in fit.knee_offset[side])
    return tree


def _marker_set(locations: dict, path: Path) -> dict:
    root, marker_set = _document("MarkerSet", "mobilebody")
    objects = ET.SubElement(marker_set, "objects")
    for name, (body, location, _, fixed) in locations.items():
        marker = ET.SubElement(objects, "Marker", name=name)
        ET.SubElement(marker, "socket_parent_frame").text = f"/bodyset/{body}"
        ET.SubElement(marker, "location").text = " ".join(f"{v:.6f}" for v in location)
        ET.SubElement(marker, "fixed").text = "true" if fixed else "false"
    ET.SubElement(marker_set, "groups")
    _write(root, path)
    return {name: weight for name, (_, _, weight, _) in locations.items()}


def _measurements(scaler: ET.Element) -> None:
    """ScaleTool's MeasurementSet: each scale factor's marker pairs (:data:`SCALE_PAIRS`), applied uniformly to the
    bodies it scales (:data:`SCALED_BODIES`)."""
    measurements = ET.SubElement(ET.SubElement(scaler, "MeasurementSet"), "objects")
    for factor, pairs in SCALE_PAIRS.items():
        measurement = ET.SubElement(measurements, "Measurement", name=factor)
        ET.SubElement(measurement, "apply").text = "true"
        marker_pairs = ET.SubElement(ET.SubElement(measurement, "MarkerPairSet"), "objects")
        for pair in pairs:
            ET.SubElement(ET.SubElement(marker_pairs, "MarkerPair"), "markers").text = " ".join(pair)
        bodies = ET.SubElement(ET.SubElement(measurement, "BodyScaleSet"), "objects")
        for body in (b for b, f in SCALED_BODIES.items() if f == factor):
            ET.SubElement(ET.SubElement(bodies, "BodyScale", name=body), "axes").text = "X Y Z"


def _scale_setup(path: Path, static_markers: tuple[str, ...], weights: dict, factors: dict[str, float],
                 mass: float, height: float, static_span: tuple[float, float], scaling: str = "manual") -> None:
    root, tool = _document("ScaleTool", "subject")
    ET.SubElement(tool, "mass").text = f"{mass:g}"
    ET.SubElement(tool, "height").text = f"{height * 1000.0:g}" if height > 0 else "-1"
    maker = ET.SubElement(tool, "GenericModelMaker")
    ET.SubElement(maker, "model_file").text = "gait2392.osim"
    ET.SubElement(maker, "marker_set_file").text = "markers_gait2392.xml"
    scaler = ET.SubElement(tool, "ModelScaler")
    ET.SubElement(scaler, "apply").text = "true"
    if scaling == "manual":
        ET.SubElement(scaler, "scaling_order").text = "manualScale"
        scales = ET.SubElement(ET.SubElement(scaler, "ScaleSet"), "objects")
        for body, factor in SCALED_BODIES.items():
            scale = ET.SubElement(scales, "Scale")
            ET.SubElement(scale, "scales").text = " ".join([f"{factors[factor]:.6f}"] * 3)
            ET.SubElement(scale, "segment").text = body
            ET.SubElement(scale, "apply").text = "true"
    else:
        ET.SubElement(scaler, "scaling_order").text = "measurements"
        _measurements(scaler)
    ET.SubElement(scaler, "marker_file").text = "static.trc"
    span = f"{static_span[0]:.6f} {static_span[1]:.6f}"
    ET.SubElement(scaler, "time_range").text = span
    ET.SubElement(scaler, "preserve_mass_distribution").text = "true"
    ET.SubElement(scaler, "output_model_file").text = "scaled_only.osim"
    placer = ET.SubElement(tool, "MarkerPlacer")
    ET.SubElement(placer, "apply").text = "true"
    _marker_tasks(placer, static_markers, weights, HELD_IN_STATIC)
    ET.SubElement(placer, "marker_file").text = "static.trc"
    ET.SubElement(placer, "coordinate_file").text = "Unassigned"
    ET.SubElement(placer, "time_range").text = span
    ET.SubElement(placer, "output_motion_file").text = "static_pose.mot"
    ET.SubElement(placer, "output_model_file").text = "scaled.osim"
    ET.SubElement(placer, "output_marker_file").text = "scaled_markers.xml"
    ET.SubElement(placer, "max_marker_movement").text = "-1"
    _write(root, path)


def _elements(parent: ET.Element, fields) -> None:
    """Child elements ``<tag>text</tag>`` of ``parent``, in order."""
    for tag, text in fields:
        ET.SubElement(parent, tag).text = text


def _ik_setup(path: Path, markers: tuple[str, ...], weights: dict, span: tuple[float, float]) -> None:
    root, tool = _document("InverseKinematicsTool", "walk")
    _elements(tool, (("results_directory", "."), ("model_file", "scaled.osim"), ("constraint_weight", "20"),
                     ("accuracy", "1e-05")))
    _marker_tasks(tool, markers, weights, HELD_AT_ZERO)
    _elements(tool, (("marker_file", "walk.trc"), ("coordinate_file", "Unassigned"),
                     ("time_range", f"{span[0]:.6f} {span[1]:.6f}"), ("report_errors", "true"),
                     ("output_motion_file", "ik.mot"), ("report_marker_locations", "false")))
    _write(root, path)


def _so_setup(path: Path, span: tuple[float, float], cutoff: float, note: str = "") -> None:
    """AnalyzeTool's static optimisation of IK's coordinates over ``span`` (s) with the ground reactions and
    ``reserve_actuators.xml`` (min Σ a², OpenSim's activation exponent 2, muscle physiology on)."""
    root, tool = _document("AnalyzeTool", "walk")
    if note:
        tool.insert(0, ET.Comment(note))
    _elements(tool, (("model_file", "scaled.osim"), ("replace_force_set", "false"),
                     ("force_set_files", "reserve_actuators.xml"), ("results_directory", "."),
                     ("output_precision", "8"), ("initial_time", f"{span[0]:.6f}"),
                     ("final_time", f"{span[1]:.6f}"), ("solve_for_equilibrium_for_auxiliary_states", "false")))
    analyses = ET.SubElement(ET.SubElement(tool, "AnalysisSet", name="Analyses"), "objects")
    analysis = ET.SubElement(analyses, "StaticOptimization", name="StaticOptimization")
    _elements(analysis, (("on", "true"), ("start_time", f"{span[0]:.6f}"), ("end_time", f"{span[1]:.6f}"),
                         ("step_interval", "1"), ("in_degrees", "true"), ("use_model_force_set", "true"),
                         ("activation_exponent", "2"), ("use_muscle_physiology", "true"),
                         ("optimizer_convergence_criterion", "0.0001"), ("optimizer_max_iterations", "100")))
    ET.SubElement(ET.SubElement(tool, "ControllerSet", name="Controllers"), "objects")
    _elements(tool, (("external_loads_file", "external_loads.xml"), ("coordinates_file", "ik.mot"),
                     ("lowpass_cutoff_frequency_for_coordinates", f"{cutoff:g}")))
    _write(root, path)


def _so_span(trial: Trial, loaded: dict, q: np.ndarray) -> tuple[tuple[float, float], str]:
    """The static optimisation's span (s, the first frame at 0): the longest where every foot on the ground stands
    on a plate (:func:`loaded_span`); without one the whole walk, with a note that says so."""
    try:
        frames = loaded_span(trial, loaded, np.all(np.isfinite(q), axis=1))
    except MobileBodyError as error:
        return (0.0, (trial.n_frames - 1) / trial.rate), f" {error}: the residual actuators carry those frames "
    return (frames.start / trial.rate, (frames.stop - 1) / trial.rate), ""


def _id_setup(path: Path, span: tuple[float, float], cutoff: float) -> None:
    root, tool = _document("InverseDynamicsTool", "walk")
    _elements(tool, (("results_directory", "."), ("model_file", "scaled.osim"),
                     ("time_range", f"{span[0]:.6f} {span[1]:.6f}"), ("forces_to_exclude", "Muscles"),
                     ("external_loads_file", "external_loads.xml"), ("coordinates_file", "ik.mot"),
                     ("lowpass_cutoff_frequency_for_coordinates", f"{cutoff:g}"),
                     ("output_gen_force_file", "inverse_dynamics.sto")))
    _write(root, path)


_README = """MobileBody export of {motion} (model: {model}) for OpenSim 4.

Run, in this folder:
    opensim-cmd run-tool setup_scale.xml     # -> scaled.osim (Gait2392 scaled to the subject, markers placed)
    opensim-cmd run-tool setup_ik.xml        # -> ik.mot, ik marker errors
    opensim-cmd run-tool setup_id.xml        # -> inverse_dynamics.sto
or `mobilebody export opensim ... --run`, which also compares OpenSim's results with MobileBody's.

Frame: X along the walk, Y up, Z to the subject's right; lengths in mm (.trc) and m (.mot); time 0 at the
first frame. coordinates.mot holds MobileBody's own joint angles on the model's coordinates.
The model is OpenSim's Gait2392 (CC BY 3.0, Delp et al. 1990; see the <credits> in gait2392.osim).
"""


def export_session(session: Session, out: str | Path, options: KinematicsOptions = KinematicsOptions(),
                   inputs=(), scaling: str = "manual") -> tuple[OpenSimProject, PipelineResult]:
    """Process a session's walk (with its kinetics) and static with one kinematic model and export them
    (:func:`export_opensim`, ``scaling`` one of :data:`SCALINGS`); returns the project and the walk's result."""
    if session.static is None or session.is_static:
        raise MobileBodyError(f"{session.motion.source}: an OpenSim project needs a walk and its static trial "
                              f"(--static)")
    session.subject.check_plausible(["Bodymass"], "the OpenSim model's mass and the inverse dynamics")
    walk = process(session, options)
    static = process_static(walk, options)
    return export_opensim(walk, static, out, inputs, height=session.subject.get("Height", 0.0) or 0.0,
                          scaling=scaling), walk


def export_opensim(walk: PipelineResult, static: PipelineResult, out: str | Path, inputs=(), *,
                   height: float = 0.0, scaling: str = "manual") -> OpenSimProject:
    """Write the OpenSim project (module docstring) of a walk and its static, both processed with the same
    kinematic model (so the joint centres the model is fitted to are the ones the walk's IK tracks), into
    ``out``; ``height`` (m) is stated in the ScaleTool setup, ``scaling`` (:data:`SCALINGS`) says whether it
    applies our factors or measures the same marker pairs itself.  Returns the project's description."""
    if scaling not in SCALINGS:
        raise MobileBodyError(f"scaling {scaling!r}: choose one of {', '.join(SCALINGS)}")
    out = Path(out)
    rotation = opensim_axes(walk.kinematics.result.progression[:, 0])
    # the static is turned to face OpenSim's +X as well: ScaleTool's IK starts from the model's default pose, and
    # a static facing the other way (walks back along the lab) ends in a wrong pose, and wrong marker places
    static_rotation = opensim_axes(static.kinematics.result.progression[:, 0])
    grf, stance = grf_table(walk.kinematics.trial, rotation)
    fit = fit_gait2392(static.kinematics.result, static.kinematics.trial, static_rotation)
    mass = walk.kinematics.result.parameters.body_mass
    if not mass > 0:
        raise MobileBodyError(f"{walk.session.motion.source}: Bodymass is {mass}: the model is scaled to it")
    with OutputSet([out / name for name in OpenSimProject.FILES], inputs) as outputs:
        names = _trc(outputs, out / "walk.trc", walk, rotation)
        static_names = _trc(outputs, out / "static.trc", static, static_rotation)
        write_mot(outputs.stage(out / "grf.mot"), grf)
        write_external_loads(outputs.stage(out / "external_loads.xml"),
                             [ExternalForce(f"{s}_foot", f"calcn_{s}", f"ground_force_{s}_v", f"ground_force_{s}_p",
                                            f"ground_torque_{s}_") for s in "rl"], "grf.mot")
        fitted = fitted_gait2392(fit)
        fitted.write(outputs.stage(out / "gait2392.osim"), encoding="UTF-8", xml_declaration=True)
        weights = _marker_set(marker_locations(static, static_rotation, fit),
                              outputs.stage(out / "markers_gait2392.xml"))
        static_trial = static.kinematics.trial
        _scale_setup(outputs.stage(out / "setup_scale.xml"), static_names, weights, fit.scales, mass, height,
                     (0.0, (static_trial.n_frames - 1) / static_trial.rate), scaling)
        span = (0.0, (walk.kinematics.trial.n_frames - 1) / walk.kinematics.trial.rate)
        _ik_setup(outputs.stage(out / "setup_ik.xml"), names, weights, span)
        raw = walk.kinematics.filtered.method == "none"
        _id_setup(outputs.stage(out / "setup_id.xml"), span, ID_CUTOFF if raw else ID_CUTOFF_SMOOTHED)
        q = opensim_coordinates(walk.kinematics.result, rotation, fit)
        so_span, note = _so_span(walk.kinematics.trial, stance, q)
        _so_setup(outputs.stage(out / "setup_so.xml"), so_span, ID_CUTOFF if raw else SO_CUTOFF_SMOOTHED, note)
        generic = osim_model(fitted.getroot(), "gait2392 (fitted)")
        write_force_set(outputs.stage(out / "reserve_actuators.xml"), reserve_actuators(generic), "reserves")
        degrees = np.array([not (c.endswith(("_tx", "_ty", "_tz"))) for c in COORDINATES])
        table = Table(("time",) + COORDINATES, np.column_stack([grf.time, np.where(degrees, np.degrees(q), q)]),
                      {"inDegrees": "yes"}, "coordinates (MobileBody)")
        write_mot(outputs.stage(out / "coordinates.mot"), table)
        outputs.stage(out / "README.txt").write_text(_README.format(motion=walk.session.motion.source,
                                                                    model=walk.kinematics.model), encoding="utf-8")
    return OpenSimProject(out, walk.kinematics.model, rotation, names, span, stance, mass, fit, static_rotation)


def _trc(outputs: OutputSet, path: Path, result: PipelineResult, rotation: np.ndarray):
    trial = result.kinematics.trial
    names, markers = _markers_with_virtual_points(trial, result.kinematics.result)
    write_trc(outputs.stage(path), names, markers @ rotation.T, trial.rate, trial.first_frame, name=path.name)
    return names
