"""Write ``gait2392_scaling.npz``: OpenSim 4.6's ScaleTool on the generic Gait2392 model, the fixture of
``tests/test_scaling.py`` (``mobilebody.model.muscles.scaling.scale_model`` against OpenSim).

Run from anywhere (paths are relative to this script)::

    .venv/bin/python data/opensim-models/reference/make_scaling_reference.py

Needs the ``opensim`` Python package (4.6, the ``dev`` extra).  Deterministic apart from the timing: the poses come
from ``numpy.random.default_rng(3)``.  Runs in about 2 s; the file is ~0.13 MB.  OpenSim writes only into a temporary
directory (setup file, scaled models); its log file sink is removed so no ``opensim.log`` lands in the repository.

Input: ``mobilebody/io/opensim_models/gait2392_thelen2003muscle.osim`` (B = 12 bodies, J = 12 joints, C = 23
coordinates, M = 92 muscles).  Each run is a ScaleTool setup file written here and run as the command line does
(``osim.ScaleTool(setup).run()``): GenericModelMaker with the generic model and no marker set, ModelScaler only
(``scaling_order manualScale``, a ``Scale`` per named body, ``preserve_mass_distribution true``), MarkerPlacer off,
subject ``mass`` 72.3 kg.  Two runs, ``R`` = ``uniform`` and ``nonuniform``:

* ``uniform``: the factors the C3D route gives (one per segment, equal in x, y, z): pelvis & torso 1.07, femur_r 0.93,
  tibia_r & talus_r 1.04, calcn_r & toes_r 0.97, femur_l 0.95, tibia_l & talus_l 1.02, calcn_l & toes_l 1.01.
* ``nonuniform``: the same with different x, y, z factors on pelvis, femur_r, tibia_l, talus_l (equal generic
  moments: the tie-break of OpenSim's cylinder rule) and calcn_r.

Arrays (bodies, joints, coordinates and muscles in model order; SI units):

* ``body_names`` (B,), ``joint_names`` (J,), ``coordinate_names`` (C,), ``muscle_names`` (M,) str;
  ``moment_arm_coordinates`` (K = 4,) str: knee_angle_r, hip_flexion_r, ankle_angle_r, knee_angle_l.
* ``generic_mass`` (B,) kg; ``subject_mass`` () = 72.3 kg.
* ``q`` (P = 30, C): uniform inside each coordinate's ``[range_min, range_max]``, drawn at once with
  ``numpy.random.default_rng(3).uniform(lo, hi, (30, C))`` (rad, m); the same poses for both runs.
* Per run ``R``:
  ``R_factors`` (B, 3) the scale factors applied (1 for bodies not named);
  ``R_mass`` (B,) kg, ``R_mass_center`` (B, 3) m, ``R_inertia`` (B, 3, 3) kg·m² (about the centre of mass, body
  frame) of the scaled model (``Body.getMass()``, ``getMassCenter()``, ``getInertia()``);
  ``R_parent_translation``, ``R_child_translation`` (J, 3) m: the joints' parent and child offset frame
  translations (``PhysicalOffsetFrame.get_translation()``; zero where the joint attaches the body frame itself);
  ``R_optimal_fiber_length``, ``R_tendon_slack_length`` (M,) m (the scaled model's getters);
  ``R_lengths_default_generic``, ``R_lengths_default_scaled`` (M,) m: musculotendon lengths at the default pose
  (coordinates' ``default_value``) of the generic and the scaled model;
  ``R_lengths`` (P, M) m: ``Muscle.getLength(state)`` of the scaled model at ``q``;
  ``R_moment_arms`` (P, M, K) m: ``Muscle.computeMomentArm(state, coordinate)``;
  ``R_body_origins`` (P, B, 3) m: each body's origin in ground (``Body.getPositionInGround``);
  ``R_cross_check`` (3,) m: max |OpenSim − mobilebody| of the lengths, moment arms and body origins when the scaled
  ``.osim`` OpenSim wrote is read back with ``mobilebody.io.osim.read_osim`` -- the path computation alone, no
  scaling of ours involved (printed, and kept as evidence of the ``mobilebody`` version that wrote the file).
* ``opensim_version``, ``source``, ``script`` () str; ``seconds`` () s: this script's wall time.

What the runs show (printed): OpenSim takes the length ratio for ``optimal_fiber_length`` and
``tendon_slack_length`` at the default pose (``Model::scale`` calls ``applyDefaultConfiguration`` before
``preScale`` and ``initSystem`` before ``postScale``), so their ratios equal
``lengths_default_scaled / lengths_default_generic``; the check is also printed against a non-default pose to show
that it discriminates.
"""

