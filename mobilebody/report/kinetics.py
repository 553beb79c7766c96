"""Figure of joint kinetics: sagittal moments and powers of hip, knee and ankle, ours against a file's Nexus
outputs when it carries them."""

from __future__ import annotations

import numpy as np

__all__ = ["kinetics_figure"]


def kinetics_figure(time: np.ndarray, ours: dict, nexus: dict, title: str):
    """``ours``: :meth:`~mobilebody.model.inverse_dynamics.PigKinetics.vicon_outputs` (per kg, SI); ``nexus``:
    the trial's outputs (moments in N·mm/kg) — curves drawn only for the names it has."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.27, 11.0))
    for row, joint in enumerate(("Hip", "Knee", "Ankle")):
        for col, (quantity, scale, unit) in enumerate((("Moment", 1000.0, "N·m/kg"), ("Power", 1.0, "W/kg"))):
            ax = fig.add_subplot(3, 2, 2 * row + col + 1)
            component = 0 if quantity == "Moment" else 2
            for side, colour in (("L", "tab:red"), ("R", "tab:green")):
                name = f"{side}{joint}{quantity}"
                if name in nexus:
                    ax.plot(time, nexus[name][:, component] / scale, color=colour, lw=3, alpha=0.35,
                            label=f"{side} Nexus")
                ax.plot(time, ours[name][:, component], color=colour, lw=0.8, ls="--", label=f"{side} MobileBody")
            ax.set_ylabel(f"{joint.lower()} {'sagittal moment' if col == 0 else 'power'} ({unit})", fontsize=8)
            if row == 0 and col == 0:
                ax.set_title(title, fontsize=10)
                ax.legend(fontsize=7)
            if row == 2:
                ax.set_xlabel("time (s)")
    return fig
