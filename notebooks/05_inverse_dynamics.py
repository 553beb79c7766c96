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
# # Inverse dynamics: joint moments and powers over the gait cycle, ours against Vicon Nexus's
#
# On the bundled real Vicon walk (btk set A) we run our Plug-in-Gait kinematics and leg inverse dynamics
# (`mobilebody.model.inverse_dynamics.leg_inverse_dynamics`) and compare hip, knee and ankle sagittal moments and
# powers with the ones Nexus stored in the C3D.
#
# Conventions, as Nexus's: moments are internal, the proximal segment's action on the distal one, expressed in
# the distal segment's axes and normalised by body mass (N·m/kg); components are reordered to sagittal (X),
# frontal (Y), transverse (Z), with the left side mirrored so a flexor, abductor or internal-rotator moment has
# the same sign on both legs (`VICON_COMPONENTS`). Powers are M · (ω_distal − ω_proximal) in W/kg (the Z
# component). Segment masses, centres of mass and radii of gyration are Dempster's, as in Plug-in-Gait.

# %%
import matplotlib.pyplot as plt
import numpy as np

from mobilebody import datasets
from mobilebody.kinematics import plug_in_gait
from mobilebody.model.inverse_dynamics import leg_inverse_dynamics
from mobilebody.preprocess.gait import cycles, gait_events, normalise
from mobilebody.validation.pig_study import CASES, load_case

# btk set A with Plug-in-Gait calibrated on its static trial, as in the validation run
motion, static, cal = load_case(datasets.data_dir(), CASES[1], force_plates=True)
pig = plug_in_gait(motion, cal)
kin = leg_inverse_dynamics(motion, pig, cal.body_mass)
ours = kin.vicon_outputs()
for line in kin.assignment:
    print(line)

# %%
JOINTS = ("Hip", "Knee", "Ankle")
COLOURS = {"L": "tab:red", "R": "tab:blue"}
stance = {s: kin.grf[s][:, 2] > 20.0 for s in "LR"}


def sagittal(side, joint):
    """(ours, Vicon) sagittal moment N·m/kg and power W/kg, each (T,)."""
    m, p = side + joint + "Moment", side + joint + "Power"
    return (ours[m][:, 0], motion.outputs[m][:, 0] / 1000.0), (ours[p][:, 2], motion.outputs[p][:, 2])


# per side, the gait cycle(s) holding the force-plate stance; without one, plot against time over stance
events = gait_events(motion)
spans = {s: [(a, b) for a, b in cycles(events, s)
             if stance[s].any() and a <= np.flatnonzero(stance[s])[0] and np.flatnonzero(stance[s])[-1] <= b]
         for s in "LR"}
by_cycle = all(spans[s] for s in "LR")


def trace(side, values):
    """x and y (one line per cycle) for plotting."""
    if by_cycle:
        return np.linspace(0.0, 100.0, 101), normalise(values, spans[side]).T
    frames = np.flatnonzero(stance[side])
    return frames / motion.rate, values[frames]


fig, axes = plt.subplots(3, 2, figsize=(10, 9), sharex=True)
for row, joint in enumerate(JOINTS):
    for col, pair in enumerate(zip(*(sagittal(s, joint) for s in "LR"))):
        ax = axes[row, col]
        for side, (mine, vicon) in zip("LR", pair):
            x, y = trace(side, mine)
            ax.plot(x, y, "-", color=COLOURS[side], label=f"{side} ours")
            x, y = trace(side, vicon)
            ax.plot(x, y, "--", color=COLOURS[side], label=f"{side} Nexus")
        ax.axhline(0.0, color="0.7", lw=0.5)
        ax.set_ylabel(f"{joint} {('moment (N·m/kg)', 'power (W/kg)')[col]}")
for ax in axes[-1]:
    ax.set_xlabel("gait cycle (%)" if by_cycle else "time (s), stance only")
axes[0, 0].legend(fontsize=8)
fig.suptitle("btk set A: sagittal moments and powers, ours (solid) vs Vicon Nexus (dashed)")
fig.tight_layout()

# %%
print(f"{'joint':6} {'side':4} {'frames':>6} {'moment RMS (N·m/kg)':>20} {'power RMS (W/kg)':>17}")
for joint in JOINTS:
    for side in "LR":
        (m_ours, m_vicon), (p_ours, p_vicon) = sagittal(side, joint)
        ok = stance[side] & np.isfinite(m_vicon) & np.isfinite(p_vicon)
        if not ok.any():
            print(f"{joint:6} {side:4} {0:6d} {'–':>20} {'–':>17}")
            continue
        rms_m = np.sqrt(np.mean((m_ours - m_vicon)[ok] ** 2))
        rms_p = np.sqrt(np.mean((p_ours - p_vicon)[ok] ** 2))
        print(f"{joint:6} {side:4} {ok.sum():6d} {rms_m:20.3f} {rms_p:17.3f}")

# %% [markdown]
# Over stance our sagittal moments follow Nexus's closely on both legs: the ankle most closely (it is dominated
# by the ground reaction) and the hip least (it accumulates the foot, shank and thigh terms, so differences in
# joint centres and segment kinematics add up). Power differences are largest in absolute terms at the ankle,
# around the push-off burst where the power itself peaks. In swing, with no ground reaction, the curves keep the
# same shape, departing most in terminal swing at the knee and hip where segment accelerations dominate. Gaps in
# the dashed lines are frames where Nexus stored no kinetics.
