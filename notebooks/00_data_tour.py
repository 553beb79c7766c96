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
# # A tour of the bundled data
#
# Read a Vicon Plug-in-Gait walking trial, look at its markers, gaps, force plates and events, and check
# that quiet standing on the plates weighs the subject.

# %%
import matplotlib.pyplot as plt
import numpy as np

from mobilebody import datasets
from mobilebody.cli import format_info
from mobilebody.io import read_c3d

walk = read_c3d(datasets.path("btk-a-motion"))
print(format_info(walk)[:1500])

# %% [markdown]
# Marker trajectories are `(T, N, 3)` arrays in metres; events are Vicon frame numbers.

# %%
heel = walk.marker("LHEE")
fig, ax = plt.subplots(figsize=(8, 3))
ax.plot(walk.time, heel[:, 2], label="LHEE z")
for event in walk.events_of("Left", "Foot Strike"):
    ax.axvline(event.time, color="k", lw=0.5)
ax.set_xlabel("time (s)")
ax.set_ylabel("height (m)")
ax.legend()

# %% [markdown]
# Force plates: ground reaction on the subject in the lab frame, at the analog rate and at the marker rate.

# %%
plates = walk.force_plates_at_marker_rate()
fig, ax = plt.subplots(figsize=(8, 3))
ax.plot(walk.time, plates.vertical_force / (walk.subject["Bodymass"] * 9.81))
ax.set_xlabel("time (s)")
ax.set_ylabel("vertical GRF (body weights)")

# %% [markdown]
# Quiet standing: the mean total vertical force of the static trial of set C equals the body weight.

# %%
static = read_c3d(datasets.path("btk-c-static"))
ratio = static.force_plates.vertical_force.sum(axis=1).mean() / (static.subject["Bodymass"] * 9.81)
print(f"mean vertical force / body weight = {ratio:.4f}")
assert abs(ratio - 1) < 0.03
assert np.nanmax(plates.vertical_force) / (walk.subject["Bodymass"] * 9.81) > 0.9
