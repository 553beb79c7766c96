"""Figures of ``mobilebody muscles``: joint contact forces in body weights, and the largest muscle forces."""

from __future__ import annotations

import numpy as np

from ..pipeline.muscles import MuscleResult, contact_force_bw

__all__ = ["muscle_figures", "PUBLISHED_KNEE_PEAK_BW"]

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
    return {"joint_contact": contact, "muscle_forces": forces}
