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
# # Preprocessing: Kalman/RTS smoothing, gap bridging, derivatives with uncertainty
#
# c3d-org sample 09 is a raw Vicon Workstation trial with real gaps (markers entering and leaving the
# capture volume). The smoother tunes its noise levels per marker, returns position, velocity and acceleration
# with standard deviations, bridges gaps up to 0.2 s and never extrapolates. We add an artificial 0.15 s gap
# to one marker to see the bridge against the samples we removed, and compare with the classic alternative:
# a zero-lag Butterworth filter with Winter's residual cut-off and central differences.

# %%
import matplotlib.pyplot as plt
import numpy as np

from mobilebody import datasets
from mobilebody.io import read_c3d
from mobilebody.preprocess import butterworth_smooth, describe_gaps, smooth

trial = read_c3d(datasets.path("c3dorg-09-raw"))
markers = trial.markers.copy()
j = trial.labels.index("LKNE")
removed = slice(120, 129)                      # 9 frames = 0.15 s at 60 Hz
original = markers[removed, j].copy()
markers[removed, j] = np.nan

result = smooth(markers, trial.rate)
butter = butterworth_smooth(markers, trial.rate)
print(f"noise (median) {np.nanmedian(result.measurement_noise) * 1e3:.2f} mm, "
      f"cut-off (median) {np.nanmedian(result.cutoff):.1f} Hz (Butterworth residual: "
      f"{np.nanmedian(butter.cutoff):.1f} Hz)")
print("\n".join(describe_gaps(result.unbridged_gaps, trial.labels, trial.first_frame, trial.n_frames)[:6]))

# %%
t = trial.time
fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
for ax, name, sd, raw, classic, unit in [
        (axes[0], result.position, result.position_std, markers, butter.position, "m"),
        (axes[1], result.velocity, result.velocity_std, None, butter.velocity, "m/s"),
        (axes[2], result.acceleration, result.acceleration_std, None, butter.acceleration, "m/s²")]:
    x, s = name[:, j, 2], sd[:, j, 2]
    if raw is not None:
        ax.plot(t, raw[:, j, 2], ".", ms=3, color="0.5", label="raw")
        ax.plot(t[removed], original[:, 2], "x", color="k", label="removed samples")
    ax.fill_between(t, x - 2 * s, x + 2 * s, alpha=0.3, label="±2σ")
    ax.plot(t, x, label="Kalman/RTS")
    ax.plot(t, classic[:, j, 2], "--", lw=0.8, label="Butterworth + central differences")
    ax.set_ylabel(f"LKNE z ({unit})")
axes[0].legend(fontsize=7)
axes[2].set_xlabel("time (s)")

# %%
bridge_error = np.linalg.norm(result.position[removed, j] - original, axis=1)
sigma = np.linalg.norm(result.position_std[removed, j], axis=1)
print(f"bridge error {bridge_error.max() * 1e3:.2f} mm (max), reported σ {sigma.max() * 1e3:.2f} mm (max)")
assert bridge_error.max() < 0.01
assert (bridge_error < 4 * sigma).all()
leading = trial.gaps("LTIB")[0]                # LTIB appears only at frame 42: nothing before is invented
assert leading.first_frame == trial.first_frame
assert np.isnan(result.position[:leading.length, trial.labels.index("LTIB")]).all()
