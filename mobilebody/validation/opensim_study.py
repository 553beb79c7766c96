"""Study: OpenSim's IK and ID on MobileBody's export (issue 26) against our own angles and moments, on the bundled
Vicon walks with plates (btk set A, set B) and synthetic subjects, whose true moments both are also held against.

Skipped, and said so in the headline, where the optional ``opensim`` package is not installed.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import datasets
from ..pipeline import KinematicsOptions, load_session
from ..pipeline.opensim_export import export_session
from ..pipeline.opensim_tools import (
    SAGITTAL,
    compare_opensim,
    opensim_available,
    run_opensim,
    sagittal_moments,
)
from ..preprocess.gait import cycles, gait_events
from ..synthetic.lab import generate, write_session
from . import StudyResult

__all__ = ["opensim_study", "truth_errors", "CASES", "SEEDS"]

#: bundled walk, static
CASES = (("btk set A", "btk-a-motion", "btk-a-static"), ("btk set B, flat foot", "btk-b-motion-ff", "btk-b-static-ff"))
#: synthetic subjects (no choice of the export was made on them)
SEEDS = (100,)
#: the true moment's axis: joint -> (the truth's Newton–Euler name, the true frame whose −Y the coordinate turns
#: about)
TRUE_AXES = {"Hip": ("Hip", "R_pelvis"), "Knee": ("Knee", "R_femur_{side}"),
             "Ankle": ("Ankle", "R_tibia_torsioned_{side}")}


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x ** 2))) if x.size else float("nan")


def truth_errors(project, results, walk, truth) -> dict:
    """Per sagittal coordinate: stance RMS from the true moment (N·m/kg) of OpenSim's, ours and a zero output."""
    time = np.arange(walk.kinematics.trial.n_frames) / walk.kinematics.trial.rate
    ours, out = sagittal_moments(walk), {}
    for side in "LR":
        stance = project.stance[side]
        for stem, (joint, _) in SAGITTAL.items():
            name, (moment, frame) = f"{stem}_{side.lower()}", TRUE_AXES[joint]
            true = -np.einsum("ti,ti->t", truth[side + moment + "Moment"], truth[frame.format(side=side)][:, :, 1])
            true = true / project.body_mass
            theirs = np.interp(time, results.inverse_dynamics.time, results.inverse_dynamics[name + "_moment"])
            out[name] = {"opensim": _rms((theirs / project.body_mass - true)[stance]),
                         "ours": _rms((ours[name] - true)[stance]), "zero": _rms(true[stance])}
    return out


def _row(label: str, model: str, comparison, truth: dict | None) -> list[str]:
    worst_angle = max(np.degrees(comparison.angle_rms[n]) for n in comparison.moment_rms)
    cells = [label, model, f"{1000 * comparison.marker_rms:.1f} / {1000 * comparison.marker_max:.0f}",
             f"{worst_angle:.1f}", f"{max(comparison.moment_rms.values()):.3f}",
             f"{max(comparison.moment_size.values()):.2f}"]
    if truth is None:
        return cells + ["", ""]
    return cells + [f"{max(v['opensim'] for v in truth.values()):.3f}", f"{max(v['ours'] for v in truth.values()):.3f}"]


def opensim_study(data: Path, progress: Callable[[str], None]) -> StudyResult:
    # deferred: report.summary loads matplotlib
    from ..report.summary import table_figure

    # deferred: the report's figures load matplotlib
    from ..report.trial_report import opensim_figures

    result = StudyResult("OpenSim")
    if not opensim_available():
        result.headline = ["OpenSim export: the opensim package is not installed; OpenSim's IK and ID not run"]
        return result
    rows, figure_case, figure_walks = [], None, {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cases = [(label, (data / datasets.BUNDLED[m], data / datasets.BUNDLED[s]), None) for label, m, s in CASES]
        for seed in SEEDS:
            paths = write_session(generate(seed, strides=3), tmp / f"synthetic-{seed}")
            cases.append((f"synthetic {seed}", (paths["walk"], paths["static"]), dict(np.load(paths["truth"]))))
        for label, paths, truth in cases:
            session = load_session(*paths)
            walks = {}
            for model in ("pig", "mobilebody"):
                progress(f"OpenSim {label} {model}")
                folder = tmp / f"{label}-{model}".replace(" ", "_").replace(",", "")
                project, walk = export_session(session, folder, KinematicsOptions(model=model))
                results = run_opensim(folder)
                comparison = compare_opensim(project, results, walk)
                errors = truth_errors(project, results, walk, truth) if truth is not None else None
                result.metrics[f"{label}, {model}"] = comparison.as_json() | {"against_truth": errors}
                rows.append(_row(label, model, comparison, errors))
                walks[model] = walk
                if figure_case is None and model == "pig":
                    figure_case = results
            if len(figure_walks) == 0:          # the first case's two models draw the IK and ID pages
                figure_walks.update(walks)
    result.figures["opensim_table"] = table_figure(
        "OpenSim's IK and ID on MobileBody's export vs ours (Gait2392 fitted to the static)",
        ["walk", "model", "IK mm", "angle °", "moment", "size", "truth: OS", "truth: ours"], rows,
        ["IK mm: IK's marker error, mean per-frame RMS / largest single error. Angle: the worst of the sagittal "
         "hip, knee and ankle angles' RMS over the walk of OpenSim's IK minus ours on the same coordinate. Moment: "
         "the worst stance RMS of OpenSim's ID minus our moment about the same axis, N·m/kg; size: the largest "
         "stance RMS of our moments, what an output of zero scores. Truth (synthetic): the worst sagittal stance "
         "RMS from the true moments of OpenSim (OS) and of ours. Issue 26: markers <= 1 cm RMS (<= 3 cm max), "
         "angles <= 5°, moments <= 0.1 N·m/kg."],
        widths=[0.17, 0.11, 0.13, 0.1, 0.12, 0.11, 0.12, 0.12])
    walk, mobilebody, results = figure_walks["pig"], figure_walks["mobilebody"], figure_case
    trial = walk.kinematics.trial
    events = gait_events(trial)
    spans = {s: cycles(events, s, max_length=int(2.5 * trial.rate)) for s in "LR"}
    for name, fig in zip(("opensim_ik", "opensim_id"),
                         opensim_figures(walk, mobilebody, spans, results.ik, results.inverse_dynamics)):
        result.figures[name] = fig
    worst_marker = max(m["marker_rms_mm"] for m in result.metrics.values())
    largest_marker = max(m["marker_max_mm"] for m in result.metrics.values())
    worst_moment = max(max(m["stance_moment_rms_Nm_per_kg"].values()) for m in result.metrics.values())
    result.headline = [f"OpenSim on our export ({len(rows)} runs): IK markers <= {worst_marker:.1f} mm RMS, "
                       f"<= {largest_marker:.0f} mm at most; stance moments <= {worst_moment:.3f} N·m/kg RMS from ours"]
    return result
