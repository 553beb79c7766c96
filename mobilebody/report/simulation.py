"""Figure of a forward simulation: simulated circle contact forces against the measured vertical GRF per foot, and
the pelvis residual forces the tracking needed."""

from __future__ import annotations

import numpy as np

from ..constants import STANDARD_GRAVITY

__all__ = ["simulation_figure"]


def simulation_figure(result, body_mass: float, title: str):
    from matplotlib.figure import Figure

    weight = body_mass * STANDARD_GRAVITY
    fig = Figure(figsize=(8.27, 9.5))
    for k, side in enumerate("LR"):
        ax = fig.add_subplot(3, 1, k + 1)
        normal = result.contact_normal[side] / weight
        ax.plot(result.time, result.grf_measured[side][:, 2] / weight, color="k", lw=2.5, alpha=0.4,
                label="measured (force plates)")
        ax.plot(result.time, normal.sum(axis=1), color="tab:blue", lw=1.2, label="simulated (both circles)")
        ax.plot(result.time, normal[:, 0], color="tab:orange", lw=0.7, ls="--", label="hind-foot circle")
        ax.plot(result.time, normal[:, 1], color="tab:green", lw=0.7, ls="--", label="fore-foot circle")
        m = result.metrics.get(side, {})
        ax.set_ylabel(f"{side} vertical GRF (BW)")
        ax.set_title(f"{side}: RMS {m.get('vertical_grf_rms_bw', np.nan):.2f} BW where measured", fontsize=9)
        if k == 0:
            ax.legend(fontsize=7)
            fig.suptitle(f"{title} (real-time factor {result.real_time_factor:.2f})", fontsize=10)
    ax = fig.add_subplot(3, 1, 3)
    for k, axis in enumerate("xyz"):
        ax.plot(result.time, result.residual_force[:, k] / weight, lw=1, label=f"pelvis {axis}")
    m = result.metrics
    ax.set_ylabel("pelvis residual force (BW)")
    ax.set_title(f"residual force RMS {m.get('residual_force_rms_bw', np.nan):.2f} BW (of its parts, the inverse "
                 f"dynamics' own fed forward {m.get('inverse_dynamics_residual_force_rms_bw', np.nan):.2f}, the "
                 f"tracking {m.get('tracking_residual_force_rms_bw', np.nan):.2f}: they partly cancel)", fontsize=8)
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7)
    return fig
