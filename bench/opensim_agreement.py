"""OpenSim's IK and ID on MobileBody's export against our own kinematics and kinetics, and against the truth.

    .venv/bin/python bench/opensim_agreement.py [SEED ...]      (needs the opensim package; default seeds 21 22 23)

For btkdata sets A and B and each synthetic subject, with both kinematic models: the IK marker error (mean per-frame
RMS / largest, mm), the sagittal angle RMS of OpenSim's IK from ours (deg), the stance RMS of OpenSim's ID from our
moments (N·m/kg) and, on synthetic subjects, OpenSim's / ours / a zero output's stance RMS from the true moments.
The export was developed on set A and synthetic seed 7; the test asserts on seed 11.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

from mobilebody.pipeline import KinematicsOptions, load_session
from mobilebody.pipeline.opensim_export import export_session
from mobilebody.pipeline.opensim_tools import compare_opensim, run_opensim
from mobilebody.synthetic.lab import generate, write_session
from mobilebody.validation.opensim_study import truth_errors

SAGITTAL = [f"{j}_{s}" for s in "lr" for j in ("hip_flexion", "knee_angle", "ankle_angle")]
SET_A = (Path("data/btkdata/PiG_Motion-FlatFoot-Full.c3d"), Path("data/btkdata/PiG_Calibration-FlatFoot-Full.c3d"))
SET_B = (Path("data/btkdata/PiG_Motion3_FF.c3d"), Path("data/btkdata/PiG_Calibration3_FF.c3d"))


def against_truth(project, results, walk, truth_path) -> str:
    errors = truth_errors(project, results, walk, np.load(truth_path))
    return " | truth (OpenSim/ours/zero) " + " ".join(
        f"{errors[n]['opensim']:.3f}/{errors[n]['ours']:.3f}/{errors[n]['zero']:.2f}" for n in SAGITTAL)


def row(paths, model: str, folder: Path, truth=None) -> str:
    project, walk = export_session(load_session(*paths), folder, KinematicsOptions(model=model))
    results = run_opensim(folder)
    c = compare_opensim(project, results, walk)
    line = (f"markers {1000 * c.marker_rms:4.1f}/{1000 * c.marker_max:4.1f} mm | angles "
            + " ".join(f"{np.degrees(c.angle_rms[n]):.1f}" for n in SAGITTAL)
            + " | moments from ours " + " ".join(f"{c.moment_rms[n]:.3f}" for n in SAGITTAL))
    return line + (against_truth(project, results, walk, truth) if truth is not None else "")


def main(seeds: list[int]) -> None:
    print("columns, each side l then r: hip flexion, knee angle, ankle angle")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for label, paths in (("set A", SET_A), ("set B", SET_B)):
            for model in ("pig", "mobilebody"):
                print(f"{label:10s} {model:10s} {row(paths, model, tmp / f'{label}-{model}')}")
        for seed in seeds:
            paths = write_session(generate(seed, strides=3), tmp / f"s{seed}")
            for model in ("pig", "mobilebody"):
                print(f"seed {seed:<5d} {model:10s} "
                      f"{row((paths['walk'], paths['static']), model, tmp / f'{seed}-{model}', paths['truth'])}")


if __name__ == "__main__":
    main([int(s) for s in sys.argv[1:]] or [21, 22, 23])
