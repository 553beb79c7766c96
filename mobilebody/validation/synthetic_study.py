"""Study: Plug-in-Gait against the known truth of seeded synthetic subjects (soft-tissue artefact scale 1)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

SEEDS = tuple(range(10))


def pig_vs_truth(data: Path, progress: Callable[[str], None]):
    from matplotlib.figure import Figure

    from ..kinematics import PigParameters, calibrate, plug_in_gait
    from ..report.summary import table_figure
    from ..synthetic import generate
    from . import StudyResult

    result = StudyResult("synthetic: Plug-in-Gait vs truth")
    rows, knee = [], []
    example = None
    for seed in SEEDS:
        progress(f"synthetic subject {seed}")
        session = generate(seed, strides=6)
        out = plug_in_gait(session.walk, calibrate(session.static, PigParameters.from_subject(session.walk.subject)))
        metrics = {}
        for joint in ("Pelvis", "Hip", "Knee", "Ankle"):
            errors = [np.degrees(out.angles[f"{s}{joint}Angles"] - session.truth[f"angle_{s}{joint}Angles"])
                      for s in "LR"]
            metrics[joint] = np.sqrt(np.mean(np.concatenate(errors) ** 2, axis=0))
        knee.append(metrics["Knee"])
        result.metrics[f"seed {seed}"] = {j: [round(float(x), 3) for x in v] for j, v in metrics.items()}
        rows.append([str(seed)] + [" / ".join(f"{x:.1f}" for x in metrics[j]) for j in ("Pelvis", "Hip", "Knee",
                                                                                       "Ankle")])
        if example is None:
            example = (session, out)
    mean = np.mean(knee, axis=0)
    result.metrics["mean_knee_rms_deg"] = [round(float(x), 3) for x in mean]
    result.figures["synthetic_pig_table"] = table_figure(
        "Synthetic subjects: Plug-in-Gait error against the bone truth (RMS, deg; flexion / ab-adduction / rotation)",
        ["seed", "pelvis", "hip", "knee", "ankle"], rows,
        [f"Mean knee RMS error over {len(SEEDS)} subjects: " + " / ".join(f"{x:.2f}" for x in mean) +
         " deg (published: flexion 2-4, ab/adduction 2-5, rotation 3-8).",
         "STA scale 1, 0.5 mm noise, landmark misplacement, true hip centres 10-25 mm from Davis, oblique ankle."],
        widths=[0.08, 0.22, 0.22, 0.22, 0.22])
    session, out = example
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
    result.headline = ["synthetic subjects, Plug-in-Gait knee RMS error vs truth: " +
                       " / ".join(f"{x:.2f}" for x in mean) + " deg"]
    return result
