"""A patient visit's report from a batch run: the GPS variables over the normative band, the GPS/MAP bar chart and
the spatio-temporal table; written per session as ``OUT/<session>/session_report.pdf``.

A report is rewritten only when its session's trials changed (the session key is kept beside it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io._atomic import atomic_output
from ..io.normative import read_normative
from ..kinematics.scores import GPS_VARIABLES
from ..pipeline.batch import BatchResult, SessionScores, TrialOutcome
from ..preprocess.gait import SpatioTemporal, mean_sd

__all__ = ["session_report", "session_reports"]

_SIDE_COLOUR = {"L": "tab:red", "R": "tab:green"}
_KEY_FILE = ".session_report.key"


def _fmt(value: float, digits: int = 2) -> str:
    return f"{value:.{digits}f}" if value is not None and np.isfinite(value) else "–"


def _curves_figure(members: list[TrialOutcome], normative, title: str):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.27, 11.69))
    fig.suptitle(title, fontsize=12, weight="bold")
    x = np.linspace(0, 100, 101)
    for k, (name, angle, component) in enumerate(GPS_VARIABLES):
        ax = fig.add_subplot(5, 2, k + 1)
        mean, sd = (np.degrees(v) for v in normative.variable(angle, component))
        ax.fill_between(x, mean - sd, mean + sd, color="0.8", label="normative ± SD")
        ax.plot(x, mean, color="0.5", lw=0.8)
        for side in "LR":
            curves = [np.asarray(o.gps_curves[side], float).reshape(-1, 101, 9) for o in members]
            stacked = np.concatenate(curves)[..., k] if curves else np.zeros((0, 101))
            if stacked.shape[0] == 0:
                continue
            m, s = mean_sd(stacked)
            ax.plot(x, m, color=_SIDE_COLOUR[side], lw=1.1, label=f"{side} ({stacked.shape[0]} cycles)")
            ax.fill_between(x, m - s, m + s, color=_SIDE_COLOUR[side], alpha=0.15)
        ax.set_title(name, fontsize=8)
        ax.tick_params(labelsize=6)
        ax.set_ylabel("deg", fontsize=6)
        if k == 0:
            ax.legend(fontsize=5, loc="best")
    fig.axes[-1].set_xlabel("gait cycle (%)", fontsize=7)
    fig.subplots_adjust(hspace=0.6, wspace=0.25, top=0.93, bottom=0.05)
    return fig


def _map_figure(scores: SessionScores, title: str):
    from matplotlib.figure import Figure

    values = {(side, name): value for side, name, value in scores.rows}
    names = [n for n, _, _ in GPS_VARIABLES] + ["GPS"]
    fig = Figure(figsize=(8.27, 5.5))
    ax = fig.add_subplot(1, 1, 1)
    position = np.arange(len(names))
    for offset, side in ((-0.2, "L"), (0.2, "R")):
        ax.bar(position + offset, [values.get((side, n), np.nan) for n in names], 0.4, color=_SIDE_COLOUR[side],
               label={"L": "left", "R": "right"}[side])
    overall = values.get(("both", "GPS"), np.nan)
    ax.axhline(overall, color="k", lw=0.8, ls="--", label=f"overall GPS {_fmt(overall, 1)}°")
    ax.set_xticks(position, names, rotation=40, ha="right", fontsize=7)
    ax.set_ylabel("GVS / GPS (deg)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)
    fig.subplots_adjust(bottom=0.3)
    return fig


def session_report(scores: SessionScores, members: list[TrialOutcome], normative_path: Path, out: Path) -> Path:
    """Write one session's PDF (curves, MAP, spatio-temporal table)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_pdf import PdfPages

    # deferred: report.summary loads matplotlib
    from .summary import table_figure, title_figure

    normative = read_normative(normative_path)
    values = {(side, name): value for side, name, value in scores.rows}
    cycles = {s: sum(o.cycles.get(s, 0) for o in members) for s in "LR"}
    lines = [f"subject   {scores.subject_name}", f"session   {scores.session}",
             f"trials    {len(members)}: " + ", ".join(Path(o.motion).name for o in members),
             f"cycles    {cycles['L']} left, {cycles['R']} right", f"model     {members[0].model}",
             f"normative {normative.name}", "",
             f"GPS overall {_fmt(values.get(('both', 'GPS')))}°   left {_fmt(values.get(('L', 'GPS')))}°   "
             f"right {_fmt(values.get(('R', 'GPS')))}°",
             "GPS and MAP as Baker et al. 2009 define them: GVS = RMS over 51 points of a variable's difference "
             "to the normative mean, each side's MAP the mean GVS over its cycles, GPS = RMS of the MAP values "
             "(pelvis once, from the left, in the overall GPS)."]
    pages = [title_figure("MobileBody session report", lines),
             _curves_figure(members, normative, f"{scores.subject_name} · {scores.session}: the GPS variables"),
             _map_figure(scores, "Movement Analysis Profile (session's cycles pooled)")]
    header = ["trial", "side"] + [f"{n.replace('_', ' ')} ({u})" for n, u in SpatioTemporal.FIELDS]
    rows = []
    for o in members:
        for side in "LR":
            rows.append([Path(o.motion).name[:24], side] + [_fmt(v, 2) for _, v, _ in o.spatiotemporal[side]])
    widths = [0.2, 0.05] + [0.09] * len(SpatioTemporal.FIELDS)
    pages.append(table_figure("Spatio-temporal parameters", header, rows,
                              ["cadence in steps per minute; stride and step lengths from the heel markers at foot "
                               "strike; stance and double support in % of the gait cycle"], widths))
    with atomic_output(out) as temporary:
        with PdfPages(temporary, metadata={"Title": f"MobileBody session report {scores.session}",
                                           "CreationDate": None}) as pdf:
            for fig in pages:
                pdf.savefig(fig)
    return out


def session_reports(result: BatchResult, normative_path: Path) -> list[Path]:
    """Every session's report of a batch run; a session whose trials did not change keeps its report."""
    written = []
    by_motion = {o.motion: o for o in result.outcomes}
    for scores in result.sessions:
        folder = result.out / scores.session
        out, key_file = folder / "session_report.pdf", folder / _KEY_FILE
        if out.is_file() and key_file.is_file() and key_file.read_text().strip() == scores.key:
            continue
        folder.mkdir(parents=True, exist_ok=True)
        session_report(scores, [by_motion[m] for m in scores.trials], normative_path, out)
        with atomic_output(key_file) as temporary:
            temporary.write_text(scores.key + "\n")
        written.append(out)
    return written
