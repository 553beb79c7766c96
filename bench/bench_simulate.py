"""Forward simulation of a gait cycle (btk set A): real-time factor of the 24-DOF model with two elastic feet and
eight circle-plane contacts, at the default settings against a halved time step and the stiffer contact law.

The real-time factor is the simulated span over the wall time of Exudyn's solve (the solver and the Python pre-step
and Newton Jacobian functions it calls), and over its CPU time (the solver's thread: about the wall time on an idle
machine, which a shared one does not give); the set-up before it (inverse dynamics, residual reduction, building the
model) is given apart, as is the wall time's split between Exudyn and the two Python functions, with Exudyn's own
timers.  Each configuration runs ``REPEATS`` times: medians, with the machine's load beside them (2 cores, shared)."""

from __future__ import annotations

import os
import sys
import time

# Exudyn's fast module (built without range checks, with AVX2 vector instructions) solves in about two thirds of
# the standard module's instructions; it is chosen before exudyn's first import, and exudyn falls back to its
# standard module (and says why) where the CPU or the installation lacks it.  ``--standard`` measures the standard one.
if "--standard" not in sys.argv[1:]:
    sys.exudynFast = True

import exudyn
import numpy as np

from mobilebody.datasets import data_dir
from mobilebody.kinematics import plug_in_gait
from mobilebody.model.foot import initial_foot, stance_data
from mobilebody.model.inverse_dynamics import leg_inverse_dynamics
from mobilebody.model.simulate import neutral_foot_rotation, simulate_walk, simulation_window
from mobilebody.validation.pig_study import CASES, load_case

REPEATS = 5
SETUP_PARTS = ("inverse_dynamics", "residual_reduction", "model", "results")
CONFIGURATIONS = (("default (2 ms, heel-pad contact)", {}), ("1 ms step (halved)", {"step": 1e-3}),
                  ("identified contact stiffness", {"contact_stiffness": "identified"}))
FIGURES = (("vertical GRF RMS L (BW)", lambda m: m["L"]["vertical_grf_rms_bw"]),
           ("vertical GRF RMS R (BW)", lambda m: m["R"]["vertical_grf_rms_bw"]),
           ("residual force RMS (BW)", lambda m: m["residual_force_rms_bw"]),
           ("pelvis tracking RMS (mm)", lambda m: 1000 * m["pelvis_tracking_rms_m"]),
           ("joint tracking RMS (deg)", lambda m: m["joint_tracking_rms_deg"]))


def _load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def _runs(simulate, options: dict) -> dict:
    """``REPEATS`` runs of one configuration: medians of the solve's and the set-up's wall time, the pre-step's
    share of the solve, and the last run's metrics with Exudyn's timers."""
    solve, cpu, setup, python, jacobian, parts = [], [], [], [], [], []
    for _ in range(REPEATS):
        started = time.perf_counter()
        metrics = simulate(solver_options={"show.computationTime": True}, **options).metrics
        total = time.perf_counter() - started
        solve.append(metrics["solver_wall_s"])
        cpu.append(metrics["solver_cpu_s"])
        setup.append(total - metrics["solver_wall_s"])
        python.append(metrics["prestep_python_s"] / metrics["solver_wall_s"])
        jacobian.append(metrics["jacobian_python_s"] / metrics["solver_wall_s"])
        parts.append([metrics["setup_wall_s"][name] for name in SETUP_PARTS])
    return {"solve": np.median(solve), "solve_range": (min(solve), max(solve)), "cpu": np.median(cpu),
            "setup": np.median(setup),
            "python": np.median(python), "jacobian": np.median(jacobian),
            "setup_parts": dict(zip(SETUP_PARTS, np.median(parts, axis=0))), "metrics": metrics}


def _report(label: str, run: dict, duration: float) -> None:
    m = run["metrics"]
    low, high = (duration / w for w in reversed(run["solve_range"]))
    print(f"{label}: real-time factor {duration / run['solve']:.2f} (median of {REPEATS}, {low:.2f}-{high:.2f}); "
          f"solve {1000 * run['solve']:.0f} ms, set-up before it {run['setup']:.2f} s "
          f"(end to end {duration / (run['solve'] + run['setup']):.2f}x real time)")
    print(f"    by the solve's CPU time (about its wall time on an idle machine): real-time factor "
          f"{duration / run['cpu']:.2f}, {1000 * run['cpu']:.0f} ms")
    print("    set-up and results (s): " + ", ".join(f"{name.replace('_', ' ')} {value:.2f}"
                                                    for name, value in run["setup_parts"].items()))
    timers = m.get("exudyn_timers_s", {})
    # Exudyn's fast module is built without its timers but the total: the others stay zero
    parts = (", ".join(f"{name} {1000 * timers[name]:.0f}" for name in ("ODE2RHS", "massMatrix", "postNewton",
                                                                        "python"))
             if timers.get("ODE2RHS") else "not kept by this Exudyn module")
    print(f"    wall time of the solve: Exudyn {100 * (1 - run['python'] - run['jacobian']):.0f} %, Python pre-step "
          f"function {100 * run['python']:.0f} %, Python Newton Jacobian function {100 * run['jacobian']:.0f} % (most "
          f"of it Exudyn calls); Exudyn's timers (ms, last run): {parts}")
    print(f"    Newton iterations {m.get('newton_steps')}, Jacobians {m.get('jacobians')}, steps {m['steps']}; "
          + "; ".join(f"{name} {get(m):.4f}" for name, get in FIGURES))


def main():
    motion, static, p = load_case(data_dir(), CASES[1], force_plates=True)
    pig, static_pig = plug_in_gait(motion, p), plug_in_gait(static, p, static=True)
    kinetics = leg_inverse_dynamics(motion, pig, p.body_mass)
    feet = {s: initial_foot(stance_data(motion, pig, kinetics, static, static_pig, s), p.body_mass) for s in "LR"}
    rotation = {s: neutral_foot_rotation(static, static_pig, s) for s in "LR"}
    plates = motion.force_plates_at_marker_rate()
    start, stop, _ = simulation_window(motion, plates)
    duration = motion.time[stop] - motion.time[start]

    def simulate(**options):
        return simulate_walk(motion, pig, p.body_mass, feet, start=start, stop=stop, plates=plates,
                             foot_rotation=rotation, **options)

    module = "fast" if exudyn.__name__ + ".exudynCPPfast" in sys.modules else "standard"
    print(f"btk set A, {duration:.2f} s simulated; Exudyn's {module} module; {_load()}")
    runs = {}
    for label, options in CONFIGURATIONS:
        runs[label] = _runs(simulate, options)
        _report(label, runs[label], duration)
    default, halved = (runs[label]["metrics"] for label, _ in CONFIGURATIONS[:2])
    print("halved-step difference (1 ms - default): "
          + "; ".join(f"{name} {get(halved) - get(default):+.4f}" for name, get in FIGURES))
    print(_load())


if __name__ == "__main__":
    main()
