"""The scripted validation run: every bundled trial through every study that exists, into PDF/PNG reports.

Studies so far:

* **data summary** — for every bundled marker trial: frames, rate, marker presence and gaps, force-plate peaks
  (in body weights when the subject's mass is known), events; for static trials on force plates, the quiet-
  standing check (mean total vertical force / body weight).

Later studies (Plug-in-Gait vs Vicon, knee angles, tibia fluctuation, inverse dynamics, foot, MRI) add their
figures and metrics through the same :class:`Study` mechanism.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import datasets
from ..io import read_trial
from ..io._atomic import atomic_output

__all__ = ["run_validation", "ValidationResult", "Study", "StudyResult", "data_summary", "trial_metrics"]

GRAVITY = 9.81


@dataclass
class StudyResult:
    """Figures (title -> matplotlib Figure) and metrics (JSON-serialisable) of one study."""

    name: str
    figures: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    headline: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Study:
    name: str
    run: Callable[[Path, Callable[[str], None]], StudyResult]


@dataclass(frozen=True)
class ValidationResult:
    pdf: Path
    pngs: tuple[Path, ...]
    summary_json: Path
    n_pages: int
    metrics: dict


def trial_metrics(trial) -> dict:
    """Summary numbers of one trial (the data-summary metrics)."""
    presence = trial.presence()
    measured = [trial.labels.index(n) for n in trial.measured_labels]
    out = {
        "source": Path(trial.source).name,
        "rate_hz": trial.rate,
        "frames": trial.n_frames,
        "first_frame": trial.first_frame,
        "duration_s": round(trial.duration, 4),
        "markers": len(measured),
        "model_points": len(trial.labels) - len(measured),
        "model_outputs": len(trial.outputs),
        "mean_marker_presence": float(np.mean(presence[measured])) if measured else None,
        "markers_with_gaps": int(sum(0 < presence[j] < 1 for j in measured)),
        "empty_markers": int(sum(presence[j] == 0 for j in measured)),
        "gaps": int(sum(len(trial.gaps(trial.labels[j])) for j in measured if 0 < presence[j] < 1)),
        "events": len(trial.events),
    }
    mass = trial.subject.get("Bodymass") if trial.subject is not None else None
    if mass:
        out["body_mass_kg"] = mass
    plates = trial.force_plates
    if plates is not None:
        peaks = [float(np.nanmax(plates.vertical_force[:, p])) for p in range(plates.n_plates)]
        out["plates"] = plates.n_plates
        out["plate_types"] = list(plates.types)
        out["peak_vertical_force_n"] = [round(v, 2) for v in peaks]
        if mass:
            out["peak_vertical_force_bw"] = [round(v / (mass * GRAVITY), 4) for v in peaks]
            total = plates.vertical_force.sum(axis=1)
            out["mean_total_vertical_force_bw"] = round(float(np.mean(total)) / (mass * GRAVITY), 4)
    return out


def data_summary(data: Path, progress: Callable[[str], None]) -> StudyResult:
    """Data summary of every bundled marker trial (C3D and TRC)."""
    from ..report.summary import force_plate_figure, marker_figure, table_figure

    result = StudyResult("data summary")
    names = [n for n, rel in datasets.BUNDLED.items() if rel.endswith((".c3d", ".trc"))]
    rows = []
    for name in names:
        progress(name)
        trial = read_trial(data / datasets.BUNDLED[name])
        metrics = trial_metrics(trial)
        metrics["static"] = name in datasets.STATIC_TRIALS
        result.metrics[name] = metrics
        result.figures[f"{name}_markers"] = marker_figure(trial, name)
        if trial.force_plates is not None:
            result.figures[f"{name}_plates"] = force_plate_figure(trial, name)
        peak = metrics.get("peak_vertical_force_bw") or metrics.get("peak_vertical_force_n")
        unit = "BW" if "peak_vertical_force_bw" in metrics else "N"
        rows.append([name, f"{trial.rate:g}", str(trial.n_frames), str(metrics["markers"]),
                     f"{100 * (metrics['mean_marker_presence'] or 0):.1f}", str(metrics["gaps"]),
                     str(metrics.get("plates", 0)),
                     (", ".join(f"{v:.2f}" for v in peak) + f" {unit}") if peak else "-",
                     str(metrics["events"])])
    standing = {n: m["mean_total_vertical_force_bw"] for n, m in result.metrics.items()
                if m["static"] and "mean_total_vertical_force_bw" in m and m["mean_total_vertical_force_bw"] > 0.5}
    notes = [f"Quiet standing on the plates (mean total vertical force / body weight): "
             + ", ".join(f"{n} {v:.3f}" for n, v in standing.items())] if standing else []
    notes.append("Presence: mean over measured markers of the fraction of frames with data. Peak vertical force "
                 "per plate, in body weights where the file gives the mass.")
    result.figures = {"data_summary_table": table_figure(
        "Bundled trials", ["trial", "Hz", "frames", "markers", "present %", "gaps", "plates", "peak Fz", "events"],
        rows, notes, widths=[0.17, 0.05, 0.07, 0.08, 0.09, 0.06, 0.07, 0.34, 0.07]), **result.figures}
    result.headline = [f"bundled trials summarised: {len(names)}"] + [
        f"quiet standing {n}: {v:.3f} BW" for n, v in standing.items()]
    return result


STUDIES: tuple[Study, ...] = (Study("data summary", data_summary),)


class _Progress:
    """A one-line text progress bar on stderr (silent when disabled)."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.count, self.enabled = total, 0, enabled

    def __call__(self, label: str) -> None:
        self.count += 1
        if self.enabled:
            done = int(30 * self.count / max(self.total, 1))
            sys.stderr.write(f"\r[{'#' * done}{'.' * (30 - done)}] {self.count}/{self.total} {label:30.30s}")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


def run_validation(out: Path | str = "reports", data: Path | str | None = None, progress: bool = True,
                   studies: tuple[Study, ...] = STUDIES) -> ValidationResult:
    """Run every study and write ``out/validation.pdf``, one PNG per figure and ``out/summary.json``."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_pdf import PdfPages

    from ..report.summary import title_figure

    out = Path(out)
    data = Path(data) if data is not None else datasets.data_dir()
    n_items = sum(1 for rel in datasets.BUNDLED.values() if rel.endswith((".c3d", ".trc")))
    bar = _Progress(n_items, progress)
    results = [study.run(data, bar) for study in studies]
    bar.close()

    from .. import __version__

    headline = [f"MobileBody {__version__}", ""] + [line for r in results for line in r.headline]
    figures = [("title", title_figure("MobileBody validation report", headline))]
    figures += [(name, fig) for r in results for name, fig in r.figures.items()]
    out.mkdir(parents=True, exist_ok=True)
    pdf_path = out / "validation.pdf"
    with atomic_output(pdf_path) as temporary:
        with PdfPages(temporary, metadata={"Title": "MobileBody validation report", "Creator": "mobilebody",
                                           "CreationDate": None}) as pdf:
            for _, fig in figures:
                pdf.savefig(fig)
    pngs = []
    for name, fig in figures:
        png = out / f"{name}.png"
        with atomic_output(png) as temporary:
            fig.savefig(temporary, dpi=110, format="png")
        pngs.append(png)
    metrics = {"version": __version__, "studies": {r.name: r.metrics for r in results}}
    summary = out / "summary.json"
    with atomic_output(summary) as temporary:
        temporary.write_text(json.dumps(metrics, indent=2, sort_keys=False, default=_json_default) + "\n")
    return ValidationResult(pdf_path, tuple(pngs), summary, len(figures), metrics)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
