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
# # Two-segment elastic foot with circle-plane contacts (paper §3.2, Figs. 8–9)
#
# The foot element (`mobilebody.model.foot`) is planar, in the foot's sagittal plane (x forward along the foot's
# heading, z up, angles positive toe down). It has two rigid segments:
#
# * the **hind foot**, fixed to the ankle centre, with angle θ to the floor; it carries the heel contact circle
#   (radius R₂ at offset Δr₂ from the ankle) and the joint to the fore foot (at Δr₃);
# * the **fore foot**, turned by φ relative to the hind foot about a **revolute joint** with a nonlinear torsional
#   spring `τ = −k φ (1 + c φ²)` that stiffens as the fore foot bends; it carries the fore-foot circle (radius R₁
#   at Δr₁ from the joint).
#
# Each circle presses on the floor z = 0 with a **regularised** normal law `N = k_c · max(R − z_centre, 0)^e`
# (Hunt–Crossley exponent, smooth at first contact), acting at the floor point below the circle's centre. The
# horizontal ankle force is carried by friction **shared in proportion to the normal forces** (equal friction
# utilisation, which keeps the problem statically determinate).
#
# Given the ankle wrench from the inverse dynamics (force and moment of the shank on the foot) and the measured
# horizontal ankle position, `static_equilibrium` solves the vertical force balance, the moment balance of the
# whole foot about the ankle and the moment balance of the fore foot about its joint for the ankle height, θ and
# φ at every stance instant. The design vector x (joint stiffness, forward offsets of the two circles and of the
# joint, and the heights of the joint and of both circles, `MEASURED_DESIGN`) is identified by minimising
# eq. 25,
#
# $$ f(\mathbf x) = \tfrac12 \sum_{i=1}^{m} \Big[\big(r_i^{\text{meas}} - r_i^{\text{sim}}(\mathbf x)\big)^2
#    + \big(p_i^{\text{meas}} - p_i^{\text{sim}}(\mathbf x)\big)^2\Big], $$
#
# over the m stance instants on the force plate. What is measured (`stance_data`): r, the **height of the ankle
# centre** above the floor, and p, the **hind-foot angle**, the angle of the line from the heel marker to the
# ankle centre about the lateral axis relative to the same line in the static calibration trial (the neutral null
# position). The fore-foot angle φ is not measured; it is whatever the equilibrium makes it.

# %%
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle

from mobilebody import datasets
from mobilebody.kinematics import plug_in_gait
from mobilebody.model.foot import (ElasticFoot, contact_forces, geometry, identify_stance, stance_data,
                                   static_equilibrium)
from mobilebody.model.inverse_dynamics import leg_inverse_dynamics
from mobilebody.validation.pig_study import CASES, load_case


def draw_foot(ax, foot, pose, title):
    """The foot in pose (ankle height, θ, φ) with the ankle above x = 0: segments, contact circles, floor."""
    p = {k: v[0] * 1000.0 for k, v in geometry(foot, np.array([[0.0, pose[0]]]), np.array([pose[1]]),
                                                   np.array([pose[2]])).items()}
    hind = np.array([p["ankle"], p["hind_circle"], p["joint"], p["ankle"]])
    ax.fill(hind[:, 0], hind[:, 1], color="tab:blue", alpha=0.2)
    ax.plot(hind[:, 0], hind[:, 1], "-", color="tab:blue", lw=1.5, label="hind foot")
    ax.plot(*np.array([p["joint"], p["fore_circle"]]).T, "-", color="tab:orange", lw=3, label="fore foot")
    ax.add_patch(Circle(p["hind_circle"], foot.hind_radius * 1000.0, fill=False, color="tab:blue"))
    ax.add_patch(Circle(p["fore_circle"], foot.fore_radius * 1000.0, fill=False, color="tab:orange"))
    ax.plot(*p["ankle"], "ko", ms=6, label="ankle")
    ax.plot(*p["joint"], "o", color="tab:green", ms=6, label="joint (spring)")
    ax.axhline(0.0, color="0.3", lw=1)
    ax.axhspan(-15.0, 0.0, color="0.85")
    ax.set_xlim(-80.0, 220.0)
    ax.set_ylim(-15.0, 100.0)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x along the foot (mm)")


# %%
foot = ElasticFoot()
rest = np.array([foot.hind_radius - foot.hind_circle_z, 0.0, 0.0])      # unloaded: both circles just touch
WEIGHT = 700.0
loads = {"heel strike: COP under the heel circle": foot.hind_circle_x,
         "push-off: COP under the fore foot": foot.joint_x + 0.9 * foot.fore_circle_x}

