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
# # Muscles: chord-chain paths, static optimisation and the knee's contact force
#
# The paper's chord chains (§2.6, eqs. 16–23) carry Gait2392's 92 muscles: fixed, conditional and moving path
# points read from OpenSim's `.osim`, lengths and moment arms −∂L/∂q for every frame at once. Thelen's (2003)
# rigid-tendon force per activation turns them into an actuator matrix; static optimisation (min Σa²) finds the
# activations that produce the inverse-dynamics moments, and the muscle tensions give the joint reactions.
# We check each step against OpenSim 4.6's own numbers (the bundled fixtures), then run a Vicon C3D session.

# %%
import matplotlib.pyplot as plt
import numpy as np

from mobilebody import datasets
from mobilebody.io.opensim import read_external_loads, read_mot
from mobilebody.io.osim import read_force_set, read_osim
from mobilebody.model.muscles.analysis import muscle_analysis
from mobilebody.model.muscles.dynamics import coordinate_kinematics, external_loads
from mobilebody.model.muscles.paths import muscle_paths
from mobilebody.pipeline.muscles import c3d_job, contact_force_bw, run_muscles

data = datasets.data_dir()
model = read_osim(datasets.path("gait2392-subject01"))
paths = muscle_paths(model)
reference = np.load(datasets.path("gait2392-paths-reference"))
lengths, arms = paths.lengths_and_moment_arms(reference["q_walk"])
print(f"{len(model.muscles)} muscles, {int(paths.spans.sum())} spanned muscle-coordinate pairs")
print(f"largest length difference from OpenSim {np.abs(lengths - reference['lengths_walk']).max():.1e} m, "
      f"moment arm {np.abs(arms - reference['moment_arms_walk']).max():.1e} m")

# %% [markdown]
# The vasti's knee moment arm follows the knee angle through the moving insertion point; the hamstrings' through
# a conditional via point.

# %%
knee = model.coordinate_names.index("knee_angle_r")
fig, ax = plt.subplots(figsize=(7, 3))
for name in ("vas_int_r", "bifemlh_r", "med_gas_r"):
    m = model.muscle_names.index(name)
    ax.plot(np.degrees(reference["q_walk"][:, knee]), arms[:, m, knee], ".", ms=3, label=f"{name} (ours)")
    ax.plot(np.degrees(reference["q_walk"][:, knee]), reference["moment_arms_walk"][:, m, knee], "k+", ms=3)
ax.set_xlabel("knee angle (deg)")
ax.set_ylabel("moment arm (m)")
ax.legend(fontsize=7)

# %% [markdown]
# ## Static optimisation and joint reactions on OpenSim's tutorial
# "Estimating Joint Reaction Loads": the adjusted subject01 model with weak pelvis residuals, its walk and ground
# reactions. OpenSim 4.6's forces and JointReaction loads are in the fixture.

# %%
tutorial = read_osim(datasets.path("jr-model")).with_actuators(read_force_set(datasets.path("jr-force-set")))
dynamics = np.load(datasets.path("gait2392-dynamics-reference"))
times = dynamics["time"]
kinematics = coordinate_kinematics(tutorial, read_mot(datasets.path("jr-kinematics")), times)
forces, _ = read_external_loads(datasets.path("jr-loads"))
tutorial_paths = muscle_paths(tutorial)
loads = external_loads(read_mot(datasets.path("jr-grf")), forces, tutorial_paths.skeleton, times)
analysis = muscle_analysis(tutorial, kinematics, loads, paths=tutorial_paths)
so = analysis.optimisation
names = list(dynamics["actuator_names"])
theirs = dynamics["forces"][:, [names.index(n) for n in so.actuators]]
peak = np.abs(theirs[:, :92]).max(axis=0)
rms = np.sqrt(np.mean((so.forces[:, :92] - theirs[:, :92]) ** 2, axis=0)) / peak
print(f"per-muscle force RMS difference: median {100 * np.median(rms):.2f} %, worst {100 * rms.max():.2f} % of "
      f"OpenSim's peak; {np.sum(rms <= 0.05)}/92 within 5 %")

# %%
fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
for name in ("glut_med1_r", "vas_int_r", "soleus_r", "med_gas_r"):
    i = so.actuators.index(name)
    axes[0].plot(so.time, so.forces[:, i], label=name)
    axes[0].plot(so.time, theirs[:, i], "k.", ms=2)
axes[0].set_ylabel("force (N)")
axes[0].legend(fontsize=7)
weight = sum(b.mass for b in tutorial.bodies) * 9.80665
k = [str(n) for n in dynamics["jr_names"]].index("knee_r_on_tibia_r_in_tibia_r")
j = analysis.reactions.joints.index("knee_r")
axes[1].plot(so.time, np.linalg.norm(analysis.reactions.force[:, j], axis=1) / weight, label="ours")
axes[1].plot(so.time, np.linalg.norm(dynamics["jr_force"][:, k], axis=1) / weight, "k.", ms=2, label="OpenSim 4.6")
axes[1].set_ylabel("knee contact (BW)")
axes[1].set_xlabel("time (s)")
axes[1].legend(fontsize=7)

# %% [markdown]
# ## A C3D session: btk set A
# `mobilebody muscles MOTION.c3d --static STATIC.c3d` fits Gait2392 to the static (our joint centres), scales it
# as OpenSim's ScaleTool does, drives it with our joint angles (6 Hz low-pass) and analyses the span where both
# feet's loads are known. The knee contact force peaks beside the 2–3 BW that instrumented implants measure; the
# EMG channels beside the activations.

# %%
c3d = run_muscles(c3d_job(datasets.path("btk-a-motion"), datasets.path("btk-a-static")))
contact = contact_force_bw(c3d)
fig, ax = plt.subplots(figsize=(7, 3))
ax.axhspan(2, 3, color="0.9")
for joint in ("knee_r", "knee_l", "hip_r", "hip_l"):
    ax.plot(c3d.job.kinematics.time, contact[joint], label=f"{joint} (peak {contact[joint].max():.2f} BW)")
ax.set_ylabel("contact force (BW)")
ax.set_xlabel("time (s)")
ax.legend(fontsize=7)
emg = c3d.emg
for channel, muscle, agree, constant in zip(emg.channels, emg.muscles, emg.agreement, emg.constant):
    print(f"{channel:5s} {muscle:11s} on/off agreement {agree:.0%} (constant guess {constant:.0%})")
