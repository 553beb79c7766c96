"""OpenSim's ScaleTool, IK and ID (and, when asked, its static optimisation) run on an exported project, and their
results read back and compared with ours.

OpenSim (the optional ``opensim`` package, ``pip install mobilebody[opensim]``) runs in a child process
(``python -m mobilebody.pipeline.opensim_tools FOLDER``) with the project as its working directory: the tools
resolve the setups' relative paths there and write their log there, a crash in OpenSim's C++ ends the child only,
and no part of MobileBody imports ``opensim``.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MobileBodyError
from ..io.opensim import Table, read_mot
from .muscles import osim_job, run_muscles
from .opensim_export import COORDINATES, OpenSimProject, opensim_coordinates
from .run import PipelineResult

__all__ = ["OpenSimResults", "run_opensim", "read_results", "opensim_available", "TOOLS", "SO_TOOL",
           "OpenSimComparison", "compare_opensim", "SAGITTAL", "sagittal_moments", "StaticOptimisationComparison",
           "compare_static_optimisation"]

#: the setups in the order they run, and the file each one must leave
TOOLS = (("setup_scale.xml", "scaled.osim"), ("setup_ik.xml", "ik.mot"), ("setup_id.xml", "inverse_dynamics.sto"))
#: the static optimisation (AnalyzeTool), run after them when asked, and its files
SO_TOOL = ("setup_so.xml", "walk_StaticOptimization_activation.sto")
SO_FORCES = "walk_StaticOptimization_force.sto"


@dataclass(frozen=True)
class OpenSimResults:
    """OpenSim's outputs of a project: IK coordinates (degrees, metres as written), the IK marker errors per frame
    (m: ``marker_error_RMS``, ``marker_error_max``), the ID generalised forces (N·m, N); the static optimisation's
    activations (muscles) and controls (reserves) and its forces, when it ran."""

    ik: Table
    marker_errors: Table
    inverse_dynamics: Table
    scaled_model: Path
    activations: Table | None = None
    so_forces: Table | None = None


def opensim_available() -> bool:
    return importlib.util.find_spec("opensim") is not None


def run_opensim(folder: str | Path, timeout: float = 1800.0, static_optimisation: bool = False) -> OpenSimResults:
    """Run ScaleTool, IK and ID on the project in ``folder`` (then its static optimisation when asked) and read
    their results.

    Raises MobileBodyError naming the tool when OpenSim is not installed, a tool fails (its last log lines), or a
    tool leaves no result."""
    folder = Path(folder)
    if not opensim_available():
        raise MobileBodyError("OpenSim is not installed: pip install 'mobilebody[opensim]' (the opensim package)")
    command = [sys.executable, "-m", __name__, "."] + (["--static-optimisation"] if static_optimisation else [])
    try:
        done = subprocess.run(command, cwd=folder, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise MobileBodyError(f"{folder}: OpenSim's tools did not finish within {timeout:g} s") from None
    if done.returncode != 0:
        tail = "; ".join((done.stderr or done.stdout).strip().splitlines()[-3:])
        raise MobileBodyError(f"{folder}: OpenSim failed: {tail}")
    return read_results(folder)


def read_results(folder: str | Path) -> OpenSimResults:
    """The results the tools wrote into ``folder`` (the static optimisation's when it ran)."""
    folder = Path(folder)
    optional = [read_mot(folder / name) if (folder / name).exists() else None for name in (SO_TOOL[1], SO_FORCES)]
    return OpenSimResults(read_mot(folder / "ik.mot"), read_mot(folder / "walk_ik_marker_errors.sto"),
                          read_mot(folder / "inverse_dynamics.sto"), folder / "scaled.osim", *optional)


#: the sagittal coordinates compared, each side: coordinate stem -> (our joint, the segment whose lateral axis the
#: coordinate turns about: the pelvis for the hip's flexion, the femur for the knee, our tibia for the ankle)
SAGITTAL = {"hip_flexion": ("Hip", "pelvis"), "knee_angle": ("Knee", "femur"), "ankle_angle": ("Ankle", "tibia")}


@dataclass(frozen=True)
class OpenSimComparison:
    """OpenSim's IK and ID on an exported project against our own kinematics and kinetics.

    ``marker_rms``/``marker_max``: IK's marker error (m), the mean over frames of each frame's RMS and the largest
    single error. ``angle_rms``: RMS over the walk (rad) of OpenSim's minus our value, per coordinate (all of
    Gait2392's but the held ones). ``moment_rms``: RMS over each foot's stance (N·m/kg) of OpenSim's generalised
    force minus our joint moment about the same axis, per sagittal coordinate; ``moment_size``: RMS of our moment
    there, what an output of zero would score.
    """

    marker_rms: float
    marker_max: float
    angle_rms: dict
    moment_rms: dict
    moment_size: dict

    def as_json(self) -> dict:
        """``comparison.json``: millimetres, degrees and N·m/kg."""
        return {"marker_rms_mm": 1000 * self.marker_rms, "marker_max_mm": 1000 * self.marker_max,
                "angle_rms_deg": {k: float(np.degrees(v)) for k, v in self.angle_rms.items()},
                "stance_moment_rms_Nm_per_kg": self.moment_rms, "stance_moment_size_Nm_per_kg": self.moment_size}


def sagittal_moments(walk: PipelineResult) -> dict[str, np.ndarray]:
    """Our joint moments (proximal on distal) about Gait2392's sagittal axes, N·m/kg, (T,) per coordinate name:
    the moment's component along the segment's right-pointing axis (minus our frames' Y, which points left)."""
    kinetics, frames = walk.kinetics.kinetics, walk.kinematics.result.frames
    out = {}
    for side in "LR":
        for stem, (joint, segment) in SAGITTAL.items():
            R = frames["pelvis" if segment == "pelvis" else f"{side} {segment}"]
            out[f"{stem}_{side.lower()}"] = -np.einsum("ti,ti->t", kinetics.moments[side + joint], R[:, :, 1]) \
                / kinetics.body_mass
    return out


@dataclass(frozen=True)
class StaticOptimisationComparison:
    """OpenSim's static optimisation of an exported project against ours on the same files (``scaled.osim``,
    ``ik.mot``, the ground reactions and ``reserve_actuators.xml``): ``time`` (T,), the muscles' ``names``, their
    activations ``ours`` and ``theirs`` (T, M), and per muscle the RMS difference ``rms`` (activation) and OpenSim's
    peak ``peak`` (what the difference is told against)."""

    time: np.ndarray
    names: tuple[str, ...]
    ours: np.ndarray
    theirs: np.ndarray
    rms: np.ndarray
    peak: np.ndarray

    @property
    def relative(self) -> np.ndarray:
        """Each muscle's RMS difference over OpenSim's peak activation."""
        return self.rms / np.maximum(self.peak, 1e-9)

    def as_json(self) -> dict:
        return {"muscles": len(self.names), "frames": int(self.time.size),
                "activation_rms_median": float(np.median(self.rms)), "activation_rms_max": float(self.rms.max()),
                "relative_to_peak_median": float(np.median(self.relative)),
                "relative_to_peak_max": float(self.relative.max()),
                "worst_muscle": self.names[int(np.argmax(self.relative))]}


def compare_static_optimisation(folder: str | Path, activations: Table | None = None) -> StaticOptimisationComparison:
    """Our static optimisation (:func:`~mobilebody.pipeline.muscles.run_muscles`) on the files OpenSim's ran on in
    the project ``folder``, over its span, against its activations (read from the folder unless given).  Both read
    the coordinates as IK wrote them; a setup that low-pass filters them (markers exported unfiltered) is refused,
    since the filters differ."""
    folder = Path(folder)
    if activations is None:
        if not (folder / SO_TOOL[1]).exists():
            raise MobileBodyError(f"{folder}: OpenSim's static optimisation has not run (no {SO_TOOL[1]})")
        activations = read_mot(folder / SO_TOOL[1])
    setup = ET.parse(folder / SO_TOOL[0]).getroot()
    cutoff = float(setup.findtext(".//lowpass_cutoff_frequency_for_coordinates", "-1"))
    if cutoff > 0:
        raise MobileBodyError(f"{folder / SO_TOOL[0]}: the coordinates are low-pass filtered at {cutoff:g} Hz there; "
                              f"ours are read unfiltered, so the two would not compare")
    start, end = (float(setup.findtext(f".//{tag}")) for tag in ("initial_time", "final_time"))
    job = osim_job(folder / "scaled.osim", folder / "ik.mot", grf=folder / "grf.mot",
                   external_loads_path=folder / "external_loads.xml",
                   force_sets=[folder / "reserve_actuators.xml"], start=start, end=end)
    so = run_muscles(job).analysis.optimisation
    names = tuple(n for n in job.model.muscle_names if n in activations.columns)
    ours = so.activations[:, [so.actuators.index(n) for n in names]]
    theirs = np.stack([np.interp(so.time, activations.time, activations[n]) for n in names], axis=1)
    return StaticOptimisationComparison(so.time, names, ours, theirs, np.sqrt(np.mean((ours - theirs) ** 2, axis=0)),
                                        np.abs(theirs).max(axis=0))


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x ** 2))) if x.size else float("nan")


