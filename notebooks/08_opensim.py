# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Handing a session to OpenSim, and reading OpenSim's results back
#
# `mobilebody export opensim` writes a project OpenSim 4 runs as it is: the markers and our joint centres as TRC
# in OpenSim's frame, each foot's ground reaction as a `.mot` with its ExternalLoads `.xml`, OpenSim's Gait2392
# fitted to the static with our joint centres, and the ScaleTool, IK and ID setups. Here we export btk set A,
# run OpenSim's three tools (the optional `opensim` package), and lay OpenSim's sagittal angles and moments over
# ours.

# %%
import importlib.util
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from mobilebody import datasets
from mobilebody.pipeline import KinematicsOptions, load_session
from mobilebody.pipeline.opensim_export import export_session
from mobilebody.pipeline.opensim_tools import SAGITTAL, compare_opensim, run_opensim, sagittal_moments

data = datasets.data_dir()
session = load_session(data / datasets.BUNDLED["btk-a-motion"], data / datasets.BUNDLED["btk-a-static"])
folder = Path(tempfile.mkdtemp()) / "set_a"
project, walk = export_session(session, folder, KinematicsOptions(model="mobilebody"))
print(sorted(p.name for p in folder.iterdir()))
print("scale factors:", {k: round(v, 3) for k, v in project.fit.scales.items()})
print("ankle turns (deg):", {k: round(float(np.degrees(v)), 1) for k, v in project.fit.ankle_turn.items()})

# %% [markdown]
# OpenSim's tools run in a child process with the project as its working folder. Without the `opensim` package
# the rest of this notebook is skipped.

# %%
have_opensim = importlib.util.find_spec("opensim") is not None
if have_opensim:
    results = run_opensim(folder)
    comparison = compare_opensim(project, results, walk)
    print(f"IK marker error {1000 * comparison.marker_rms:.1f} mm RMS, {1000 * comparison.marker_max:.1f} mm max")
    for name, moment in comparison.moment_rms.items():
        print(f"{name:15s} angle {np.degrees(comparison.angle_rms[name]):4.1f} deg RMS from ours, stance moment "
              f"{moment:.3f} N m/kg RMS from ours (our moment's size {comparison.moment_size[name]:.3f})")
else:
    print("opensim is not installed: pip install 'mobilebody[opensim]'")

# %%
if have_opensim:
    time = np.arange(walk.kinematics.trial.n_frames) / walk.kinematics.trial.rate
    ours = sagittal_moments(walk)
    fig, axes = plt.subplots(3, 2, figsize=(10, 9), sharex=True)
    for row, (stem, (joint, _)) in enumerate(SAGITTAL.items()):
        for side, colour in (("l", "tab:red"), ("r", "tab:blue")):
            name = f"{stem}_{side}"
            sign = -1.0 if joint == "Knee" else 1.0
            angle = sign * np.degrees(walk.kinematics.result.angles[f"{side.upper()}{joint}Angles"][:, 0])
            axes[row, 0].plot(time, angle, color=colour, lw=0.8, label=f"{side.upper()} MobileBody")
            axes[row, 0].plot(results.ik.time, results.ik[name], color=colour, lw=2, alpha=0.35,
                              label=f"{side.upper()} OpenSim IK")
            axes[row, 1].plot(time, ours[name], color=colour, lw=0.8)
            axes[row, 1].plot(results.inverse_dynamics.time,
                              results.inverse_dynamics[name + "_moment"] / project.body_mass, color=colour, lw=2,
                              alpha=0.35)
        axes[row, 0].set_ylabel(f"{stem} (deg)")
        axes[row, 1].set_ylabel(f"{stem} moment (N m/kg)")
    axes[0, 0].legend(fontsize=7)
    axes[2, 0].set_xlabel("time (s)")
    axes[2, 1].set_xlabel("time (s)")
    fig.tight_layout()
