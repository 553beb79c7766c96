"""Single-trial report: gait-cycle curves of every joint angle, Plug-in-Gait and MobileBody side by side, the
ground reactions, joint moments and powers by MobileBody's inverse dynamics (beside the file's Nexus outputs)
when force plates exist, and OpenSim's IK, ID and static optimisation of the trial's exported project beside ours
when given."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..constants import STANDARD_GRAVITY
from ..io._atomic import atomic_output
from ..io.opensim import Table
from ..pipeline.opensim_tools import SAGITTAL, StaticOptimisationComparison, sagittal_moments
from ..preprocess.gait import cycles, gait_events, mean_sd, normalise
from .kinetics import kinetics_figure
from .viewer import scene_from, stance_and_swing, stills_figure

__all__ = ["trial_report"]

JOINTS = ("Pelvis", "Hip", "Knee", "Ankle", "FootProgress")
_COMPONENT = {"Pelvis": ("tilt", "obliquity", "rotation"), "Hip": ("flexion", "adduction", "internal rotation"),
              "Knee": ("flexion", "varus", "internal rotation"), "Ankle": ("dorsiflexion", "inversion", "internal rotation"),
              "FootProgress": ("X", "Y", "progression (internal +)")}


def cycle_panel(ax, bands, ylabel: str, title: str | None = None) -> None:
    """One panel of gait-cycle curves: per ``(label, cycles (n, 101), colour)`` the mean ± SD band over the
    cycles (none drawn for a model without cycles), 0–100 % of the cycle; a title and legend when ``title``."""
    x = np.linspace(0, 100, 101)
    for label, curves, colour in bands:
        if curves.shape[0] == 0:
            continue
        mean, sd = mean_sd(curves)
        ax.plot(x, mean, color=colour, lw=1.2, label=label)
        ax.fill_between(x, mean - sd, mean + sd, color=colour, alpha=0.2)
    ax.set_xlabel("gait cycle (%)")
    ax.set_ylabel(ylabel, fontsize=8)
    if title is not None:
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=6)


def opensim_figures(pig, mobilebody, spans: dict, ik: Table, inverse_dynamics: Table | None) -> list:
    """OpenSim's sagittal hip, knee and ankle angles (IK) and moments (ID, per kg) over the gait cycles beside
    Plug-in-Gait's and MobileBody's, a page each; OpenSim's time is the exported project's (0 at the first frame)."""
    from matplotlib.figure import Figure

    trial = pig.kinematics.trial
    time = np.arange(trial.n_frames) / trial.rate
    mass = pig.kinematics.result.parameters.body_mass
    models = (("Plug-in-Gait", pig, "tab:orange"), ("MobileBody", mobilebody, "tab:blue"))
    moments = {name: sagittal_moments(result) for name, result, _ in models if result.kinetics is not None}
    figures = []
    for quantity in ("angle", "moment") if inverse_dynamics is not None else ("angle",):
        fig = Figure(figsize=(8.27, 9))
        for row, (stem, (joint, _)) in enumerate(SAGITTAL.items()):
            for col, side in enumerate("LR"):
                name = f"{stem}_{side.lower()}"
                if quantity == "angle":
                    sign = -1.0 if joint == "Knee" else 1.0      # OpenSim's knee angle is negative in flexion
                    curves = [(model, sign * np.degrees(result.kinematics.result.angles[f"{side}{joint}Angles"][:, 0]),
                               colour) for model, result, colour in models]
                    theirs = np.interp(time, ik.time, ik[name])
                    theirs = theirs if ik.in_degrees else np.degrees(theirs)
                else:
                    curves = [(model, moments[model][name], colour) for model, _, colour in models if model in moments]
                    theirs = np.interp(time, inverse_dynamics.time, inverse_dynamics[name + "_moment"]) / mass
                bands = [(label, normalise(values, spans[side]), colour) for label, values, colour in curves]
                bands.append(("OpenSim", normalise(theirs, spans[side]), "tab:green"))
                cycle_panel(fig.add_subplot(3, 2, 2 * row + col + 1), bands,
                            f"{name} ({'°' if quantity == 'angle' else 'N·m/kg'})",
                            f"OpenSim {'IK' if quantity == 'angle' else 'ID'} beside ours, "
                            f"{'left' if side == 'L' else 'right'}" if row == 0 else None)
        fig.subplots_adjust(hspace=0.35, wspace=0.3)
        figures.append(fig)
    return figures


#: the muscles the static-optimisation page draws (Gait2392's names without the side)
SO_MUSCLES = ("glut_max2", "glut_med1", "rect_fem", "vas_int", "bifemlh", "med_gas", "soleus", "tib_ant")


def static_optimisation_figure(comparison: StaticOptimisationComparison):
    """OpenSim's static optimisation against ours on the same files: eight muscles' activations over its span,
    both sides, with the agreement over all muscles in the title."""
    from matplotlib.figure import Figure

    summary = comparison.as_json()
    fig = Figure(figsize=(8.27, 9))
    fig.suptitle(f"Static optimisation: OpenSim 4.6 and MobileBody on the same model, coordinates and loads\n"
                 f"{summary['muscles']} muscles: RMS difference median "
                 f"{100 * summary['relative_to_peak_median']:.2f} %, largest "
                 f"{100 * summary['relative_to_peak_max']:.1f} % of OpenSim's peak "
                 f"({summary['worst_muscle']})", fontsize=9)
    for k, muscle in enumerate(SO_MUSCLES):
        ax = fig.add_subplot(4, 2, k + 1)
        for side, style in (("l", "-"), ("r", "--")):
            name = f"{muscle}_{side}"
            if name not in comparison.names:
                continue
            j = comparison.names.index(name)
            ax.plot(comparison.time, comparison.theirs[:, j], style, color="tab:green", lw=1.2,
                    label=f"OpenSim {side.upper()}")
            ax.plot(comparison.time, comparison.ours[:, j], style, color="tab:blue", lw=0.8,
                    label=f"MobileBody {side.upper()}")
        ax.set_ylabel(f"{muscle} activation", fontsize=8)
        ax.set_ylim(0.0, max(0.1, 1.1 * float(np.nanmax(comparison.theirs))))
        if k == 0:
            ax.legend(fontsize=6)
    fig.axes[-1].set_xlabel("time (s, the export's)")
    fig.subplots_adjust(hspace=0.4, wspace=0.3)
    return fig


def trial_report(pig, mobilebody, out: str | Path, opensim: tuple[Table, Table | None] | None = None,
                 static_optimisation: StaticOptimisationComparison | None = None) -> tuple[Path, int]:
    """Write the PDF; ``pig`` and ``mobilebody`` are :class:`~mobilebody.pipeline.PipelineResult` of the same
    session (Plug-in-Gait's with its kinetics when the trial has plates); ``opensim``: OpenSim's IK (and ID)
    tables of the trial's exported project, drawn beside ours; ``static_optimisation``: its static optimisation
    against ours (:func:`~mobilebody.pipeline.opensim_tools.compare_static_optimisation`)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_pdf import PdfPages
    from matplotlib.figure import Figure

    # deferred: report.summary loads matplotlib
    from .summary import title_figure

    trial = pig.kinematics.trial
    events = gait_events(trial)
    spans = {s: cycles(events, s, max_length=int(2.5 * trial.rate)) for s in "LR"}
    models = {"Plug-in-Gait": pig.kinematics.result, "MobileBody": mobilebody.kinematics.result}
    pages = [title_figure("MobileBody trial report", [
        f"trial   {trial.source}", f"frames  {trial.n_frames} at {trial.rate:g} Hz",
        f"events  {events.source}: {len(spans['L'])} left and {len(spans['R'])} right gait cycles",
        "models  Plug-in-Gait (Vicon-exact) and MobileBody (foot-up chains)", "",
        "curves: mean ± SD over gait cycles, 0-100 % from foot strike to foot strike"])]
    for joint in JOINTS:
        fig = Figure(figsize=(8.27, 9))
        for col, side in enumerate("LR"):
            normalised = {name: normalise(np.degrees(result.angles[f"{side}{joint}Angles"]), spans[side])
                          for name, result in models.items()}
            for k, component in enumerate(_COMPONENT[joint]):
                bands = [(name, normalised[name][..., k], colour)
                         for name, colour in zip(models, ("tab:orange", "tab:blue"))]
                cycle_panel(fig.add_subplot(3, 2, 2 * k + col + 1), bands, f"{side} {joint.lower()} {component} (°)",
                            f"{joint} angles, {'left' if side == 'L' else 'right'}" if k == 0 else None)
        fig.subplots_adjust(hspace=0.35, wspace=0.3)
        pages.append(fig)
    scene = scene_from(trial, {name: result.segment_points for name, result in models.items()})
    pages.append(stills_figure(scene, stance_and_swing(trial), "The walk: both models' bones on the markers"))
    plates = trial.force_plates
    if plates is not None:
        fig = Figure(figsize=(8.27, 9))
        weight = trial.subject["Bodymass"] * STANDARD_GRAVITY if trial.subject is not None and trial.subject.get("Bodymass") else 1.0
        t = np.arange(plates.n_samples) / plates.rate + (trial.first_frame - 1) / trial.rate
        for k, label in enumerate(("anterior-posterior (lab x)", "medio-lateral (lab y)", "vertical")):
            ax = fig.add_subplot(3, 1, k + 1)
            ax.plot(t, plates.force[..., k] / weight, lw=0.8)
            ax.set_ylabel(f"GRF {label}\n({'BW' if weight != 1.0 else 'N'})", fontsize=8)
        ax.set_xlabel("time (s)")
        fig.subplots_adjust(hspace=0.35)
        pages.append(fig)
        if pig.kinetics is not None:
            kinetics = pig.kinetics.kinetics
            pages.append(kinetics_figure(trial.time, kinetics.vicon_outputs(), trial.outputs,
                                         "Joint kinetics (Plug-in-Gait model, MobileBody inverse dynamics)"))
    if opensim is not None:
        pages.extend(opensim_figures(pig, mobilebody, spans, *opensim))
    if static_optimisation is not None:
        pages.append(static_optimisation_figure(static_optimisation))
    out = Path(out)
    with atomic_output(out) as temporary:
        with PdfPages(temporary, metadata={"Title": "MobileBody trial report", "CreationDate": None}) as pdf:
            for fig in pages:
                pdf.savefig(fig)
    return out, len(pages)