def compare_opensim(project: OpenSimProject, results: OpenSimResults, walk: PipelineResult) -> OpenSimComparison:
    """OpenSim's results of ``project`` against ``walk``, the result it was exported from (with kinetics)."""
    if walk.kinetics is None:
        raise MobileBodyError(f"{walk.session.motion.source}: the comparison needs our kinetics (force plates)")
    time = np.arange(walk.kinematics.trial.n_frames) / walk.kinematics.trial.rate
    ours = opensim_coordinates(walk.kinematics.result, project.rotation, project.fit)
    ik = results.ik
    angles = {}
    for k, name in enumerate(COORDINATES):
        if name in ik.columns and not name.startswith(("mtp", "lumbar", "subtalar")):
            value = np.interp(time, ik.time, ik[name])
            value = np.radians(value) if ik.in_degrees and not name.endswith(("_tx", "_ty", "_tz")) else value
            angles[name] = _rms(value - ours[:, k])
    moments, sizes = {}, {}
    for name, moment in sagittal_moments(walk).items():
        stance = project.stance[name[-1].upper()]
        theirs = np.interp(time, results.inverse_dynamics.time, results.inverse_dynamics[name + "_moment"])
        moments[name] = _rms((theirs / project.body_mass - moment)[stance])
        sizes[name] = _rms(moment[stance])
    errors = results.marker_errors
    return OpenSimComparison(float(np.nanmean(errors["marker_error_RMS"])),
                             float(np.nanmax(errors["marker_error_max"])), angles, moments, sizes)


def _run_tools(folder: Path, static_optimisation: bool) -> int:
    # deferred: OpenSim is an optional extra, imported by this child process only
    import opensim

    opensim.Logger.setLevelString("error")      # the shipped model's bone surfaces are absent: one warning each
    tools = {"setup_scale.xml": opensim.ScaleTool, "setup_ik.xml": opensim.InverseKinematicsTool,
             "setup_id.xml": opensim.InverseDynamicsTool, SO_TOOL[0]: opensim.AnalyzeTool}
    for setup, result in TOOLS + ((SO_TOOL,) if static_optimisation else ()):
        tool = tools[setup](str(folder / setup))
        ok = tool.run()
        if ok is False or not (folder / result).exists():
            print(f"{setup}: the tool failed (no {result})", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(_run_tools(Path(sys.argv[1]), "--static-optimisation" in sys.argv[2:]))
