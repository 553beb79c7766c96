"""The paper's studies: knee angles over the gait cycle (Fig. 18) and tibia fluctuation (Figs. 19–20).

Both run on cases — a motion trial with its calibrated Plug-in-Gait parameters, its static trial, and (synthetic
subjects) the truth — and compare Plug-in-Gait with the MobileBody model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import datasets
from ..io import read_c3d, read_subject
from ..kinematics import PigParameters, calibrate, plug_in_gait
from ..kinematics.footup import TIBIA_DEVICE_MARKERS, device_frame, footup
from ..kinematics.frames import to_local
from ..kinematics.pig import crosstalk_thigh_rotation
from ..preprocess.gait import cycles, gait_events, normalise
from ..report.trial_report import cycle_panel
from ..synthetic import generate
from . import StudyResult

__all__ = ["Case", "bundled_cases", "synthetic_cases", "knee_angle_study", "tibia_fluctuation_study",
           "device_frame", "fluctuation"]

COMPONENTS = ("flexion", "ab/adduction (varus +)", "internal rotation")
FLUCTUATION_MARKERS = TIBIA_DEVICE_MARKERS + ("ANK", "MMA", "KNE", "KNM")


@dataclass
class Case:
    name: str
    motion: object
    static: object
    parameters: PigParameters
    truth: dict | None = None
    results: dict = field(default_factory=dict)

    def models(self) -> dict:
        if not self.results:
            self.results["Plug-in-Gait"] = plug_in_gait(self.motion, self.parameters)
            self.results["MobileBody"] = footup(self.motion, self.parameters, static=self.static)
        return self.results


def synthetic_cases(seeds=(0, 1, 2), strides: int = 6) -> list[Case]:
    out = []
    for seed in seeds:
        session = generate(seed, strides=strides)
        p = calibrate(session.static, PigParameters.from_subject(session.walk.subject))
        out.append(Case(f"synthetic {seed}", session.walk, session.static, p, session.truth))
    return out


def bundled_cases(data: Path | None = None) -> list[Case]:
    """Real Vicon walks with a static trial (or a subject file) and the Plug-in-Gait marker set."""
    data = data or datasets.data_dir()
    specs = [("btk set A", "btk-a-motion", "btk-a-static", None, 0.016, True),
             ("btk set B", "btk-b-motion-noff", "btk-b-static-noff", None, None, False),
             ("btk set C", "btk-c-walk", "btk-c-static", None, None, True),
             ("pycgm (stairs)", "pycgm-movement", "pycgm-static", "pycgm-vsk", None, False),
             ("c3d.org sample 09", "c3dorg-09-raw", None, "c3dorg-09-mp", None, False)]
    out = []
    for name, motion_name, static_name, subject_name, diameter, flat in specs:
        motion = read_c3d(data / datasets.BUNDLED[motion_name], force_plates=False)
        static = read_c3d(data / datasets.BUNDLED[static_name], force_plates=False) if static_name else None
        subject = read_subject(data / datasets.BUNDLED[subject_name]) if subject_name else \
            (static.subject if static is not None and static.subject else motion.subject)
        p = PigParameters.from_subject(subject, marker_diameter=diameter, flat_foot=flat)
        if static is not None:
            p = calibrate(static, p)
        out.append(Case(name, motion, static, p))
    return out


def _cycle_curves(case: Case, values: np.ndarray, side: str):
    events = gait_events(case.motion)
    spans = cycles(events, side, max_length=int(2.5 * case.motion.rate))
    return normalise(values, spans), events.source


def _plot_knee_cycles(fig, col: int, side: str, curves: dict, case_name: str) -> None:
    """One side's column of the knee figure: the three components' mean ± SD over the gait cycles, per model."""
    for k, component in enumerate(COMPONENTS):
        bands = [(name, curves[name][..., k], colour) for name, colour in
                 (("Plug-in-Gait", "tab:orange"), ("MobileBody", "tab:blue"), ("truth (bone)", "k")) if name in curves]
        cycle_panel(fig.add_subplot(3, 2, 2 * k + col + 1), bands, f"{side} knee {component} (°)",
                    f"{case_name}: {'left' if side == 'L' else 'right'} knee" if k == 0 else None)


def knee_angle_study(cases: list[Case], progress: Callable[[str], None] = lambda s: None):
    """Knee flexion, ab/adduction and rotation over the gait cycle, Plug-in-Gait vs MobileBody (vs truth)."""
    from matplotlib.figure import Figure

    # deferred: report.summary loads matplotlib
    from ..report.summary import table_figure

    result = StudyResult("knee angles")
    rows = []
    for case in cases:
        progress(f"knee angles {case.name}")
        models = case.models()
        # Plug-in-Gait with the ThighRotation that removes its knee cross-talk: a second reference for flexion
        # where the thigh wands were misplaced
        offsets = crosstalk_thigh_rotation(case.motion, case.parameters)
        corrected = plug_in_gait(case.motion, replace(case.parameters, thigh_rotation=offsets))
        fig = Figure(figsize=(8.27, 9))
        metrics = {}
        for col, side in enumerate("LR"):
            curves = {name: _cycle_curves(case, np.degrees(r.angles[side + "KneeAngles"]), side)[0]
                      for name, r in models.items()}
            if case.truth is not None:
                curves["truth (bone)"] = _cycle_curves(case, np.degrees(case.truth[f"angle_{side}KneeAngles"]),
                                                       side)[0]
            _plot_knee_cycles(fig, col, side, curves, case.name)
            for name, r in models.items():
                a = np.degrees(r.angles[side + "KneeAngles"])
                entry = metrics.setdefault(name, {})
                cycles_ = curves[name]
                ranges = np.nanmean(np.nanmax(cycles_, axis=1) - np.nanmin(cycles_, axis=1), axis=0) \
                    if cycles_.shape[0] else np.full(3, np.nan)
                entry[side + "_cycle_range_deg"] = [round(float(v), 3) for v in ranges]
                if case.truth is not None:
                    error = a - np.degrees(case.truth[f"angle_{side}KneeAngles"])
                    entry[side + "_rms_error_deg"] = [round(float(v), 3) for v in np.sqrt(np.nanmean(error ** 2, axis=0))]
            if case.truth is not None:
                # the constant baseline: what outputting the truth's mean scores, its own spread
                spread = np.nanstd(np.degrees(case.truth[f"angle_{side}KneeAngles"]), axis=0)
                metrics.setdefault("constant", {})[side + "_rms_error_deg"] = [round(float(v), 3) for v in spread]
            diff = np.degrees(models["MobileBody"].angles[side + "KneeAngles"] - models["Plug-in-Gait"].angles[side + "KneeAngles"])
            metrics.setdefault("difference", {})[side + "_flexion_rms_deg"] = round(float(np.sqrt(np.nanmean(diff[:, 0] ** 2))), 3)
            to_corrected = np.degrees(models["MobileBody"].angles[side + "KneeAngles"][:, 0]
                                      - corrected.angles[side + "KneeAngles"][:, 0])
            metrics["difference"][side + "_flexion_rms_vs_crosstalk_corrected_deg"] = \
                round(float(np.sqrt(np.nanmean(to_corrected ** 2))), 3)
            metrics["difference"][side + "_crosstalk_thigh_rotation_deg"] = round(float(np.degrees(offsets[col])), 2)
        fig.subplots_adjust(hspace=0.35, wspace=0.3)
        result.figures[f"knee_{case.name.replace(' ', '_').replace('.', '').replace('(', '').replace(')', '')}"] = fig
        result.metrics[case.name] = metrics
        for side in "LR":
            pig, mb = metrics["Plug-in-Gait"], metrics["MobileBody"]
            if case.truth is not None:
                cells = [" / ".join(f"{v:.1f}" for v in entry[side + "_rms_error_deg"])
                         for entry in (pig, mb, metrics["constant"])]
            else:
                cells = ["range " + " / ".join(f"{v:.1f}" for v in pig[side + "_cycle_range_deg"]),
                         "range " + " / ".join(f"{v:.1f}" for v in mb[side + "_cycle_range_deg"]), "–"]
            d = metrics["difference"]
            rows.append([case.name, side] + cells + [f"{d[side + '_flexion_rms_deg']:.2f}",
                                                     f"{d[side + '_flexion_rms_vs_crosstalk_corrected_deg']:.2f} "
                                                     f"({d[side + '_crosstalk_thigh_rotation_deg']:+.0f}°)"])
    result.figures = {"knee_angle_table": table_figure(
        "Knee angles: Plug-in-Gait vs MobileBody (flexion / ab-adduction / rotation, deg)",
        ["case", "side", "Plug-in-Gait", "MobileBody", "constant", "flexion diff", "vs PiG corrected"], rows,
        ["Synthetic: RMS error against the bone truth; constant: the truth's own SD (what a constant output "
         "scores). Real trials (no truth): mean within-cycle range — spurious ab/adduction and rotation show as "
         "large ranges.", "Curves: mean ± SD over gait cycles (events from the C3D,"
         " else Zeni's marker method).", "Flexion differences are RMS; 'PiG corrected': Plug-in-Gait with the "
         "ThighRotation (in brackets) that minimises its knee ab/adduction variance (cross-talk, Rivest 2005)."],
        widths=[0.15, 0.04, 0.2, 0.2, 0.16, 0.09, 0.16]), **result.figures}
    synthetic = [m for c, m in zip(cases, (result.metrics[c.name] for c in cases)) if c.truth is not None]
    if synthetic:
        pig = np.mean([m["Plug-in-Gait"][s + "_rms_error_deg"] for m in synthetic for s in "LR"], axis=0)
        mb = np.mean([m["MobileBody"][s + "_rms_error_deg"] for m in synthetic for s in "LR"], axis=0)
        result.metrics["synthetic_mean_rms_error_deg"] = {"Plug-in-Gait": [round(float(v), 3) for v in pig],
                                                          "MobileBody": [round(float(v), 3) for v in mb]}
        result.headline.append("knee study (synthetic), RMS error flex/add/rot: PiG " +
                               " / ".join(f"{v:.1f}" for v in pig) + "°, MobileBody " +
                               " / ".join(f"{v:.1f}" for v in mb) + "°")
    return result


def fluctuation(R: np.ndarray, origin: np.ndarray, marker: np.ndarray) -> float:
    """Average position fluctuation of a marker in a moving frame: mean distance from its mean local position (m)."""
    local = to_local(R, origin, marker)
    ok = np.isfinite(local).all(axis=1)
    if ok.sum() < 2:
        return float("nan")
    return float(np.mean(np.linalg.norm(local[ok] - local[ok].mean(axis=0), axis=1)))


def tibia_fluctuation_study(cases: list[Case], progress: Callable[[str], None] = lambda s: None):
    """Fluctuation of tibia-related markers in the device, Plug-in-Gait and MobileBody tibia frames (and the bone)."""
    from matplotlib.figure import Figure

    # deferred: report.summary loads matplotlib
    from ..report.summary import table_figure

    result = StudyResult("tibia fluctuation")
    rows = []
    for case in cases:
        progress(f"tibia {case.name}")
        models = case.models()
        trial = case.motion
        fig = Figure(figsize=(8.27, 5.5))
        for col, side in enumerate("LR"):
            frames = {"Plug-in-Gait tibia": (models["Plug-in-Gait"].frames[f"{side} tibia"],
                                             models["Plug-in-Gait"].joint_centres[side + "AJC"]),
                      "MobileBody tibia": (models["MobileBody"].frames[f"{side} tibia"],
                                           models["MobileBody"].joint_centres[side + "AJC"])}
            device = [side + n for n in TIBIA_DEVICE_MARKERS]
            if all(n in trial.labels for n in device):
                t1, t2, t3 = (trial.marker(n) for n in device)
                frames = {"device": (device_frame(t1, t2, t3), t1), **frames}
            if case.truth is not None:
                frames["bone (truth)"] = (case.truth[f"R_tibia_{side}"], case.truth[side + "AJC"])
            markers = [n for n in FLUCTUATION_MARKERS if side + n in trial.labels
                       and np.isfinite(trial.markers[:, trial.labels.index(side + n), 0]).any()]
            values = {f: [1000 * fluctuation(R, o, trial.marker(side + n)) for n in markers]
                      for f, (R, o) in frames.items()}
            ax = fig.add_subplot(1, 2, col + 1)
            width = 0.8 / max(len(values), 1)
            for i, (f, v) in enumerate(values.items()):
                ax.bar(np.arange(len(markers)) + i * width, v, width, label=f)
            ax.set_xticks(np.arange(len(markers)) + width * (len(values) - 1) / 2, [side + n for n in markers],
                          fontsize=7, rotation=45)
            ax.set_ylabel("average fluctuation (mm)")
            ax.set_title(f"{case.name}: {'left' if side == 'L' else 'right'} tibia", fontsize=9)
            ax.legend(fontsize=6)
            result.metrics.setdefault(case.name, {})[side] = {f: dict(zip(markers, np.round(v, 3).tolist()))
                                                              for f, v in values.items()}
            for f, v in values.items():
                rows.append([case.name, side, f, f"{np.nanmean(v):.2f}", ", ".join(f"{x:.1f}" for x in v)])
        fig.subplots_adjust(bottom=0.2, wspace=0.3)
        result.figures[f"tibia_{case.name.replace(' ', '_').replace('.', '').replace('(', '').replace(')', '')}"] = fig
    result.figures = {"tibia_fluctuation_table": table_figure(
        "Tibia fluctuation: mean marker fluctuation in each tibia frame (mm)",
        ["case", "side", "frame", "mean", "per marker (TIBM1 TIBM2 TIBM3 ANK MMA KNE KNM as present)"], rows,
        ["Lower = the frame moves more like the markers near the bone; the device markers sit on a rigid bow "
         "on the tibial crest."], widths=[0.18, 0.06, 0.2, 0.08, 0.44]), **result.figures}
    # all cases, and the synthetic ones alone: only those carry the device and the bone truth, and on the real
    # trials the markers measured are ANK (which builds both models' tibia) and KNE (a femur marker)
    for key, chosen in (("mean_fluctuation_mm", cases),
                        ("synthetic_mean_fluctuation_mm", [c for c in cases if c.truth is not None])):
        means = {}
        for case in chosen:
            for side in "LR":
                for f, v in result.metrics[case.name][side].items():
                    means.setdefault(f, []).append(np.nanmean(list(v.values())))
        if means:
            result.metrics[key] = {f: round(float(np.nanmean(v)), 3) for f, v in means.items()}
    result.headline.append("tibia fluctuation (mean mm): " + ", ".join(
        f"{f} {v:.1f}" for f, v in result.metrics["mean_fluctuation_mm"].items()))
    return result
