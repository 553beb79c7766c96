"""Study: Plug-in-Gait and MobileBody against the known truth of seeded synthetic subjects (STA scale 1), output
by output, beside the constant baseline (:mod:`mobilebody.validation.accuracy`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..kinematics import PigParameters, calibrate, plug_in_gait
from ..synthetic import generate
from . import StudyResult
from .accuracy import model_accuracy

#: Seeds of the report's table: none of them was used to choose a constant (those were chosen on 200-219)
SEEDS = tuple(range(10))


def pig_vs_truth(data: Path, progress: Callable[[str], None]):
    from matplotlib.figure import Figure

    # deferred: report.summary loads matplotlib
    from ..report.summary import table_figure

    result = StudyResult("synthetic: Plug-in-Gait vs truth")
    table = model_accuracy(SEEDS, strides=6, progress=progress)
    result.metrics["rms_vs_truth"] = {r.quantity: {"Plug-in-Gait": round(r.pig, 3), "MobileBody": round(r.mobilebody, 3),
                                                   "constant": None if np.isnan(r.constant) else round(r.constant, 3)}
                                      for r in table.rows}
    result.metrics["knee_secondary_sd_deg"] = {f"{component} {model}": dict(zip(("output", "error", "truth"),
                                                                                (round(v, 3) for v in values)))
                                               for (component, model), values in table.knee_spread.items()}
    result.metrics["criteria"] = [{"criterion": name, "value": round(value, 3), "bound": round(bound, 3), "met": met}
                                  for name, value, bound, met in table.criteria()]
    result.metrics["mean_knee_rms_deg"] = [round(table.row(f"Knee {c}").pig, 3)
                                           for c in ("flexion", "ab/adduction", "rotation")]
    result.metrics["mobilebody_mean_knee_rms_deg"] = [round(table.row(f"Knee {c}").mobilebody, 3)
                                                      for c in ("flexion", "ab/adduction", "rotation")]
    rows = [[r.quantity, f"{r.pig:.2f}", f"{r.mobilebody:.2f}", "–" if np.isnan(r.constant) else f"{r.constant:.2f}"]
            for r in table.rows]
    met = sum(c[3] for c in table.criteria())
    result.figures["synthetic_models_table"] = table_figure(
        f"Synthetic subjects: RMS error against the truth (means over {table.legs} legs)",
        ["output (deg; hip centre mm)", "Plug-in-Gait", "MobileBody", "constant"], rows,
        [f"Seeds {SEEDS[0]}-{SEEDS[-1]}, STA scale 1, 0.5 mm noise, landmark misplacement, thigh-foot angle 0-25°, "
         "tibial torsion, anteversion; medial markers in the static only; the tibia device on.",
         "constant: what outputting the best constant scores (the truth's own SD over the walk).",
         f"Issue 21's criteria met: {met} of {len(table.criteria())}."],
        widths=[0.46, 0.17, 0.17, 0.14])
    session = generate(SEEDS[0], strides=6)
    parameters = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
    out = plug_in_gait(session.walk, parameters)
    fig = Figure(figsize=(8.27, 9))
    for k, component in enumerate(("flexion", "adduction", "internal rotation")):
        ax = fig.add_subplot(3, 1, k + 1)
        ax.plot(session.walk.time, np.degrees(session.truth["angle_LKneeAngles"][:, k]), label="truth (bone)")
        ax.plot(session.walk.time, np.degrees(out.angles["LKneeAngles"][:, k]), label="Plug-in-Gait (skin markers)")
        ax.set_ylabel(f"L knee {component} (°)")
        if k == 0:
            ax.set_title(f"Synthetic subject {session.seed}: knee angles", fontsize=10)
            ax.legend(fontsize=7)
    ax.set_xlabel("time (s)")
    result.figures["synthetic_knee_curves"] = fig
    result.headline = ["synthetic subjects, knee RMS error vs truth (flex / add / rot): Plug-in-Gait " +
                       " / ".join(f"{x:.2f}" for x in result.metrics["mean_knee_rms_deg"]) + " deg, MobileBody " +
                       " / ".join(f"{x:.2f}" for x in result.metrics["mobilebody_mean_knee_rms_deg"]) +
                       f" deg; issue-21 criteria met {met}/{len(table.criteria())}"]
    return result