from __future__ import annotations

import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import opensim as osim

HERE = Path(__file__).resolve().parent
ROOT = Path(__file__).resolve().parents[3]
MODEL = ROOT / "mobilebody/io/opensim_models/gait2392_thelen2003muscle.osim"
OUT = HERE / "gait2392_scaling.npz"

SEED = 3
N_POSES = 30
SUBJECT_MASS = 72.3
MOMENT_ARM_COORDINATES = ("knee_angle_r", "hip_flexion_r", "ankle_angle_r", "knee_angle_l")
UNIFORM = {"pelvis": 1.07, "torso": 1.07, "femur_r": 0.93, "tibia_r": 1.04, "talus_r": 1.04, "calcn_r": 0.97,
           "toes_r": 0.97, "femur_l": 0.95, "tibia_l": 1.02, "talus_l": 1.02, "calcn_l": 1.01, "toes_l": 1.01}
RUNS = {
    "uniform": {body: (f, f, f) for body, f in UNIFORM.items()},
    "nonuniform": {body: (f, f, f) for body, f in UNIFORM.items()} | {
        "pelvis": (1.1, 1.0, 0.95), "femur_r": (0.9, 1.1, 1.0), "tibia_l": (1.05, 0.97, 1.02),
        "talus_l": (1.02, 1.04, 1.0), "calcn_r": (0.95, 1.1, 1.0)},
}


def quiet_opensim() -> None:
    """Warnings and errors only, to the console; never an ``opensim.log`` file."""
    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("error")


def write_setup(path: Path, factors: dict[str, tuple[float, float, float]], output: Path) -> None:
    """A ScaleTool setup: manual scales, preserve mass distribution, subject mass, no marker placement."""
    root = ET.Element("OpenSimDocument", Version="40000")
    tool = ET.SubElement(root, "ScaleTool", name="subject")
    ET.SubElement(tool, "mass").text = repr(SUBJECT_MASS)
    ET.SubElement(tool, "height").text = "-1"
    ET.SubElement(tool, "age").text = "-1"
    maker = ET.SubElement(tool, "GenericModelMaker")
    ET.SubElement(maker, "model_file").text = str(MODEL)
    ET.SubElement(maker, "marker_set_file").text = "Unassigned"
    scaler = ET.SubElement(tool, "ModelScaler")
    ET.SubElement(scaler, "apply").text = "true"
    ET.SubElement(scaler, "scaling_order").text = "manualScale"
    ET.SubElement(ET.SubElement(scaler, "MeasurementSet"), "objects")
    scales = ET.SubElement(ET.SubElement(scaler, "ScaleSet"), "objects")
    for body, xyz in factors.items():
        scale = ET.SubElement(scales, "Scale")
        ET.SubElement(scale, "scales").text = " ".join(repr(float(v)) for v in xyz)
        ET.SubElement(scale, "segment").text = body
        ET.SubElement(scale, "apply").text = "true"
    ET.SubElement(scaler, "marker_file").text = "Unassigned"
    ET.SubElement(scaler, "preserve_mass_distribution").text = "true"
    ET.SubElement(scaler, "output_model_file").text = str(output)
    # no <MarkerPlacer>: ScaleTool.run() returns false for one present with apply false (MarkerPlacer's
    # processModel refuses), but only logs that markers were not moved for none
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)


