"""Write ``gait2392_paths.npz`` and ``gait2392_dynamics.npz``: OpenSim 4.6's muscle paths, inverse dynamics, static
optimisation and joint reactions for Gait2392, the reference fixtures for ``mobilebody``'s own implementations.

Run from anywhere (paths are relative to this script, inputs are the repository's copies)::

    .venv/bin/python data/opensim-models/reference/make_muscle_reference.py [paths|dynamics]

Needs the ``opensim`` Python package (4.6, the ``dev`` extra).  Deterministic apart from the timings: the poses come
from ``numpy.random.default_rng(2392)`` and OpenSim's solvers are deterministic.  Runs in about 1 min (lengths and
moment arms ~27 s, static optimisation ~10 s, the check of its forces against inverse dynamics ~15 s).  OpenSim's tools write only into a temporary directory; its log file sink
is removed so no ``opensim.log`` lands in the repository (it would otherwise appear next to the model file).

``gait2392_paths.npz`` -- model ``../Gait2392_Simbody/subject01_simbody.osim`` (C = 23 coordinates, M = 92 muscles)
====================================================================================================================

* ``coordinate_names`` (C,) str, model order (``model.getCoordinateSet()``); ``coordinate_is_rotational`` (C,) bool.
* ``muscle_names`` (M,) str, model order (``model.getMuscles()``).
* ``q_walk`` (T=211, C): every frame of ``../Gait2392_Simbody/subject01_walk1_ik.mot`` (0.5-4.0 s, 60 Hz), rad for
  rotational coordinates (the file is in degrees, header ``inDegrees=yes``) and m for the pelvis translations; a
  coordinate missing from the file would be at its default value (none is: the file has exactly the model's 23
  coordinates).  ``time_walk`` (T,) s.
* ``q_random`` (R=60, C): uniform inside each coordinate's ``[range_min, range_max]`` drawn at once with
  ``numpy.random.default_rng(2392).uniform(lo, hi, (60, C))``; locked coordinates would be put back at their
  default (none is locked in this model).  Note the pelvis translations are drawn in their (irrelevant) ranges too.
* ``lengths_walk`` (T, M), ``lengths_random`` (R, M): ``Muscle.getLength(state)``, m (musculotendon path length).
* ``moment_arms_walk`` (T, M, C), ``moment_arms_random`` (R, M, C): ``Muscle.computeMomentArm(state, coordinate)``
  for **every** muscle-coordinate pair (all 92 x 23 were affordable, so there is no ``computed`` mask), m for
  rotational coordinates (-dL/dq); for the pelvis translations it is dimensionless and zero.  Stored exactly as OpenSim
  returns them (it returns exactly 0 for pairs the muscle does not span).
* ``path_points_walk`` (T, M), ``path_points_random`` (R, M) int16: number of points in OpenSim's current path
  (``GeometryPath.getCurrentPath(state).getSize()``): fixed + moving + the conditional via points active in that pose
  -- the evidence that the conditional via points respond (see ``conditional_muscles``).
* ``spans`` (M, C) bool: |moment arm| > 1e-9 m in some pose of either set (262 pairs).  Of the other pairs OpenSim
  returns exactly 0 for most and round-off (|r| ~ 1e-15) for some; both are stored as returned.
* ``conditional_muscles`` (K,) str: muscles whose point count changes over ``q_walk`` or ``q_random``.
* ``opensim_seconds_walk``, ``opensim_seconds_random`` () s: wall time (``time.perf_counter``) OpenSim took for the
  lengths and moment arms of that pose set, including setting q (``Coordinate.setValue(state, v, False)`` for all,
  no assembly: gait2392 has no constraints; the knee translations are functions of knee_angle inside the
  CustomJoint) and ``realizePosition`` per pose; the path-point counting is not timed.
* ``opensim_version``, ``source``, ``script`` () str.

``gait2392_dynamics.npz`` -- OpenSim's tutorial "Estimating Joint Reaction Loads" rerun under OpenSim 4.6
=========================================================================================================

Inputs (``../Estimating_Joint_Reaction_Loads/``): model ``subject01_simbody_adjusted_StaticOp.osim`` (92 muscles,
no actuators of its own) with ``gait2392_SO_weak_Residual_Actuators.xml`` appended (6 pelvis residuals FX FY FZ MX
MY MZ; ``replace_force_set`` false), external loads ``foot_floor_loads.xml`` (which reads
``subject01_walk1_grf.mot``), coordinates ``subject01_walk1_Kinematics.sto`` (degrees, 1 kHz, 0.5-1.999 s), no
low-pass, times 0.5 to 1.999 s, ``step_interval`` 10.  The tutorial's setup files name
``subject01_simbody_adjusted.osim`` (absent) and a Windows ``forces_file`` path, so the tools are built here with
the API -- same settings as ``setup_static_optimization.xml`` / ``setup_JointReaction.xml`` (checked against them
below), except the joint list -- printed to a temporary setup file and run with ``osim.AnalyzeTool(setup)``, the
command-line path.  Run 1: ``StaticOptimization`` (activation exponent 2, ``use_model_force_set`` and
``use_muscle_physiology`` true) + ``Kinematics``; run 2: ``JointReaction`` reading run 1's force file.
F = 151 analysis frames (0.50, 0.51, ..., 1.99 and the final 1.999 s), C = 23, A = 98 actuators, J = 6 joints.

* ``time`` (F,) s.
* ``coordinate_names`` (C,) str (model order), ``coordinate_is_rotational`` (C,) bool.
* ``q``, ``u`` (F, C): the coordinates and speeds OpenSim used at each frame, rad, rad/s (m, m/s for the pelvis
  translations), from the ``Kinematics`` analysis (``in_degrees`` false).  AnalyzeTool takes q as the file's
  samples (degrees -> rad) and u as the derivative of a quintic GCV spline through them (no smoothing).
* ``udot`` (F, C): the accelerations static optimisation had to match, rad/s^2 -- the first derivative of the quintic
  ``GCVSplineSet`` through the states storage's speed columns (what ``StaticOptimizationTarget`` evaluates:
  ``GCVSplineSet(5, statesStore)``, ``calcDerivative``), recomputed here with OpenSim's own GCVSplineSet on
  AnalyzeTool's states storage.  (The ``Kinematics`` analysis' own ``dudt`` is **not** this: it is the forward-
  dynamics acceleration of the model with its muscles at their default state, so it is not stored.)
* ``actuator_names`` (A,) str: the 92 muscles (model order) then FX FY FZ MX MY MZ (file order).
* ``forces`` (F, A): OpenSim's ``StaticOptimization_force.sto``, N (muscles) and N / N·m (residuals = control x
  optimal force 1 N / 1 N·m); ``activations`` (F, A): ``StaticOptimization_activation.sto`` (muscles: activation,
  residuals: control).
* ``muscle_force_per_activation`` (F, M) N: ``Thelen2003Muscle.calcInextensibleTendonActiveFiberForce(state, 1.0)``
  at (q, u) of each frame, the factor SO multiplies activations by (``use_muscle_physiology``: rigid tendon, active
  force-length x force-velocity x cos(pennation), **no passive fibre force**): forces = activations x this.
* ``muscle_generalized_forces`` (F, C) N·m / N: sum over muscles of SO force x ``computeMomentArm`` at each frame's
  q; off the pelvis (no residuals act there) it equals ``id_generalized_forces`` up to SO's convergence.
* ``external_names`` (E=18,) str, ``external_forces`` (F, E): the external-load columns of the SO force file
  (``calcn_r_right_foot_Fx`` ... ``calcn_l_left_foot_Tz``), N, m, N·m in ground, i.e. the GRF as OpenSim applied it.
* ``jr_names`` (J,) str, e.g. ``knee_r_on_tibia_r_in_tibia_r``: joints hip_r knee_r ankle_r hip_l knee_l ankle_l,
  load on the child body expressed in the child frame; ``jr_columns`` (J, 9) str: OpenSim's exact column names
  (``<jr_name>_fx fy fz mx my mz px py pz``); ``jr_force`` (F, J, 3) N, ``jr_moment`` (F, J, 3) N·m, ``jr_point``
  (F, J, 3) m (point of application, in the child frame, = the joint centre: all zeros here).
* ``id_generalized_forces`` (F, C): inverse dynamics generalized forces, N·m / N, from
  ``osim.InverseDynamicsSolver.solve(state, udot)`` on the same model (muscles off, no residuals) with the same
  ExternalLoads, at exactly the (q, u, udot) above -- the generalized forces SO's actuators must produce (plus
  nothing else: SO applies no passive muscle force).  ``id_tool_generalized_forces`` (F, C): the same from
  ``InverseDynamicsTool`` on the same kinematics and loads (no filtering, forces_to_exclude Muscles), which
  differentiates its own spline twice (q'' instead of d/dt of the sampled u spline): shows the size of that choice.
* ``so_seconds`` () s: wall time of run 1 (``AnalyzeTool.run()``: SO + the cheap Kinematics analysis);
  ``jr_seconds``, ``id_seconds`` () s likewise.
* The tutorial's ``OutputReference/ResultsStaticOptimization/`` (from an older OpenSim, >= 4.0 by its column
  names; README.txt: last updated for OpenSim 4.2) at the same F times (identical time stamps; selected, not
  interpolated): ``ref42_actuator_names`` (98,), ``ref42_forces`` (F, 98), ``ref42_activations`` (F, 98),
  ``ref42_external_forces`` (F, 18); its joint reactions are for other joints (ground_pelvis on pelvis in ground,
  hip_r on femur_r in femur_r, hip_r on pelvis in femur_r): ``ref42_jr_names`` (3,), ``ref42_jr_force`` (F, 3, 3) N.
  The OutputReference folder is not in the repository (only these arrays are): it is read from
  ``../Estimating_Joint_Reaction_Loads/OutputReference/`` or the shared source folder it was copied from when
  present; otherwise the ``ref42_*`` arrays are carried over from the existing ``gait2392_dynamics.npz``.
* ``opensim_version``, ``source`` (the input folder), ``script``, ``setup_so_xml`` / ``setup_jr_xml`` /
  ``setup_id_xml`` () str: the generated setup files as run, with the temporary directory written ``<tmp>`` and
  the absolute input paths as ``data/opensim-models/...`` (so the file does not depend on where it was made).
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
DATA = HERE.parent
PATHS_MODEL = DATA / "Gait2392_Simbody" / "subject01_simbody.osim"
IK_MOT = DATA / "Gait2392_Simbody" / "subject01_walk1_ik.mot"
JR_DIR = DATA / "Estimating_Joint_Reaction_Loads"
JR_MODEL = JR_DIR / "subject01_simbody_adjusted_StaticOp.osim"
JR_ACTUATORS = JR_DIR / "gait2392_SO_weak_Residual_Actuators.xml"
JR_LOADS = JR_DIR / "foot_floor_loads.xml"
JR_KINEMATICS = JR_DIR / "subject01_walk1_Kinematics.sto"
JR_SETUP_SO = JR_DIR / "setup_static_optimization.xml"
JR_SETUP_JR = JR_DIR / "setup_JointReaction.xml"
#: the tutorial's reference outputs: read from the shared source if present (they are not copied whole)
REF_DIRS = (JR_DIR / "OutputReference" / "ResultsStaticOptimization",
            Path("/work/shared/data/opensim-models/Estimating_Joint_Reaction_Loads/OutputReference"
                 "/ResultsStaticOptimization"))
OUT_PATHS = HERE / "gait2392_paths.npz"
OUT_DYNAMICS = HERE / "gait2392_dynamics.npz"

SEED = 2392
N_RANDOM_POSES = 60
T_START, T_END, STEP_INTERVAL = 0.5, 1.999, 10
JR_JOINTS = ("hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l")
JR_SUFFIXES = ("fx", "fy", "fz", "mx", "my", "mz", "px", "py", "pz")


# ----------------------------------------------------------------------------------------------------------- helpers
def read_storage(path: Path) -> tuple[dict[str, str], list[str], np.ndarray]:
    """Header key=value pairs, column labels (incl. time) and data (rows, columns) of an OpenSim .sto/.mot file."""
    header: dict[str, str] = {}
    with open(path) as f:
        for line in f:
            if line.strip().lower() == "endheader":
                break
            if "=" in line:
                key, _, value = line.strip().partition("=")
                header[key.strip()] = value.strip()
        labels = f.readline().split()
        data = np.loadtxt(f, ndmin=2)
    assert data.shape[1] == len(labels), f"{path.name}: {data.shape[1]} values for {len(labels)} labels"
    return header, labels, data


def quiet_opensim(log_file: Path | None = None) -> None:
    """Warnings and errors only, to the console (and to ``log_file`` if given); never an ``opensim.log`` file."""
    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("warn")
    if log_file is not None:
        osim.Logger.addFileSink(str(log_file))


def coordinates(model: osim.Model) -> list:
    cs = model.getCoordinateSet()
    return [cs.get(i) for i in range(cs.getSize())]


def is_rotational(coords) -> np.ndarray:
    return np.array([c.getMotionType() == osim.Coordinate.Rotational for c in coords])


def setup_value(path: Path, tag: str) -> str:
    """Text of the first <tag> in an OpenSim setup file (to check the programmatic tools against the tutorial's)."""
    element = ET.parse(path).getroot().find(f".//{tag}")
    assert element is not None, f"{path.name} has no <{tag}>"
    return (element.text or "").strip()


# -------------------------------------------------------------------------------------------------------- muscle paths
def make_paths() -> dict[str, np.ndarray]:
    quiet_opensim()
    model = osim.Model(str(PATHS_MODEL))
    state = model.initSystem()
    coords = coordinates(model)
    muscles = [model.getMuscles().get(i) for i in range(model.getMuscles().getSize())]
    paths = [osim.GeometryPath.safeDownCast(m.getPath()) for m in muscles]
    C, M = len(coords), len(muscles)
    names = [c.getName() for c in coords]
    rot = is_rotational(coords)
    default = np.array([c.getDefaultValue() for c in coords])
    locked = np.array([c.getDefaultLocked() for c in coords])

    header, labels, data = read_storage(IK_MOT)
    in_degrees = header.get("inDegrees", "no").lower() == "yes"
    extra = [name for name in labels[1:] if name not in names]
    missing = [name for name in names if name not in labels]
    q_walk = np.tile(default, (len(data), 1))
    for j, name in enumerate(names):
        if name in labels:
            column = data[:, labels.index(name)]
            q_walk[:, j] = np.deg2rad(column) if (in_degrees and rot[j]) else column
    print(f"{IK_MOT.name}: {len(data)} frames {data[0, 0]:.3f}-{data[-1, 0]:.3f} s, inDegrees={in_degrees}; "
          f"columns not in the model: {extra or 'none'}; coordinates not in the file: {missing or 'none'}")

    rng = np.random.default_rng(SEED)
    lo = np.array([c.getRangeMin() for c in coords])
    hi = np.array([c.getRangeMax() for c in coords])
    q_random = rng.uniform(lo, hi, (N_RANDOM_POSES, C))
    q_random[:, locked] = default[locked]

    def evaluate(q: np.ndarray):
        T = len(q)
        lengths, arms = np.empty((T, M)), np.empty((T, M, C))
        points = np.empty((T, M), dtype=np.int16)
        seconds = 0.0
        for t in range(T):
            start = time.perf_counter()
            for c, value in zip(coords, q[t]):
                c.setValue(state, float(value), False)
            model.realizePosition(state)
            lengths[t] = [m.getLength(state) for m in muscles]
            for i, m in enumerate(muscles):
                arms[t, i] = [m.computeMomentArm(state, c) for c in coords]
            seconds += time.perf_counter() - start
            points[t] = [p.getCurrentPath(state).getSize() for p in paths]
        return lengths, arms, points, seconds

    out: dict[str, np.ndarray] = {
        "coordinate_names": np.array(names), "coordinate_is_rotational": rot,
        "muscle_names": np.array([m.getName() for m in muscles]),
        "time_walk": data[:, 0], "q_walk": q_walk, "q_random": q_random}
    for key, q in (("walk", q_walk), ("random", q_random)):
        lengths, arms, points, seconds = evaluate(q)
        out |= {f"lengths_{key}": lengths, f"moment_arms_{key}": arms, f"path_points_{key}": points,
                f"opensim_seconds_{key}": np.array(seconds)}
        print(f"  {key}: {len(q)} poses, lengths + moment arms in {seconds:.1f} s "
              f"({seconds / len(q) * 1e3:.0f} ms per pose, {M * C} moment arms each)")
    varies = (out["path_points_walk"].min(0) != out["path_points_walk"].max(0)) | \
             (out["path_points_random"].min(0) != out["path_points_random"].max(0))
    out["conditional_muscles"] = np.array([m.getName() for m, v in zip(muscles, varies) if v])
    all_arms = np.concatenate([out["moment_arms_walk"], out["moment_arms_random"]])
    out["spans"] = (np.abs(all_arms) > 1e-9).any(axis=0)
    out |= {"opensim_version": np.array(osim.__version__),
            "source": np.array("data/opensim-models/Gait2392_Simbody/subject01_simbody.osim + subject01_walk1_ik.mot"),
            "script": np.array("data/opensim-models/reference/make_muscle_reference.py")}

    exact_zero = (all_arms == 0).all(axis=0)
    print(f"  muscle-coordinate pairs: {int(out['spans'].sum())} of {M * C} span the coordinate (|r| > 1e-9 m), "
          f"{int((~exact_zero & ~out['spans']).sum())} others have round-off only (max "
          f"{np.abs(all_arms[:, ~exact_zero & ~out['spans']]).max():.1e}), {int(exact_zero.sum())} exactly 0; conditional via points switch in "
          f"{len(out['conditional_muscles'])} muscles: {', '.join(out['conditional_muscles'])}")
    return out


# ------------------------------------------------------------------------------------------------------------ dynamics
def analyze_tool(name: str, results: Path) -> osim.AnalyzeTool:
    """An AnalyzeTool with the tutorial's common settings (model, appended residuals, loads, kinematics, times)."""
    tool = osim.AnalyzeTool()
    tool.setName(name)
    tool.setModelFilename(str(JR_MODEL))
    tool.setReplaceForceSet(False)
    force_sets = osim.ArrayStr()
    force_sets.append(str(JR_ACTUATORS))
    tool.setForceSetFiles(force_sets)
    tool.setResultsDir(str(results))
    tool.setOutputPrecision(20)
    tool.setInitialTime(T_START)
    tool.setFinalTime(T_END)
    tool.setSolveForEquilibrium(False)
    tool.setExternalLoadsFileName(str(JR_LOADS))
    tool.setCoordinatesFileName(str(JR_KINEMATICS))
    tool.setLowpassCutoffFrequency(-1.0)
    return tool


def timed_analysis(analysis, start=T_START, end=T_END, step=STEP_INTERVAL, in_degrees=True):
    analysis.setStartTime(start)
    analysis.setEndTime(end)
    analysis.setStepInterval(step)
    analysis.setInDegrees(in_degrees)
    return analysis


def check_tutorial_settings() -> None:
    """The programmatic settings are the tutorial's (apart from the model name, forces_file path and joint list)."""
    for setup in (JR_SETUP_SO, JR_SETUP_JR):
        assert setup_value(setup, "force_set_files") == JR_ACTUATORS.name
        assert setup_value(setup, "replace_force_set") == "false"
        assert setup_value(setup, "external_loads_file") == JR_LOADS.name
        assert setup_value(setup, "coordinates_file") == JR_KINEMATICS.name
        assert float(setup_value(setup, "lowpass_cutoff_frequency_for_coordinates")) < 0
        assert float(setup_value(setup, "initial_time")) == T_START
        assert float(setup_value(setup, "final_time")) == T_END
        assert setup_value(setup, "solve_for_equilibrium_for_auxiliary_states") == "false"
    assert int(setup_value(JR_SETUP_SO, "step_interval")) == STEP_INTERVAL
    assert float(setup_value(JR_SETUP_SO, "activation_exponent")) == 2.0
    assert setup_value(JR_SETUP_SO, "use_model_force_set") == "true"
    assert setup_value(JR_SETUP_SO, "use_muscle_physiology") == "true"
    assert int(setup_value(JR_SETUP_JR, "step_interval")) == STEP_INTERVAL
    assert setup_value(JR_SETUP_SO, "model_file") == "subject01_simbody_adjusted.osim"   # absent: hence the API


def reference_dir() -> Path | None:
    for directory in REF_DIRS:
        if (directory / "subject01_StaticOptimization_force.sto").exists():
            return directory
    return None


def select_times(times: np.ndarray, data: np.ndarray, want: np.ndarray, name: str) -> np.ndarray:
    index = np.array([int(np.argmin(np.abs(times - t))) for t in want])
    assert np.allclose(times[index], want, atol=1e-9), f"{name}: time stamps differ from the analysis frames"
    return data[index]


def make_dynamics() -> dict[str, np.ndarray]:
    check_tutorial_settings()
    with tempfile.TemporaryDirectory(prefix="gait2392_so_") as tmp_name:
        tmp = Path(tmp_name)
        log_file = tmp / "opensim_warnings.log"
        quiet_opensim(log_file)

        # ---- run 1: static optimisation + kinematics
        tool = analyze_tool("subject01", tmp / "ResultsStaticOptimization")
        so = timed_analysis(osim.StaticOptimization())
        so.setName("StaticOptimization")
        so.setUseModelForceSet(True)
        so.setActivationExponent(2.0)
        so.setUseMusclePhysiology(True)
        tool.getAnalysisSet().cloneAndAppend(so)
        kin = timed_analysis(osim.Kinematics(), in_degrees=False)
        kin.setName("Kinematics")
        tool.getAnalysisSet().cloneAndAppend(kin)
        setup_so = tmp / "setup_so.xml"
        tool.printToXML(str(setup_so))
        runner = osim.AnalyzeTool(str(setup_so))
        start = time.perf_counter()
        assert runner.run(), "StaticOptimization run failed"
        so_seconds = time.perf_counter() - start
        results = tmp / "ResultsStaticOptimization"

        # the states storage AnalyzeTool made (q from the file, u = spline derivative), and SO's target udot
        states = runner.getStatesStorage()
        _, force_labels, force_data = read_storage(results / "subject01_StaticOptimization_force.sto")
        _, act_labels, act_data = read_storage(results / "subject01_StaticOptimization_activation.sto")
        _, q_labels, q_data = read_storage(results / "subject01_Kinematics_q.sto")
        _, u_labels, u_data = read_storage(results / "subject01_Kinematics_u.sto")
        frames = force_data[:, 0]
        model = runner.getModel()
        coords = coordinates(model)
        names = [c.getName() for c in coords]
        rot = is_rotational(coords)
        splines = osim.GCVSplineSet(5, states)
        state_labels = [states.getColumnLabels().get(i) for i in range(states.getColumnLabels().getSize())]
        udot = np.empty((len(frames), len(coords)))
        q_states = np.empty_like(udot)
        u_states = np.empty_like(udot)
        for j, c in enumerate(coords):
            path = c.getAbsolutePathString()
            iq, iu = state_labels.index(path + "/value") - 1, state_labels.index(path + "/speed") - 1
            spline_u = splines.get(path + "/speed")
            for k, t in enumerate(frames):
                udot[k, j] = spline_u.calcDerivative(osim.StdVectorInt([0]), osim.Vector(1, float(t)))
                q_states[k, j] = splines.get(path + "/value").calcValue(osim.Vector(1, float(t)))
                u_states[k, j] = spline_u.calcValue(osim.Vector(1, float(t)))
            assert iq >= 0 and iu >= 0
        q = np.column_stack([q_data[:, q_labels.index(n)] for n in names])
        u = np.column_stack([u_data[:, u_labels.index(n)] for n in names])
        assert np.allclose(q_data[:, 0], frames) and np.allclose(u_data[:, 0], frames)
        kin_vs_states = (np.abs(q - q_states).max(), np.abs(u - u_states).max())

        actuators = model.getActuators()
        actuator_names = [actuators.get(i).getName() for i in range(actuators.getSize())]
        muscles = model.getMuscles()
        muscle_names = [muscles.get(i).getName() for i in range(muscles.getSize())]
        assert actuator_names[:len(muscle_names)] == muscle_names
        forces = np.column_stack([force_data[:, force_labels.index(n)] for n in actuator_names])
        activations = np.column_stack([act_data[:, act_labels.index(n)] for n in actuator_names])
        assert np.allclose(act_data[:, 0], frames)
        external_names = [n for n in force_labels[1:] if n not in actuator_names]
        external = np.column_stack([force_data[:, force_labels.index(n)] for n in external_names])

        # what SO multiplies activations by: rigid-tendon active fibre force at a = 1 at each frame's (q, u)
        fs_model = osim.Model(str(JR_MODEL))
        fs_state = fs_model.initSystem()
        fs_coords = coordinates(fs_model)
        fs_muscles = [osim.Thelen2003Muscle.safeDownCast(fs_model.getMuscles().get(i))
                      for i in range(fs_model.getMuscles().getSize())]
        per_activation = np.empty((len(frames), len(fs_muscles)))
        muscle_tau = np.empty((len(frames), len(fs_coords)))
        for k, t in enumerate(frames):
            fs_state.setTime(float(t))
            for c, qv, uv in zip(fs_coords, q[k], u[k]):
                c.setValue(fs_state, float(qv), False)
                c.setSpeedValue(fs_state, float(uv))
            fs_model.realizeVelocity(fs_state)
            per_activation[k] = [m.calcInextensibleTendonActiveFiberForce(fs_state, 1.0) for m in fs_muscles]
            arms = np.array([[m.computeMomentArm(fs_state, c) for c in fs_coords] for m in fs_muscles])
            muscle_tau[k] = forces[k, :len(fs_muscles)] @ arms

        # ---- run 2: joint reactions from the SO forces
        tool = analyze_tool("subject01", tmp / "ResultsJointReaction")
        jr = timed_analysis(osim.JointReaction())
        jr.setName("JointReaction")
        jr.setForcesFileName(str(results / "subject01_StaticOptimization_force.sto"))
        jr.setJointNames(_array_str(JR_JOINTS))
        jr.setOnBody(_array_str(("child",)))
        jr.setInFrame(_array_str(("child",)))
        tool.getAnalysisSet().cloneAndAppend(jr)
        setup_jr = tmp / "setup_jr.xml"
        tool.printToXML(str(setup_jr))
        runner_jr = osim.AnalyzeTool(str(setup_jr))
        start = time.perf_counter()
        assert runner_jr.run(), "JointReaction run failed"
        jr_seconds = time.perf_counter() - start
        _, jr_labels, jr_data = read_storage(tmp / "ResultsJointReaction" / "subject01_JointReaction_ReactionLoads.sto")
        assert np.allclose(jr_data[:, 0], frames)
        jr_names = [lab[:-3] for lab in jr_labels[1::9]]
        jr_columns = np.array(jr_labels[1:]).reshape(len(jr_names), 9)
        assert all(col.endswith("_" + s) for row in jr_columns for col, s in zip(row, JR_SUFFIXES))
        jr_values = jr_data[:, 1:].reshape(len(frames), len(jr_names), 9)

        # ---- inverse dynamics at SO's (q, u, udot): InverseDynamicsSolver, muscles off, same external loads
        start = time.perf_counter()
        id_forces = inverse_dynamics_solver(q, u, udot, frames)
        id_seconds = time.perf_counter() - start
        id_tool = inverse_dynamics_tool(tmp, frames, names)

        warnings = log_file.read_text().splitlines() if log_file.exists() else []
        assert any("Actuator forces will be constructed from" in w for w in warnings), \
            "JointReaction did not use the SO force file"
        osim.Logger.removeFileSink()
        setup_texts = {key: np.array(path.read_text().replace(str(tmp), "<tmp>").replace(str(DATA), "data/opensim-models"))
                       for key, path in (("setup_so_xml", setup_so), ("setup_jr_xml", setup_jr),
                                         ("setup_id_xml", tmp / "setup_id.xml"))}

    out: dict[str, np.ndarray] = {
        "time": frames, "coordinate_names": np.array(names), "coordinate_is_rotational": rot,
        "q": q, "u": u, "udot": udot,
        "actuator_names": np.array(actuator_names), "forces": forces, "activations": activations,
        "muscle_force_per_activation": per_activation, "muscle_generalized_forces": muscle_tau,
        "external_names": np.array(external_names), "external_forces": external,
        "jr_names": np.array(jr_names), "jr_columns": jr_columns,
        "jr_force": jr_values[:, :, 0:3], "jr_moment": jr_values[:, :, 3:6], "jr_point": jr_values[:, :, 6:9],
        "id_generalized_forces": id_forces, "id_tool_generalized_forces": id_tool,
        "so_seconds": np.array(so_seconds), "jr_seconds": np.array(jr_seconds), "id_seconds": np.array(id_seconds),
        "opensim_version": np.array(osim.__version__),
        "source": np.array("data/opensim-models/Estimating_Joint_Reaction_Loads/"),
        "script": np.array("data/opensim-models/reference/make_muscle_reference.py")} | setup_texts

    ref = reference_dir()
    if ref is None and OUT_DYNAMICS.exists():
        with np.load(OUT_DYNAMICS) as previous:
            kept = {k: previous[k] for k in previous.files if k.startswith("ref42_")}
            assert not kept or np.allclose(previous["time"], frames), "the previous file has other frames"
        out |= kept
        print(f"  the tutorial's OutputReference is not available: {len(kept)} ref42_* arrays kept from "
              f"{OUT_DYNAMICS.name}")
    elif ref is None:
        print("  (the tutorial's OutputReference is not available: the ref42_* arrays are left out)")
    else:
        _, rl, rd = read_storage(ref / "subject01_StaticOptimization_force.sto")
        _, al, ad = read_storage(ref / "subject01_StaticOptimization_activation.sto")
        _, jl, jd = read_storage(ref / "subject01_JointReaction_ReactionLoads.sto")
        ref_actuators = [n for n in rl[1:] if n in al]
        ref_external = [n for n in rl[1:] if n not in al]
        rd, ad, jd = (select_times(x[:, 0], x, frames, "reference") for x in (rd, ad, jd))
        ref_jr_names = [lab[:-3] for lab in jl[1::9]]
        out |= {"ref42_actuator_names": np.array(ref_actuators),
                "ref42_forces": np.column_stack([rd[:, rl.index(n)] for n in ref_actuators]),
                "ref42_activations": np.column_stack([ad[:, al.index(n)] for n in ref_actuators]),
                "ref42_external_forces": np.column_stack([rd[:, rl.index(n)] for n in ref_external]),
                "ref42_jr_names": np.array(ref_jr_names),
                "ref42_jr_force": jd[:, 1:].reshape(len(frames), len(ref_jr_names), 9)[:, :, 0:3]}
        assert ref_external == external_names

    summarise_dynamics(out, warnings, kin_vs_states)
    return out


def _array_str(values) -> osim.ArrayStr:
    array = osim.ArrayStr()
    for value in values:
        array.append(value)
    return array


def inverse_dynamics_solver(q, u, udot, frames) -> np.ndarray:
    """Generalized forces (F, C) in coordinate-set order from InverseDynamicsSolver at the given q, u, udot."""
    model = osim.Model(str(JR_MODEL))
    loads = osim.ExternalLoads(str(JR_LOADS), True)
    loads.setDataFileName(str(JR_LOADS.parent / loads.getDataFileName()))
    model.addModelComponent(loads)
    for i in range(model.getMuscles().getSize()):
        model.getMuscles().get(i).set_appliesForce(False)
    state = model.initSystem()
    coords = coordinates(model)
    # the mobility (U) index of each coordinate: the state's U is in multibody-tree order, not coordinate-set order
    u_index = []
    for c in coords:
        for other in coords:
            other.setSpeedValue(state, 0.0)
        c.setSpeedValue(state, 1.0)
        u_index.append(int(np.argmax(np.abs(state.getU().to_numpy()))))
    assert sorted(u_index) == list(range(len(coords)))
    solver = osim.InverseDynamicsSolver(model)
    out = np.empty((len(frames), len(coords)))
    for k, t in enumerate(frames):
        state.setTime(float(t))
        for c, qv, uv in zip(coords, q[k], u[k]):
            c.setValue(state, float(qv), False)
            c.setSpeedValue(state, float(uv))
        model.realizeVelocity(state)
        acc = np.zeros(len(coords))
        acc[u_index] = udot[k]
        tau = solver.solve(state, osim.Vector.createFromMat(acc)).to_numpy()
        out[k] = tau[u_index]
    return out


def inverse_dynamics_tool(tmp: Path, frames, names) -> np.ndarray:
    """InverseDynamicsTool on the tutorial kinematics and loads (no filter), selected at the SO frames (F, C)."""
    tool = osim.InverseDynamicsTool()
    tool.setName("subject01")
    tool.setModelFileName(str(JR_MODEL))
    tool.setCoordinatesFileName(str(JR_KINEMATICS))
    tool.setExternalLoadsFileName(str(JR_LOADS))
    tool.setLowpassCutoffFrequency(-1.0)
    tool.setStartTime(T_START)
    tool.setEndTime(T_END)
    tool.setExcludedForces(_array_str(("Muscles",)))
    tool.setResultsDir(str(tmp / "ResultsInverseDynamics"))
    tool.setOutputGenForceFileName("inverse_dynamics.sto")
    tool.printToXML(str(tmp / "setup_id.xml"))
    assert osim.InverseDynamicsTool(str(tmp / "setup_id.xml")).run(), "InverseDynamicsTool failed"
    _, labels, data = read_storage(tmp / "ResultsInverseDynamics" / "inverse_dynamics.sto")
    data = select_times(data[:, 0], data, frames, "inverse_dynamics.sto")
    columns = []
    for name in names:
        label = next(lab for lab in labels if lab in (f"{name}_moment", f"{name}_force"))
        columns.append(data[:, labels.index(label)])
    return np.column_stack(columns)


# ------------------------------------------------------------------------------------------------------------- summary
def summarise_dynamics(out, warnings, kin_vs_states) -> None:
    names = list(out["actuator_names"])
    M = len(out["muscle_force_per_activation"][0])
    forces, activations = out["forces"], out["activations"]
    print(f"  SO: {len(out['time'])} frames in {float(out['so_seconds']):.1f} s, JR {float(out['jr_seconds']):.1f} s, "
          f"ID solver {float(out['id_seconds']):.2f} s; {len(warnings)} warning lines "
          f"({sum('FAILED' in w for w in warnings)} 'OPTIMIZATION FAILED')")
    print(f"  Kinematics analysis q, u vs AnalyzeTool's states splines at the frames: max |dq| {kin_vs_states[0]:.1e}, "
          f"|du| {kin_vs_states[1]:.1e}")
    passive = np.abs(forces[:, :M] - activations[:, :M] * out["muscle_force_per_activation"]).max()
    print(f"  SO muscle force - activation x active force at a=1 (no passive): max {passive:.2e} N")
    # off the pelvis only muscles act (no reserve actuators in this model): their generalized forces are the ID's
    names_c = list(out["coordinate_names"])
    joints = [j for j, n in enumerate(names_c) if not n.startswith("pelvis_")]
    d_so = np.abs(out["muscle_generalized_forces"][:, joints] - out["id_generalized_forces"][:, joints])
    print(f"  sum F x moment arm vs ID solver, non-pelvis coordinates: max |diff| {d_so.max():.2e} N·m "
          f"({names_c[joints[int(d_so.max(0).argmax())]]}); ID peaks up to "
          f"{np.abs(out['id_generalized_forces'][:, joints]).max():.0f} N·m")
    print("  JR columns:", ", ".join(out["jr_columns"][1]))
    d_id = np.abs(out["id_generalized_forces"] - out["id_tool_generalized_forces"])
    print(f"  ID solver (SO's udot) vs InverseDynamicsTool (q''): median max|diff| over coordinates "
          f"{np.median(d_id.max(0)):.2f}, max {d_id.max():.2f} N·m/N ({out['coordinate_names'][d_id.max(0).argmax()]})")
    if "ref42_forces" not in out:
        return
    ref_names = list(out["ref42_actuator_names"])
    assert ref_names == names, "the reference has other actuators"
    ref, new = out["ref42_forces"], forces
    peak = np.abs(ref).max(0)
    pct = np.abs(new - ref).max(0) / np.where(peak > 0, peak, 1.0) * 100
    within = pct[:M] <= 5.0
    order = np.argsort(pct[:M])[::-1]
    print(f"  OpenSim 4.6 vs reference SO muscle forces, max|diff| as % of the reference peak: {int(within.sum())} of "
          f"{M} muscles within 5 %; median {np.median(pct[:M]):.2f} %; worst "
          + ", ".join(f"{names[i]} {pct[i]:.1f} % (peak {peak[i]:.0f} N)" for i in order[:5]))
    print(f"  {int((pct[:M] <= 1.0).sum())} of {M} within 1 %; residuals FX..MZ max|diff| (N, N·m): "
          + ", ".join(f"{names[i]} {np.abs(new[:, i] - ref[:, i]).max():.1e}" for i in range(M, len(names))))
    da = np.abs(activations[:, :M] - out["ref42_activations"][:, :M]).max()
    print(f"  activations max|diff| {da:.4f}; external loads max|diff| "
          f"{np.abs(out['external_forces'] - out['ref42_external_forces']).max():.2e}")
    j_new = list(out["jr_names"]).index("hip_r_on_femur_r_in_femur_r")
    j_ref = list(out["ref42_jr_names"]).index("hip_r_on_femur_r_in_femur_r")
    d = np.linalg.norm(out["jr_force"][:, j_new] - out["ref42_jr_force"][:, j_ref], axis=1)
    peak_jr = np.linalg.norm(out["ref42_jr_force"][:, j_ref], axis=1).max()
    print(f"  hip_r_on_femur_r_in_femur_r force: max |diff| {d.max():.1f} N = {d.max() / peak_jr * 100:.1f} % of the "
          f"reference peak {peak_jr:.0f} N")


def save(path: Path, arrays: dict[str, np.ndarray]) -> None:
    np.savez_compressed(path, **arrays)
    with np.load(path) as check:                        # the file loads without pickles
        assert set(check.files) == set(arrays)
    print(f"{path.name}: {path.stat().st_size / 1e6:.2f} MB, {len(arrays)} arrays")


def main(argv: list[str]) -> None:
    which = set(argv) or {"paths", "dynamics"}
    assert which <= {"paths", "dynamics"}, "arguments: paths and/or dynamics"
    lines = [f"Summary (OpenSim {osim.__version__}):"]
    if "paths" in which:
        paths = make_paths()
        save(OUT_PATHS, paths)
        lines.append(f"  {OUT_PATHS.name}: {OUT_PATHS.stat().st_size / 1e6:.2f} MB; lengths + moment arms "
                     f"{float(paths['opensim_seconds_walk']):.1f} s (walk, {len(paths['q_walk'])} poses), "
                     f"{float(paths['opensim_seconds_random']):.1f} s (random, {len(paths['q_random'])} poses)")
    if "dynamics" in which:
        dynamics = make_dynamics()
        save(OUT_DYNAMICS, dynamics)
        line = (f"  {OUT_DYNAMICS.name}: {OUT_DYNAMICS.stat().st_size / 1e6:.2f} MB; SO {float(dynamics['so_seconds']):.1f} s, "
                f"JR {float(dynamics['jr_seconds']):.1f} s, ID {float(dynamics['id_seconds']):.2f} s")
        if "ref42_forces" in dynamics:
            M = dynamics["muscle_force_per_activation"].shape[1]
            ref = dynamics["ref42_forces"][:, :M]
            pct = np.abs(dynamics["forces"][:, :M] - ref).max(0) / np.abs(ref).max(0) * 100
            line += f"; SO forces vs the old reference: {int((pct <= 5).sum())}/{M} muscles within 5 % of peak " \
                    f"(max {pct.max():.1f} %)"
        lines.append(line)
    print("\n".join(lines))


if __name__ == "__main__":
    main(sys.argv[1:])