fig, axes = plt.subplots(1, 1 + len(loads), figsize=(13, 3.6), sharey=True)
draw_foot(axes[0], foot, rest, "at rest (no load)")
for ax, (name, cop) in zip(axes[1:], loads.items()):
    pose = static_equilibrium(foot, np.zeros(1), np.array([[0.0, -WEIGHT]]), np.array([cop * WEIGHT]),
                              np.array([[0.075, 0.0, 0.0]]))[0]
    points = geometry(foot, np.array([[0.0, pose[0]]]), pose[1:2], pose[2:3])
    n_hind, n_fore = (n[0] for n in contact_forces(foot, points))
    draw_foot(ax, foot, pose, f"{name}\nθ {np.degrees(pose[1]):.1f}°, φ {np.degrees(pose[2]):.1f}°; "
                              f"N heel {n_hind:.0f} N, fore {n_fore:.0f} N")
    ax.annotate("", xy=(cop * 1000.0, 0.0), xytext=(cop * 1000.0, 40.0),
                arrowprops=dict(arrowstyle="<-", color="tab:red", lw=1.5))
axes[0].set_ylabel("z (mm)")
axes[0].legend(fontsize=7, loc="upper right")
fig.suptitle(f"ElasticFoot() defaults under a {WEIGHT:.0f} N vertical load (red: ground reaction at the COP)")
fig.tight_layout()

# %% [markdown]
# ## Identification on btk set A
#
# Plug-in-Gait kinematics of the walk and of the static trial (for the neutral hind-foot angle and ankle height),
# leg inverse dynamics for the ankle wrench, then eq. 25 on one foot's force-plate stance. Only the left foot is
# identified here to keep the notebook quick (the right stance takes about twice as long); `SIDE = "R"` works the
# same way.

# %%
# btk set A with Plug-in-Gait calibrated on its static trial, as in the validation run
motion, static, cal = load_case(datasets.data_dir(), CASES[1], force_plates=True)
pig = plug_in_gait(motion, cal)
static_pig = plug_in_gait(static, cal, static=True)
kin = leg_inverse_dynamics(motion, pig, cal.body_mass)

SIDE = "L"
stance = stance_data(motion, pig, kin, static, static_pig, SIDE)
fit = identify_stance(stance, cal.body_mass)

print(f"{SIDE} stance: {len(stance.frames)} instants, {fit.evaluations} evaluations of eq. 25, cost {fit.cost:.4f}")
print(f"{'parameter':16} {'value':>9} {'std':>9}  unit")
for name, value, sd in zip(fit.names, fit.foot.design(fit.names), fit.std):
    unit, scale = ("N·m/rad", 1.0) if name == "joint_stiffness" else ("mm", 1000.0)
    print(f"{name:16} {value * scale:9.1f} {sd * scale:9.1f}  {unit}")
print(f"RMS ankle height {fit.height_rms * 1000:.1f} mm, hind-foot angle {np.degrees(fit.angle_rms):.2f}°")

# %%
time = motion.time[stance.frames]
points = geometry(fit.foot, np.column_stack([stance.ankle_x, fit.pose[:, 0]]), fit.pose[:, 1], fit.pose[:, 2])
n_hind, n_fore = contact_forces(fit.foot, points)
grf = kin.grf[SIDE][stance.frames, 2]
off = np.flatnonzero(n_hind <= 0.0)

fig, (ax_angle, ax_force) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
ax_angle.plot(time, np.degrees(stance.hind_angle), "k", lw=2, alpha=0.5, label="measured (heel → ankle line)")
ax_angle.plot(time, np.degrees(fit.pose[:, 1]), "tab:blue", lw=1.2, ls="--", label="simulated θ (static equilibrium)")
ax_angle.plot(time, np.degrees(fit.pose[:, 2]), "tab:orange", lw=1, ls=":", label="simulated φ (fore foot, not measured)")
ax_angle.set_ylabel("angle, toe down + (°)")
ax_angle.set_title(f"btk set A, {SIDE} stance: hind-foot angle RMS {np.degrees(fit.angle_rms):.2f}°, "
                   f"ankle height RMS {fit.height_rms * 1000:.1f} mm", fontsize=9)
ax_force.plot(time, grf, "k", lw=2, alpha=0.5, label="measured vertical GRF")
ax_force.plot(time, n_hind, "tab:blue", label="simulated heel circle N")
ax_force.plot(time, n_fore, "tab:orange", label="simulated fore-foot circle N")
ax_force.plot(time, n_hind + n_fore, "tab:green", ls="--", lw=1, label="simulated sum")
ax_force.set_ylabel("force (N)")
ax_force.set_xlabel("time (s)")
for ax in (ax_angle, ax_force):
    if off.size:
        ax.axvline(time[off[0]], color="0.6", lw=0.8, ls="-.")
    ax.axhline(0.0, color="0.8", lw=0.5)
    ax.legend(fontsize=7)