def components(model: osim.Model):
    bodies = [model.getBodySet().get(i) for i in range(model.getBodySet().getSize())]
    joints = [model.getJointSet().get(i) for i in range(model.getJointSet().getSize())]
    coords = [model.getCoordinateSet().get(i) for i in range(model.getCoordinateSet().getSize())]
    muscles = [model.getMuscles().get(i) for i in range(model.getMuscles().getSize())]
    return bodies, joints, coords, muscles


def frame_translation(frame) -> np.ndarray:
    offset = osim.PhysicalOffsetFrame.safeDownCast(frame)
    return np.zeros(3) if offset is None else offset.get_translation().to_numpy()


def inertia_matrix(body) -> np.ndarray:
    inertia = body.getInertia()
    (xx, yy, zz), (xy, xz, yz) = inertia.getMoments().to_numpy(), inertia.getProducts().to_numpy()
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def default_lengths(model: osim.Model) -> np.ndarray:
    state = model.initSystem()
    model.realizePosition(state)
    return np.array([m.getLength(state) for m in components(model)[3]])


def evaluate(model: osim.Model, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lengths (P, M), moment arms (P, M, K) and body origins (P, B, 3) at poses ``q``."""
    state = model.initSystem()
    bodies, _, coords, muscles = components(model)
    by_name = {c.getName(): c for c in coords}
    arm_coords = [by_name[name] for name in MOMENT_ARM_COORDINATES]
    lengths = np.empty((len(q), len(muscles)))
    arms = np.empty((len(q), len(muscles), len(arm_coords)))
    origins = np.empty((len(q), len(bodies), 3))
    for t, pose in enumerate(q):
        for c, value in zip(coords, pose):
            c.setValue(state, float(value), False)
        model.realizePosition(state)
        lengths[t] = [m.getLength(state) for m in muscles]
        arms[t] = [[m.computeMomentArm(state, c) for c in arm_coords] for m in muscles]
        origins[t] = [b.getPositionInGround(state).to_numpy() for b in bodies]
    return lengths, arms, origins


def cross_check(path: Path, q: np.ndarray, lengths, arms, origins) -> np.ndarray:
    """Our lengths, moment arms and body origins on OpenSim's own scaled file: max |difference| of each."""
    sys.path.insert(0, str(ROOT))
    from mobilebody.io.osim import read_osim
    from mobilebody.model.muscles.paths import muscle_paths

    paths = muscle_paths(read_osim(path))
    columns = [paths.skeleton.coordinates.index(c) for c in MOMENT_ARM_COORDINATES]
    ours_arms = paths.moment_arms(q)[:, :, columns]
    ours_origins = paths.skeleton.poses(q).origin[:, 1:]
    return np.array([np.abs(paths.lengths(q) - lengths).max(), np.abs(ours_arms - arms).max(),
                     np.abs(ours_origins - origins).max()])


def run(name: str, factors: dict, q: np.ndarray, tmp: Path, generic_lengths: np.ndarray) -> dict[str, np.ndarray]:
    setup, output = tmp / f"setup_scale_{name}.xml", tmp / f"scaled_{name}.osim"
    write_setup(setup, factors, output)
    assert osim.ScaleTool(str(setup)).run(), f"ScaleTool run {name!r} failed"
    model = osim.Model(str(output))
    model.initSystem()
    bodies, joints, coords, muscles = components(model)
    body_names = [b.getName() for b in bodies]
    assert set(factors) <= set(body_names)
    scaled_lengths = default_lengths(model)
    lengths, arms, origins = evaluate(model, q)
    out = {
        "factors": np.array([factors.get(b, (1.0, 1.0, 1.0)) for b in body_names], float),
        "mass": np.array([b.getMass() for b in bodies]),
        "mass_center": np.array([b.getMassCenter().to_numpy() for b in bodies]),
        "inertia": np.array([inertia_matrix(b) for b in bodies]),
        "parent_translation": np.array([frame_translation(j.getParentFrame()) for j in joints]),
        "child_translation": np.array([frame_translation(j.getChildFrame()) for j in joints]),
        "optimal_fiber_length": np.array([m.getOptimalFiberLength() for m in muscles]),
        "tendon_slack_length": np.array([m.getTendonSlackLength() for m in muscles]),
        "lengths_default_generic": generic_lengths, "lengths_default_scaled": scaled_lengths,
        "lengths": lengths, "moment_arms": arms, "body_origins": origins,
        "cross_check": cross_check(output, q, lengths, arms, origins)}
    summarise(name, out, model, q)
    return {f"{name}_{key}": value for key, value in out.items()}


def summarise(name: str, out: dict, model: osim.Model, q: np.ndarray) -> None:
    generic = osim.Model(str(MODEL))
    _, _, _, muscles = components(generic)
    l_opt = np.array([m.getOptimalFiberLength() for m in muscles])
    l_ts = np.array([m.getTendonSlackLength() for m in muscles])
    ratio_default = out["lengths_default_scaled"] / out["lengths_default_generic"]
    # the same ratio at the first random pose: the pose that OpenSim does not use
    generic_at_q0, scaled_at_q0 = evaluate(generic, q[:1])[0][0], out["lengths"][0]
    ratio_q0 = scaled_at_q0 / generic_at_q0
    l_opt_ratio, l_ts_ratio = out["optimal_fiber_length"] / l_opt, out["tendon_slack_length"] / l_ts
    print(f"{name}: total mass {out['mass'].sum():.12g} kg; l_opt ratio - length ratio at the default pose: "
          f"max {np.abs(l_opt_ratio - ratio_default).max():.1e}, l_ts {np.abs(l_ts_ratio - ratio_default).max():.1e}; "
          f"at q[0] instead: {np.abs(l_opt_ratio - ratio_q0).max():.1e}")
    lengths, arms, origins = out["cross_check"]
    print(f"  read_osim on OpenSim's scaled file vs OpenSim: lengths {lengths:.1e} m, moment arms {arms:.1e} m, "
          f"body origins {origins:.1e} m")


def main() -> None:
    start = time.perf_counter()
    quiet_opensim()
    generic = osim.Model(str(MODEL))
    generic.initSystem()
    bodies, joints, coords, muscles = components(generic)
    lo = np.array([c.getRangeMin() for c in coords])
    hi = np.array([c.getRangeMax() for c in coords])
    q = np.random.default_rng(SEED).uniform(lo, hi, (N_POSES, len(coords)))
    generic_lengths = default_lengths(generic)
    out: dict[str, np.ndarray] = {
        "body_names": np.array([b.getName() for b in bodies]), "joint_names": np.array([j.getName() for j in joints]),
        "coordinate_names": np.array([c.getName() for c in coords]),
        "muscle_names": np.array([m.getName() for m in muscles]),
        "moment_arm_coordinates": np.array(MOMENT_ARM_COORDINATES),
        "generic_mass": np.array([b.getMass() for b in bodies]), "subject_mass": np.array(SUBJECT_MASS), "q": q}
    with tempfile.TemporaryDirectory() as tmp:
        for name, factors in RUNS.items():
            out |= run(name, factors, q, Path(tmp), generic_lengths)
    out |= {"opensim_version": np.array(osim.__version__),
            "source": np.array("mobilebody/io/opensim_models/gait2392_thelen2003muscle.osim"),
            "script": np.array("data/opensim-models/reference/make_scaling_reference.py"),
            "seconds": np.array(time.perf_counter() - start)}
    np.savez_compressed(OUT, **out)
    with np.load(OUT) as check:                          # the file loads without pickles
        assert set(check.files) == set(out)
    print(f"{OUT.name}: {OUT.stat().st_size / 1e6:.2f} MB, {len(out)} arrays, {float(out['seconds']):.1f} s")


if __name__ == "__main__":
    main()
