"""Muscles on Gait2392 against OpenSim 4.6's own numbers (fixtures of data/opensim-models/reference/
make_muscle_reference.py): path lengths and moment arms, inverse dynamics, static optimisation and joint reactions;
and internal consistency checks (virtual work of the muscle point forces, the QP against SciPy's SLSQP)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize

from mobilebody.cli import main
from mobilebody.errors import InputFileError
from mobilebody.io.opensim import read_external_loads, read_mot
from mobilebody.io.osim import read_force_set, read_osim
from mobilebody.model.muscles.analysis import muscle_analysis
from mobilebody.model.muscles.dynamics import (
    CoordinateKinematics,
    body_inertia,
    body_motion,
    coordinate_kinematics,
    external_loads,
    inverse_dynamics,
    point_jacobian,
)
from mobilebody.model.muscles.optimisation import solve_activations
from mobilebody.model.muscles.paths import muscle_geometry, muscle_paths
from mobilebody.model.muscles.reactions import muscle_point_forces
from mobilebody.model.muscles.thelen import rigid_tendon_active_force, thelen_parameters

DATA = Path(__file__).parents[1] / "data" / "opensim-models"
SUBJECT = DATA / "Gait2392_Simbody" / "subject01_simbody.osim"
TUTORIAL = DATA / "Estimating_Joint_Reaction_Loads"
REFERENCE = DATA / "reference"


@lru_cache(maxsize=None)
def fixture(name: str):
    return dict(np.load(REFERENCE / f"{name}.npz"))


@lru_cache(maxsize=None)
def subject():
    model = read_osim(SUBJECT)
    return model, muscle_paths(model)


@lru_cache(maxsize=None)
def tutorial():
    model = read_osim(TUTORIAL / "subject01_simbody_adjusted_StaticOp.osim").with_actuators(
        read_force_set(TUTORIAL / "gait2392_SO_weak_Residual_Actuators.xml"))
    ref = fixture("gait2392_dynamics")
    table = read_mot(TUTORIAL / "subject01_walk1_Kinematics.sto")
    kinematics = coordinate_kinematics(model, table, ref["time"])
    forces, _ = read_external_loads(TUTORIAL / "foot_floor_loads.xml")
    paths = muscle_paths(model)
    loads = external_loads(read_mot(TUTORIAL / "subject01_walk1_grf.mot"), forces, paths.skeleton, ref["time"])
    return model, paths, kinematics, loads


@pytest.mark.parametrize("poses", ["walk", "random"])
def test_lengths_and_moment_arms_equal_opensim(poses):
    ref = fixture("gait2392_paths")
    model, paths = subject()
    assert tuple(ref["muscle_names"]) == model.muscle_names
    assert tuple(ref["coordinate_names"]) == model.coordinate_names
    q = ref[f"q_{poses}"]
    lengths = paths.lengths(q)
    arms = paths.moment_arms(q)
    # 0.1 mm is the bound; the chord chains reproduce OpenSim's to round-off and the central differences
    assert np.abs(lengths - ref[f"lengths_{poses}"]).max() < 1e-9
    assert np.abs(arms - ref[f"moment_arms_{poses}"]).max() < 1e-7
    # every pair OpenSim gives an arm to is one we say the muscle spans
    assert not np.any((np.abs(ref[f"moment_arms_{poses}"]) > 1e-9).any(axis=0) & ~paths.spans)


def test_inverse_dynamics_equals_opensim():
    ref = fixture("gait2392_dynamics")
    model, paths, kinematics, loads = tutorial()
    _, centres, _ = body_inertia(model, paths.skeleton.bodies)
    motion = body_motion(paths.skeleton, centres, ref["q"], ref["u"], ref["udot"])
    tau = inverse_dynamics(model, motion, loads)
    theirs = ref["id_generalized_forces"]
    assert np.abs(tau - theirs).max() < 1e-3 * np.abs(theirs).max()
    # the quintic spline of the coordinates is OpenSim's to within its end conditions' reach
    inner = slice(5, -5)
    assert np.abs(kinematics.q - ref["q"]).max() < 1e-9
    assert np.abs(kinematics.u - ref["u"])[inner].max() < 1e-3 * np.abs(ref["u"]).max()
    # AnalyzeTool's states: the accelerations are the slope of a spline through the speeds at the frames
    assert np.abs(kinematics.udot - ref["udot"])[inner].max() < 1e-9 * np.abs(ref["udot"]).max()


@lru_cache(maxsize=None)
def tutorial_analysis():
    model, paths, kinematics, loads = tutorial()
    return muscle_analysis(model, kinematics, loads, paths=paths)


def test_static_optimisation_matches_opensim():
    ref = fixture("gait2392_dynamics")
    result = tutorial_analysis()
    so = result.optimisation
    assert so.converged.all()
    names = list(ref["actuator_names"])
    theirs = ref["forces"][:, [names.index(n) for n in so.actuators]]
    muscles = len(result.geometry.muscles)
    peak = np.abs(theirs[:, :muscles]).max(axis=0)
    rms = np.sqrt(np.mean((so.forces[:, :muscles] - theirs[:, :muscles]) ** 2, axis=0))
    within = rms <= 0.05 * peak
    assert within.mean() >= 0.9, [n for n, ok in zip(so.actuators, within) if not ok]
    # the force per unit activation is OpenSim's (Thelen, rigid tendon): to round-off at OpenSim's own q and u, and
    # to the speeds' spline difference at ours
    model, paths, _, _ = tutorial()
    geometry = muscle_geometry(paths, ref["q"], ref["u"])
    at_theirs = rigid_tendon_active_force(thelen_parameters(model.muscles), geometry.lengths, geometry.speeds)
    assert np.allclose(at_theirs, ref["muscle_force_per_activation"], rtol=1e-6, atol=1e-6)
    assert np.allclose(result.force_per_activation, ref["muscle_force_per_activation"], rtol=1e-4)
    # the trivial baseline: every muscle at the same activation producing nothing scores far worse
    baseline = np.sqrt(np.mean(theirs[:, :muscles] ** 2, axis=0))
    assert np.median(rms / peak) < 0.1 * np.median(baseline / peak)


@pytest.mark.parametrize("joint", ["knee_r", "hip_r", "knee_l", "hip_l", "ankle_r"])
def test_joint_reactions_match_opensim(joint):
    ref = fixture("gait2392_dynamics")
    result = tutorial_analysis()
    jr = result.reactions
    j = jr.joints.index(joint)
    k = [n.split("_on_")[0] for n in ref["jr_names"]].index(joint)
    theirs = ref["jr_force"][:, k]
    peak = np.linalg.norm(theirs, axis=1).max()
    assert np.linalg.norm(jr.force[:, j] - theirs, axis=1).max() < 0.05 * peak
    # the moments about the joint's point too, where the joint transmits one (the hip's ball transmits none)
    moment = ref["jr_moment"][:, k]
    assert np.linalg.norm(jr.moment[:, j] - moment, axis=1).max() < 0.02 * max(np.linalg.norm(moment, axis=1).max(), 1)
    assert np.allclose(jr.point[:, j], ref["jr_point"][:, k], atol=1e-9)


def test_muscle_point_forces_do_the_moment_arms_virtual_work():
    """Σ F_p · ∂p/∂q of the chord forces equals Σ r T (eq. 23): two routes to a muscle's generalised force.  A moving
    point also slides in its body as its coordinate turns (the quadriceps' insertion with the knee angle): that part
    of −∂L/∂q is a generalised force on the coordinate (as OpenSim applies it), not a body load, so those
    coordinates are left out here."""
    model, paths = subject()
    rng = np.random.default_rng(11)
    q = fixture("gait2392_paths")["q_random"][:4]
    tension = rng.uniform(0, 500, (q.shape[0], len(model.muscles)))
    positions, _, _ = paths.chords(q)
    _, centres, _ = body_inertia(model, paths.skeleton.bodies)
    motion = body_motion(paths.skeleton, centres, q, np.zeros_like(q), np.zeros_like(q))
    force, moment = muscle_point_forces(paths, q, tension)
    # the resultant per body about the ground origin does virtual work through the body's twist
    J_origin = motion.origin_jacobian
    work = (np.einsum("tbi,tbic->tc", force, J_origin)
            + np.einsum("tbi,tbic->tc", moment - np.cross(motion.poses.origin, force), motion.angular_jacobian))
    expected = np.einsum("tmc,tm->tc", paths.moment_arms(q), tension)
    sliding = sorted({c for _, functions in paths.moving for c, _ in functions if c >= 0})
    assert sliding == [model.coordinate_names.index(c) for c in ("knee_angle_r", "knee_angle_l")]
    kept = np.setdiff1d(np.arange(len(model.coordinates)), sliding)
    assert np.abs(work - expected)[:, kept].max() < 1e-6 * np.abs(expected).max()
    # internal forces: the whole skeleton feels no net muscle force
    assert np.abs(force.sum(axis=1)).max() < 1e-9 * tension.sum(axis=1).max()
    assert point_jacobian(motion, paths.body[:3], positions[:, :3]).shape == (4, 3, 3, len(model.coordinates))


def test_batched_qp_equals_slsqp():
    rng = np.random.default_rng(5)
    T, C, N = 6, 8, 30
    A = rng.normal(size=(T, C, N)) * rng.uniform(0.1, 50, (1, 1, N))
    lower, upper = np.full(N, 0.01), np.ones(N)
    truth = rng.uniform(0.01, 0.7, (T, N))
    b = np.einsum("tcn,tn->tc", A, truth)
    a, residual, converged, _ = solve_activations(A, b, lower, upper)
    assert converged.all() and np.abs(residual).max() < 1e-6
    for t in range(T):
        r = minimize(lambda z: 0.5 * z @ z, truth[t], jac=lambda z: z, bounds=list(zip(lower, upper)),
                     constraints=[{"type": "eq", "fun": lambda z: A[t] @ z - b[t], "jac": lambda z: A[t]}],
                     method="SLSQP", options={"ftol": 1e-14, "maxiter": 500})
        assert r.success
        assert np.abs(r.x - a[t]).max() < 1e-6
    # some bounds are active, or the test would not exercise the active set
    assert np.any(np.isclose(a, lower)) or np.any(np.isclose(a, upper))


def test_infeasible_frames_are_reported():
    A = np.zeros((3, 2, 2))
    A[:, 0, 0] = A[:, 1, 1] = 1.0
    b = np.array([[0.5, 0.5], [0.5, 3.0], [0.2, 0.2]])
    _, residual, converged, _ = solve_activations(A, b, np.zeros(2), np.ones(2))
    assert converged.tolist() == [True, False, True]
    assert residual[1, 1] == pytest.approx(2.0, abs=1e-6)


def test_static_optimisation_without_residuals_names_the_frame_and_coordinate():
    model, paths, kinematics, loads = tutorial()
    bare = read_osim(TUTORIAL / "subject01_simbody_adjusted_StaticOp.osim")
    short = CoordinateKinematics(kinematics.coordinates, kinematics.time[:3], kinematics.q[:3], kinematics.u[:3],
                                 kinematics.udot[:3])
    cut = type(loads)(loads.names, loads.body, loads.force[:3], loads.point[:3], loads.torque[:3])
    with pytest.raises(ValueError, match=r"3 of 3 frames \(first at 0\.500 s\); '\w+' lacks") as error:
        muscle_analysis(bare, short, cut, paths=paths)
    assert str(error.value).split("'")[1] in bare.coordinate_names


def test_cli_on_opensim_inputs(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["muscles", str(TUTORIAL / "subject01_simbody_adjusted_StaticOp.osim"),
                 str(TUTORIAL / "subject01_walk1_Kinematics.sto"), "--grf", str(TUTORIAL / "subject01_walk1_grf.mot"),
                 "--external-loads", str(TUTORIAL / "foot_floor_loads.xml"),
                 "--force-set", str(TUTORIAL / "gait2392_SO_weak_Residual_Actuators.xml"),
                 "--start", "1.0", "--end", "1.2", "--step", "50", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    lengths = read_mot_like_csv(out / "muscle_lengths.csv")
    assert lengths[0][0] == "time" and len(lengths[0]) == 93 and len(lengths) == 1 + 5
    arms = read_mot_like_csv(out / "moment_arms.csv")[0]
    assert "vas_int_r/knee_angle_r" in arms and "vas_int_r/hip_flexion_r" not in arms
    reactions = read_mot_like_csv(out / "joint_reactions.csv")[0]
    assert "knee_r_on_tibia_r_in_tibia_r_fy" in reactions
    for name in ("muscle_forces.csv", "activations.csv", "inverse_dynamics.csv", "joint_contact.png"):
        assert (out / name).stat().st_size > 0
    # the same frames' lengths as the library gives
    model = read_osim(TUTORIAL / "subject01_simbody_adjusted_StaticOp.osim")
    table = read_mot(TUTORIAL / "subject01_walk1_Kinematics.sto")
    times = np.array([float(row[0]) for row in lengths[1:]])
    q = coordinate_kinematics(model, table, times).q
    ours = muscle_paths(model).lengths(q)
    assert np.allclose(np.array([[float(v) for v in row[1:]] for row in lengths[1:]]), ours, atol=1e-8)


def read_mot_like_csv(path: Path) -> list[list[str]]:
    return [line.split(",") for line in path.read_text().splitlines()]


def test_cli_errors_name_the_file(tmp_path, capsys):
    missing = tmp_path / "nothing.osim"
    assert main(["muscles", str(missing), str(TUTORIAL / "subject01_walk1_Kinematics.sto"),
                 "--out", str(tmp_path / "o")]) == 1
    assert "nothing.osim" in capsys.readouterr().err
    wrapped = tmp_path / "wrapped.osim"
    text = SUBJECT.read_text()
    wrapped.write_text(text.replace("<PathWrapSet>", "<PathWrapSet><objects><PathWrap name=\"w\"/></objects>", 1))
    assert main(["muscles", str(wrapped), str(DATA / "Gait2392_Simbody" / "subject01_walk1_ik.mot"),
                 "--out", str(tmp_path / "o")]) == 1
    assert "wrapped.osim" in capsys.readouterr().err
    assert main(["muscles", str(SUBJECT), str(DATA / "Gait2392_Simbody" / "subject01_walk1_ik.mot"),
                 "--grf", str(TUTORIAL / "subject01_walk1_grf.mot"), "--out", str(tmp_path / "o")]) == 1
    assert "--external-loads" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_coordinates_with_a_gap_are_refused(tmp_path):
    model, _ = subject()
    table = read_mot(DATA / "Gait2392_Simbody" / "subject01_walk1_ik.mot")
    data = table.data.copy()
    data[7, table.columns.index("knee_angle_r")] = np.nan
    with pytest.raises(InputFileError, match="knee_angle_r"):
        coordinate_kinematics(model, type(table)(table.columns, data, table.header, table.name, table.source))


BTK = Path(__file__).parents[1] / "data" / "btkdata"


@lru_cache(maxsize=None)
def set_a_job():
    # deferred: the C3D route runs the whole kinematics pipeline
    from mobilebody.pipeline.muscles import c3d_job

    return c3d_job(BTK / "PiG_Motion-FlatFoot-Full.c3d", BTK / "PiG_Calibration-FlatFoot-Full.c3d")


def test_c3d_session_runs_on_a_scaled_gait2392(tmp_path, capsys):
    """Set A through ``mobilebody muscles MOTION.c3d --static``: the model carries the subject's mass, the span is
    where both feet's loads are known, the knees' contact force peaks lie in the measured 1.5–4.5 BW of walking
    (instrumented implants and SO studies) and the EMG comparison runs on the trial's ten channels."""
    job = set_a_job()
    assert sum(b.mass for b in job.model.bodies) == pytest.approx(47.5)
    assert {c.name for c in job.model.coordinates if c.locked} >= {"mtp_angle_r", "lumbar_extension"}
    # the span: from the left foot off (capture 2.65 s = trial 1.18 s) to before the right foot lands off-plate
    assert job.kinematics.time[0] == pytest.approx(1.18, abs=0.03) and job.kinematics.time[-1] < 2.11
    assert job.emg is not None and len(job.emg.channels) == 10
    out = tmp_path / "c3d"
    code = main(["muscles", str(BTK / "PiG_Motion-FlatFoot-Full.c3d"), "--static",
                 str(BTK / "PiG_Calibration-FlatFoot-Full.c3d"), "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0
    peaks = {line.split(":")[0].strip(): float(line.split("peak")[1].split("BW")[0])
             for line in printed.splitlines() if "contact force peak" in line}
    assert 1.5 < peaks["knee_r"] < 4.5 and 1.5 < peaks["knee_l"] < 4.5
    for name in ("joint_reactions.csv", "emg_comparison.json", "emg.png", "joint_contact.png"):
        assert (out / name).stat().st_size > 0
    # the muscles, not the weak reserves, carry the joints
    forces = read_mot_like_csv(out / "muscle_forces.csv")
    header = forces[0]
    values = np.array([[float(v) for v in row] for row in forces[1:]])
    reserves = [i for i, n in enumerate(header) if n.startswith("reserve_") and "pelvis" not in n]
    assert np.abs(values[:, reserves]).max() < 5.0


def test_c3d_session_without_static_is_refused(tmp_path, capsys):
    assert main(["muscles", str(BTK / "PiG_Motion-FlatFoot-Full.c3d"), "--out", str(tmp_path / "o")]) == 1
    assert "--static" in capsys.readouterr().err


def test_force_sets_round_trip_and_thelen_muscles_rest_at_their_minimum_activation(tmp_path):
    """A written reserve set reads back as it was; the shipped Gait2392 gives no min_control, and OpenSim keeps a
    Thelen2003Muscle at its minimum_activation (0.01) there; an explicit min_control (the tutorial's) is kept."""
    from mobilebody.io.osim import write_force_set
    from mobilebody.model.muscles.optimisation import actuator_set, reserve_actuators

    generic = read_osim(Path(__file__).resolve().parents[1] / "mobilebody/io/opensim_models"
                        / "gait2392_thelen2003muscle.osim")
    reserves = reserve_actuators(generic)
    write_force_set(tmp_path / "reserves.xml", reserves)
    assert read_force_set(tmp_path / "reserves.xml") == reserves
    lower = actuator_set(generic).lower[:len(generic.muscles)]
    assert np.all(lower == 0.01)
    model, _, _, _ = tutorial()
    explicit = [m.properties["min_control"] for m in model.muscles]
    np.testing.assert_array_equal(actuator_set(model).lower[:len(model.muscles)], explicit)
