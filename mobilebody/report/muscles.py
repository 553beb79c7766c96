"""Figures of ``mobilebody muscles``: joint contact forces in body weights, and the largest muscle forces."""

from __future__ import annotations

import numpy as np

from ..pipeline.muscles import MuscleResult, contact_force_bw

__all__ = ["muscle_figures", "comparison_figure", "PUBLISHED_KNEE_PEAK_BW"]

#: peak tibiofemoral contact force in walking measured with instrumented knee implants (body weights): the
#: range the issue and the implant literature give (Kutzner et al. 2010, J Biomech 43:2164, mean 2.6 BW)
PUBLISHED_KNEE_PEAK_BW = (2.0, 3.0)


def muscle_figures(result: MuscleResult, muscles_shown: int = 10) -> dict:
    """``joint_contact``: the hips' and knees' contact force (BW) over time with the published knee range;
    ``muscle_forces``: the ``muscles_shown`` muscles with the largest peak force.  Empty without loads."""
    # deferred: matplotlib loads only when figures are drawn
    from matplotlib.figure import Figure

    if result.analysis is None:
        return {}
    time = result.job.kinematics.time
    contact = Figure(figsize=(8, 4))
    ax = contact.add_subplot()
    ax.axhspan(*PUBLISHED_KNEE_PEAK_BW, color="0.9", label="knee peak, instrumented implants (2–3 BW)")
    contacts = contact_force_bw(result)
    # the hips and knees are what gait studies report; other joints only when a model has neither
    shown = [j for j in contacts if j.startswith(("hip", "knee"))] or list(contacts)
    for joint in shown:
        force = contacts[joint]
        ax.plot(time, force, label=f"{joint} (peak {np.nanmax(force):.2f} BW)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("joint contact force (body weights)")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"{result.job.model.name}: joint reaction force on the child body")
    so = result.analysis.optimisation
    muscles = len(result.geometry.muscles)
    peak = np.max(so.forces[:, :muscles], axis=0)
    forces = Figure(figsize=(8, 4))
    ax = forces.add_subplot()
    for m in np.argsort(peak)[::-1][:muscles_shown]:
        ax.plot(time, so.forces[:, m], label=so.actuators[m])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("muscle force (N)")
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    ax.set_title("static optimisation (min Σa², rigid tendon): the largest muscle forces")
    figures = {"joint_contact": contact, "muscle_forces": forces}
    emg = result.emg
    if emg is not None:
        figures["emg"] = _emg_figure(result, emg)
    return figures


def _emg_figure(result: MuscleResult, emg) -> object:
    # deferred: matplotlib loads only when figures are drawn
    from matplotlib.figure import Figure

    time = result.job.kinematics.time
    so = result.analysis.optimisation
    envelope = result.job.emg.envelope
    rows = len(emg.channels)
    figure = Figure(figsize=(8, 1.3 * rows + 0.6))
    for k, (channel, muscle) in enumerate(zip(emg.channels, emg.muscles)):
        ax = figure.add_subplot(rows, 1, k + 1)
        activation = so.activations[:, so.actuators.index(muscle)]
        ax.fill_between(time, 0, 1, where=emg.emg_on[:, k], color="0.85", step="mid", label="EMG on")
        ax.plot(time, envelope[:, k] / np.max(envelope[:, k]), color="0.3", lw=1, label="EMG envelope / peak")
        ax.plot(time, activation / max(np.max(activation), 1e-12), color="C3", lw=1.2, label="activation / peak")
        ax.set_ylabel(channel, fontsize=7)
        ax.set_yticks([])
        ax.text(1.0, 0.9, f"{muscle}: agree {emg.agreement[k]:.0%} (constant {emg.constant[k]:.0%})",
                transform=ax.transAxes, ha="right", fontsize=7)
        if k < rows - 1:
            ax.set_xticklabels([])
    figure.axes[0].legend(fontsize=6, loc="upper left", ncol=3)
    figure.axes[-1].set_xlabel("time (s)")
    return figure


def comparison_figure(series: dict, ylabel: str, title: str, band: tuple[float, float] | None = None) -> object:
    """One panel per ``series`` entry, label → (time, ours, theirs or None): ours a line, theirs dots; ``band`` a
    shaded reference range."""
    # deferred: matplotlib loads only when figures are drawn
    from matplotlib.figure import Figure

    rows = len(series)
    figure = Figure(figsize=(8.27, 1.9 * rows + 0.8))
    figure.suptitle(title, fontsize=9)
    for k, (label, (time, ours, theirs)) in enumerate(series.items()):
        ax = figure.add_subplot(rows, 1, k + 1)
        if band is not None:
            ax.axhspan(*band, color="0.9")
        ax.plot(time, ours, color="C0", lw=1.3)
        if theirs is not None:
            ax.plot(time, theirs, ".", color="C3", ms=3)
            peak = np.nanmax(np.abs(theirs))
            rms = np.sqrt(np.nanmean((np.asarray(ours) - theirs) ** 2))
            label = f"{label}: RMS difference {rms:.3g} ({100 * rms / peak:.2f} % of peak)"
        ax.set_title(label, fontsize=8, loc="left")
        ax.set_ylabel(ylabel, fontsize=7)
        ax.tick_params(labelsize=7)
    figure.axes[-1].set_xlabel("time (s)", fontsize=8)
    figure.tight_layout()
    return figure