fig.tight_layout()

# %% [markdown]
# While both circles are loaded the simulated hind-foot angle hardly moves: the load passes from the heel circle
# onto the fore-foot circle with the foot almost flat, whereas the measured angle of the heel → ankle line already
# rises steadily through mid-stance as the heel begins to lift. The static model does not roll: the heel circle keeps
# a share of the load until the equilibrium with it no longer exists, and then the model switches abruptly from heel + fore-foot contact to
# fore-foot-only contact (dash-dotted line), with a step in the simulated hind-foot angle and in both contact
# forces, while the measured angle keeps rising smoothly through terminal stance. The angle error therefore
# comes both from the too-flat foot before heel-off and from the jump and the plateau after it. In the drawing
# above the same holds for the default foot: the heel circle only unloads completely once the centre of pressure
# reaches the fore-foot circle. The two contact forces add up to the measured vertical ground reaction up to the
# foot's weight and inertia, which are small beside it. The standard deviations come from the Gauss–Newton
# covariance at the optimum; some are as large as the parameters themselves and others vanish, a sign that one
# stance of ankle height and hind-foot angle (without the fore-foot angle) leaves that matrix close to singular:
# they say which parameters are poorly determined rather than by how much.

# %% [markdown]
# ## Forward dynamics: the 24-DOF model walks a gait cycle on two elastic feet
#
# `simulate_walk` builds the 24-DOF kinematic tree with a fore-foot joint per foot and the four circle-plane
# contacts, starts from the measured state at a right foot strike and integrates one gait cycle in Exudyn. Every
# coordinate is driven by its inverse-dynamics generalised force (eq. 24, feed-forward) plus a PD tracking
# controller towards the measured coordinates; the pelvis has no muscles, so everything applied to it — the
# inverse dynamics' own pelvis residual fed forward, and the PD terms — is a residual force, plotted below so its
# size can be judged. The left foot uses the parameters identified above; the right foot
# keeps the starting geometry of eq. 25 (circles spanning its COP path) to keep the notebook quick.

# %%
from mobilebody.model.foot import initial_foot
from mobilebody.model.simulate import neutral_foot_rotation, simulate_walk, simulation_window
from mobilebody.report.simulation import simulation_figure

plates = motion.force_plates_at_marker_rate()
feet = {SIDE: fit.foot}
for other in "LR":
    if other not in feet:
        feet[other] = initial_foot(stance_data(motion, pig, kin, static, static_pig, other), cal.body_mass)
rotation = {s: neutral_foot_rotation(static, static_pig, s) for s in "LR"}
start, stop, cycle_side = simulation_window(motion, plates)
simulation = simulate_walk(motion, pig, cal.body_mass, feet, start=start, stop=stop, plates=plates,
                           foot_rotation=rotation)
m = simulation.metrics
print(f"{cycle_side} gait cycle, frames {motion.frames[start]}–{motion.frames[stop]}: real-time factor "
      f"{m['real_time_factor']:.2f}")
for s in "LR":
    print(f"{s}: vertical GRF RMS {m[s]['vertical_grf_rms_N']:.0f} N ({m[s]['vertical_grf_rms_bw']:.2f} BW) over "
          f"{100 * m[s]['compared_fraction']:.0f} % of the samples")
print(f"tracking RMS pelvis {m['pelvis_tracking_rms_m'] * 1000:.1f} mm, joints {m['joint_tracking_rms_deg']:.2f}°; "
      f"pelvis residual force RMS {m['residual_force_rms_bw']:.2f} BW")
print(f"where every ground reaction is measured ({100 * m['measured_fraction']:.0f} % of the samples): residual "
      f"{m['residual_force_rms_bw_where_measured']:.2f} BW, of which the inverse dynamics itself needs "
      f"{m['inverse_dynamics_residual_force_rms_bw_where_measured']:.2f} BW")
simulation_figure(simulation, cal.body_mass, "btk set A: forward simulation")

# %% [markdown]
# The model completes the cycle without falling and the stance feet carry loads of the measured size, but the
# curves show what a tracking simulation with a linear contact law does: force transients at each foot strike
# (the measured foot trajectory brings the circle onto the floor faster than a heel pad would), load shared
# between the circles differently from the plate's single resultant, and pelvis residual forces of a few tenths of
# body weight — also where a foot stands off the plates, whose load the inverse dynamics never saw. Even where
# every ground reaction is measured, the inverse dynamics of the measured walk needs a pelvis residual of about
# 0.2 BW (measured motion, body model and plates do not quite agree); the simulation needs about twice that.
# The samples of off-plate stances and the first 50 ms are left out of the GRF RMS.
