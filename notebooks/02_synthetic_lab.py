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
# # The synthetic gait lab
#
# A seeded subject with a true skeleton walks; markers sit on its bones as on a real person and slide with
# the soft tissue. We look at the subject, its markers and artefacts, the force plates and the truth, and
# score Plug-in-Gait against the truth.

# %%
import matplotlib.pyplot as plt
import numpy as np

from mobilebody.kinematics import PigParameters, calibrate, plug_in_gait
from mobilebody.kinematics.frames import to_local
from mobilebody.synthetic import generate

session = generate(seed=3, strides=6)
s = session.subject
print(f"{s.body_mass:.1f} kg, {s.height:.2f} m, leg lengths {np.round(s.leg_length, 3)} m, "
      f"knee widths {np.round(s.knee_width, 3)} m")
print("markers:", ", ".join(session.walk.labels))

# %% [markdown]
# Artefact: the knee marker's path in the true femur frame over a few strides, and the tibia device, which
# hardly moves against the bone.

# %%
truth, walk = session.truth, session.walk
fig, axes = plt.subplots(1, 2, figsize=(9, 4))
for ax, name, key, origin in ((axes[0], "LKNE", "R_femur_L", "LKJC"), (axes[1], "LTIBM1", "R_tibia_L", "LAJC")):
    local = to_local(truth[key], truth[origin], walk.marker(name)) * 1000
    ax.plot(local[:, 0] - local[:, 0].mean(), local[:, 2] - local[:, 2].mean(), lw=0.6)
    ax.set_title(f"{name} relative to the bone (mm)")
    ax.set_xlabel("anterior (mm)")
    ax.set_ylabel("proximal (mm)")
    ax.set_aspect("equal", adjustable="datalim")

# %% [markdown]
# Force plates: one right and the following left footfall, ground reactions from whole-body momentum.

# %%
plates = walk.force_plates
t = np.arange(plates.n_samples) / plates.rate
fig, ax = plt.subplots(figsize=(9, 3))
ax.plot(t, plates.vertical_force / (s.body_mass * 9.81))
ax.set_xlabel("time (s)")
ax.set_ylabel("vertical GRF (BW)")

# %% [markdown]
# Plug-in-Gait against the truth: knee angles.

# %%
result = plug_in_gait(walk, calibrate(session.static, PigParameters.from_subject(walk.subject)))
fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
for k, label in enumerate(("flexion", "adduction", "rotation")):
    axes[k].plot(walk.time, np.degrees(truth["angle_LKneeAngles"][:, k]), label="truth (bone)")
    axes[k].plot(walk.time, np.degrees(result.angles["LKneeAngles"][:, k]), label="Plug-in-Gait (skin markers)")
    axes[k].set_ylabel(f"L knee {label} (°)")
axes[0].legend()
axes[2].set_xlabel("time (s)")
rms = np.degrees(np.sqrt(np.mean((result.angles["LKneeAngles"] - truth["angle_LKneeAngles"]) ** 2, axis=0)))
constant = np.degrees(np.std(truth["angle_LKneeAngles"], axis=0))
print("Plug-in-Gait knee error RMS (deg):", rms.round(2), " a constant output's:", constant.round(2))
assert rms[0] < 6 and np.isfinite(rms).all()
