"""Forward simulation of a gait cycle (btk set A): real-time factor of the 24-DOF model with two elastic feet and
four circle-plane contacts, at the default settings against a halved time step and the stiffer contact law."""

from __future__ import annotations

from _timing import seconds

from mobilebody.datasets import data_dir
from mobilebody.kinematics import plug_in_gait
from mobilebody.model.foot import initial_foot, stance_data
from mobilebody.model.inverse_dynamics import leg_inverse_dynamics
from mobilebody.model.simulate import neutral_foot_rotation, simulate_walk, simulation_window
from mobilebody.validation.pig_study import CASES, load_case


def main():
    motion, static, p = load_case(data_dir(), CASES[1], force_plates=True)
    pig, static_pig = plug_in_gait(motion, p), plug_in_gait(static, p, static=True)
    kinetics = leg_inverse_dynamics(motion, pig, p.body_mass)
    feet = {s: initial_foot(stance_data(motion, pig, kinetics, static, static_pig, s), p.body_mass) for s in "LR"}
    rotation = {s: neutral_foot_rotation(static, static_pig, s) for s in "LR"}
    plates = motion.force_plates_at_marker_rate()
    start, stop, _ = simulation_window(motion, plates)
    duration = motion.time[stop] - motion.time[start]
    runs = {}
    for label, options in (("default (2 ms, heel-pad contact)", {}), ("1 ms step", {"step": 1e-3}),
                           ("identified contact stiffness", {"contact_stiffness": "identified"})):
        out = {}

        def run(options=options, out=out):
            out["r"] = simulate_walk(motion, pig, p.body_mass, feet, start=start, stop=stop, plates=plates,
                                     foot_rotation=rotation, **options)

        wall = seconds(run)
        runs[label] = (duration / wall, out["r"].metrics)
    base = runs["default (2 ms, heel-pad contact)"][0]
    for label, (rtf, m) in runs.items():
        print(f"{label:34s} real-time factor {rtf:5.2f} ({rtf / base:4.2f}x default); vertical GRF RMS "
              f"L {m['L']['vertical_grf_rms_bw']:.2f} R {m['R']['vertical_grf_rms_bw']:.2f} BW; Newton steps "
              f"{m.get('newton_steps')}, Jacobians {m.get('jacobians')}")


if __name__ == "__main__":
    main()
