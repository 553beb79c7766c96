"""The scripted validation run: every bundled trial through every study that exists, into PDF/PNG reports.

Studies so far:

* **data summary** — for every bundled marker trial: frames, rate, marker presence and gaps, force-plate peaks
  (in body weights when the subject's mass is known), events; for static trials on force plates, the quiet-
  standing check (mean total vertical force / body weight).
* **Plug-in-Gait vs Vicon** — our PiG against the Nexus outputs of the bundled Vicon trials (angles, bones).
* **synthetic: Plug-in-Gait vs truth** — knee/hip/ankle errors of PiG on seeded synthetic subjects.
* **knee angles** (paper Fig. 18) — flexion, ab/adduction, rotation over the gait cycle, PiG vs MobileBody (vs truth).
* **tibia fluctuation** (paper Figs. 19–20) — marker fluctuation in the device, PiG and MobileBody tibia frames.
* **inverse dynamics** — PiG kinetics against Nexus's moments and powers over stance (btk sets A, B), the
  24-DOF model's eq. 24 torques against the Newton–Euler pass, joint moments against synthetic truth.
* **foot contact** — the two-segment elastic foot identified by eq. 25 on btk set A (Fig. 9).
* **MRI fusion** — landmarks on real segmented bones (STAPLE ICL-MRI, OpenSim femur) against their references,
  on the synthetic MRI phantom against truth, and the fused MobileBody model against the plain one.
* **preprocessing** — Kalman/RTS smoothing (σ estimated and fixed) against Butterworth with Winter's cut-off
  and central differences, on seeded gait-like signals with known derivatives; noise levels of raw trials.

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

from .. import __version__, datasets
from ..constants import STANDARD_GRAVITY
from ..io import read_trial
from ..io._atomic import atomic_output
from ..preprocess import DEFAULT_MEASUREMENT_NOISE, butterworth_smooth, smooth
from ..threads import ENVIRONMENT_VARIABLE as THREADS_VARIABLE

__all__ = ["run_validation", "ValidationResult", "Study", "StudyResult", "data_summary", "trial_metrics"]



@dataclass
class StudyResult:
    """Figures (title -> matplotlib Figure) and metrics (JSON-serialisable) of one study."""

    name: str
    figures: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    headline: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Study:
    """A study of the report: its name, what runs it, and its expected share of the run time (seconds alone on
    this kind of machine; used only to start the longest first when studies run in worker processes)."""

    name: str
    run: Callable[[Path, Callable[[str], None]], StudyResult]
    cost: float = 1.0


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
            out["peak_vertical_force_bw"] = [round(v / (mass * STANDARD_GRAVITY), 4) for v in peaks]
            total = plates.vertical_force.sum(axis=1)
            out["mean_total_vertical_force_bw"] = round(float(np.mean(total)) / (mass * STANDARD_GRAVITY), 4)
    return out


def data_summary(data: Path, progress: Callable[[str], None]) -> StudyResult:
    """Data summary of every bundled marker trial (C3D and TRC)."""
    # deferred: report.summary loads matplotlib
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
    notes = ["Quiet standing on the plates (mean total vertical force / body weight): "
             + ", ".join(f"{n} {v:.3f}" for n, v in standing.items())] if standing else []
    notes.append("Presence: mean over measured markers of the fraction of frames with data. Peak vertical force "
                 "per plate, in body weights where the file gives the mass.")
    result.figures = {"data_summary_table": table_figure(
        "Bundled trials", ["trial", "Hz", "frames", "markers", "present %", "gaps", "plates", "peak Fz", "events"],
        rows, notes, widths=[0.17, 0.05, 0.07, 0.08, 0.09, 0.06, 0.07, 0.34, 0.07]), **result.figures}
    result.headline = [f"bundled trials summarised: {len(names)}"] + [
        f"quiet standing {n}: {v:.3f} BW" for n, v in standing.items()]
    return result


def gait_like_signals(n_series: int, T: int, rate: float, seed: int):
    """Seeded gait-like test trajectories with known derivatives: progression plus 8 stride harmonics (m)."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / rate
    p, v, a = (np.zeros((T, n_series)) for _ in range(3))
    for j in range(n_series):
        stride, speed = rng.uniform(0.8, 1.1), rng.uniform(-1.3, 1.3)
        p[:, j] += speed * t
        v[:, j] += speed
        for h in range(1, 9):
            amplitude, phase, w = 0.06 / h ** 2.5, rng.uniform(0, 2 * np.pi), 2 * np.pi * h * stride
            p[:, j] += amplitude * np.sin(w * t + phase)
            v[:, j] += amplitude * w * np.cos(w * t + phase)
            a[:, j] -= amplitude * w * w * np.sin(w * t + phase)
    return p, v, a


def _smoother_comparison(result: StudyResult, progress: Callable[[str], None]) -> None:
    """Issue 29's comparison on a small seeded set (the full table is ``bench/bench_smoothing_accuracy.py``):
    seeds 100-101, one lab subject, scored on three markers spread over each set (the GCV spline fits one
    series at a time)."""
    # deferred: report.summary loads matplotlib
    from ..report.summary import table_figure

    # deferred: the synthetic lab is loaded only by the studies that generate subjects
    from .smoothing_accuracy import compare

    progress("smoothers on known accelerations")
    scores = compare(range(100, 102), lab_subjects=1, scored_markers=3)
    result.metrics["smoother_comparison"] = [
        {"signal": s.signal, "method": s.method, "acceleration_error": round(s.error, 4),
         "coverage": None if np.isnan(s.coverage) else round(s.coverage, 3)} for s in scores]
    rows = [[s.signal, s.method, f"{100 * s.error:.1f}", "" if np.isnan(s.coverage) else f"{100 * s.coverage:.0f}"]
            for s in scores]
    result.figures["preprocessing_smoothers_table"] = table_figure(
        "Smoothers on known accelerations (issue 29)", ["signal", "method", "acc. error %", "±1σ covers %"], rows,
        ["Acceleration RMS error relative to the true acceleration's RMS; seeds 100-101, one lab subject, three "
         "markers per set scored. The truth-chosen Butterworth cut-off is the best a fixed low-pass can do."],
        widths=[0.3, 0.42, 0.12, 0.12])


def preprocessing(data: Path, progress: Callable[[str], None]) -> StudyResult:
    """Kalman/RTS smoothing against Butterworth + central differences on known truth, and noise levels of
    the bundled raw trials."""
    from matplotlib.figure import Figure

    # deferred: report.summary loads matplotlib
    from ..report.summary import table_figure

    result = StudyResult("preprocessing")
    rate, T = 100.0, 1000
    rows, errors = [], {}
    for noise in (0.5e-3, 1.0e-3):
        for gaps in (False, True):
            progress(f"smoothing {noise * 1e3:g} mm{' gaps' if gaps else ''}")
            p, v, a = gait_like_signals(30, T, rate, seed=5)
            x = p + np.random.default_rng(6).normal(scale=noise, size=p.shape)
            if gaps:
                x[300:315, ::3] = np.nan
                x[600:604, 1::3] = np.nan
            inner = slice(20, -20)
            rms = lambda est, truth: float(np.sqrt(np.nanmean((est[inner] - truth[inner]) ** 2)))  # noqa: E731
            scale_a, scale_v = np.sqrt(np.mean(a ** 2)), np.sqrt(np.mean(v ** 2))
            methods = {"Kalman/RTS, σ estimated": smooth(x.reshape(T, 10, 3), rate),
                       "Kalman/RTS, σ = 0.7 mm": smooth(x.reshape(T, 10, 3), rate,
                                                        measurement_noise=DEFAULT_MEASUREMENT_NOISE)}
            key = f"{noise * 1e3:g} mm noise{', gaps' if gaps else ''}"
            errors[key] = {}
            for name, res in methods.items():
                errors[key][name] = (rms(res.acceleration.reshape(T, -1), a) / scale_a,
                                     rms(res.velocity.reshape(T, -1), v) / scale_v)
            butter = butterworth_smooth(x, rate)
            errors[key]["Butterworth (Winter fc) + central differences"] = (
                rms(butter.acceleration, a) / scale_a, rms(butter.velocity, v) / scale_v)
            for name, (acc, vel) in errors[key].items():
                rows.append([key, name, f"{100 * acc:.1f}", f"{100 * vel:.2f}"])
    result.metrics["synthetic_relative_rms_error"] = {
        k: {name: {"acceleration": round(acc, 4), "velocity": round(vel, 5)} for name, (acc, vel) in d.items()}
        for k, d in errors.items()}

    fig = Figure(figsize=(8.27, 5.5))
    ax = fig.add_subplot(111)
    names = list(next(iter(errors.values())))
    width = 0.8 / len(names)
    for i, name in enumerate(names):
        ax.bar(np.arange(len(errors)) + i * width, [100 * errors[k][name][0] for k in errors], width, label=name)
    ax.set_xticks(np.arange(len(errors)) + width * (len(names) - 1) / 2, list(errors), fontsize=8)
    ax.set_ylabel("acceleration RMS error (% of signal RMS)")
    ax.set_title("Differentiation accuracy on gait-like signals with known derivatives (30 series, 100 Hz)",
                 fontsize=9)
    ax.legend(fontsize=7)
    result.figures["preprocessing_accuracy"] = fig
    _smoother_comparison(result, progress)

    noise_rows = []
    for name in ("c3dorg-09-raw", "c3dorg-03-raw", "qualisys-walk", "ist-gait", "opensim-walk", "btk-c-walk"):
        progress(f"noise {name}")
        trial = read_trial(data / datasets.BUNDLED[name])
        measured = [trial.labels.index(n) for n in trial.measured_labels]
        markers = trial.markers[:, measured]
        present = np.isfinite(markers[..., 0]).sum(axis=0) > 50
        res = smooth(markers[:, present], trial.rate)
        sigma = float(np.median(res.measurement_noise)) * 1e3
        cutoff = float(np.median(res.cutoff))
        result.metrics.setdefault("trial_noise", {})[name] = {"median_sigma_mm": round(sigma, 3),
                                                              "median_cutoff_hz": round(cutoff, 2),
                                                              "markers": int(present.sum()),
                                                              "noise_slope": round(float(res.noise_slope), 2),
                                                              "bridged_gaps": len(res.bridged_gaps)}
        noise_rows.append([name, f"{trial.rate:g}", str(int(present.sum())), f"{sigma:.3f}", f"{cutoff:.1f}",
                           str(len(res.bridged_gaps))])
    result.figures["preprocessing_table"] = table_figure(
        "Preprocessing: Kalman/RTS smoothing", ["case", "method", "acc. error %", "vel. error %"], rows,
        ["Relative RMS errors against the known derivatives (first/last 0.2 s excluded).",
         "Noise levels estimated on real trials (median over markers): "
         + "; ".join(f"{r[0]} {r[3]} mm, fc {r[4]} Hz" for r in noise_rows)],
        widths=[0.22, 0.44, 0.15, 0.15])
    best = {k: min(d, key=lambda name: d[name][0]) for k, d in errors.items()}
    result.headline = [f"acceleration error, 1 mm noise: Kalman {100 * errors['1 mm noise']['Kalman/RTS, σ estimated'][0]:.1f} %"
                       f" vs Butterworth {100 * errors['1 mm noise']['Butterworth (Winter fc) + central differences'][0]:.1f} %",
                       "best method per case: " + ", ".join(f"{k}: {v.split(',')[0]}" for k, v in best.items())]
    return result


def _pig_vs_vicon(data: Path, progress: Callable[[str], None]) -> StudyResult:
    # deferred: validation.pig_study imports this module
    from .pig_study import pig_vs_vicon

    return pig_vs_vicon(data, progress)


def _synthetic(data: Path, progress: Callable[[str], None]) -> StudyResult:
    # deferred: validation.synthetic_study imports this module
    from .synthetic_study import pig_vs_truth

    return pig_vs_truth(data, progress)


_CASES: dict = {}


def _study_cases(data: Path):
    """Synthetic subjects and bundled real walks shared by the knee-angle and tibia studies (built once)."""
    if data not in _CASES:
        # deferred: validation.studies imports this module
        from .studies import bundled_cases, synthetic_cases

        _CASES.clear()
        _CASES[data] = synthetic_cases((0, 1, 2)) + bundled_cases(data)
    return _CASES[data]


def _knee(data: Path, progress: Callable[[str], None]) -> StudyResult:
    # deferred: validation.studies imports this module
    from .studies import knee_angle_study

    return knee_angle_study(_study_cases(data), progress)


def _tibia(data: Path, progress: Callable[[str], None]) -> StudyResult:
    # deferred: validation.studies imports this module
    from .studies import tibia_fluctuation_study

    result = tibia_fluctuation_study(_study_cases(data), progress)
    _CASES.clear()
    return result


def _kinetics(data: Path, progress: Callable[[str], None]) -> StudyResult:
    # deferred: validation.kinetics_study imports this module
    from .kinetics_study import inverse_dynamics_study

    return inverse_dynamics_study(data, progress)


def _foot(data: Path, progress: Callable[[str], None]) -> StudyResult:
    # deferred: validation.foot_study imports this module
    from .foot_study import foot_study

    return foot_study(data, progress)


def _mri(data: Path, progress: Callable[[str], None]) -> StudyResult:
    # deferred: validation.mri_study imports this module (and mri loads cv2)
    from .mri_study import mri_fusion_study

    return mri_fusion_study(data, progress)


def _opensim(data: Path, progress: Callable[[str], None]) -> StudyResult:
    # deferred: validation.opensim_study imports this module
    from .opensim_study import opensim_study

    return opensim_study(data, progress)


def _muscles(data: Path, progress: Callable[[str], None]) -> StudyResult:
    # deferred: validation.muscle_study imports this module
    from .muscle_study import muscle_study

    return muscle_study(data, progress)


STUDIES: tuple[Study, ...] = (Study("data summary", data_summary, 3.2), Study("preprocessing", preprocessing, 18.0),
                              Study("Plug-in-Gait vs Vicon", _pig_vs_vicon, 0.4),
                              Study("synthetic: Plug-in-Gait vs truth", _synthetic, 1.0),
                              Study("knee angles", _knee, 2.0), Study("tibia fluctuation", _tibia, 0.5),
                              Study("inverse dynamics", _kinetics, 0.8), Study("foot contact", _foot, 10.0),
                              Study("MRI fusion", _mri, 70.0), Study("OpenSim", _opensim, 27.0),
                              Study("muscles", _muscles, 1.8))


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


def _quiet(label: str) -> None:
    """The progress callback of a study run in a worker process (the parent counts finished studies)."""


def _write_pngs(figures, out: Path) -> list[Path]:
    """One PNG per ``(name, figure)`` in ``out``."""
    pngs = []
    for name, fig in figures:
        png = out / f"{name}.png"
        with atomic_output(png) as temporary:
            fig.savefig(temporary, dpi=110, format="png")
        pngs.append(png)
    return pngs


def _run_study(study: Study, data: Path, out: Path) -> StudyResult:
    """A study in a worker process, which also draws its PNGs (the parent draws the one PDF)."""
    result = study.run(data, _quiet)
    _write_pngs(result.figures.items(), out)
    return result


#: the thread-count variables of the BLAS libraries NumPy and SciPy may load
#: the BLAS libraries' thread settings and the filters' own (:mod:`mobilebody.threads`)
_BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", THREADS_VARIABLE)


def _run_studies(studies: tuple[Study, ...], data: Path, out: Path, bar, jobs: int) -> tuple[list[StudyResult], bool]:
    """The studies' results in their order: in this process, or ``jobs`` worker processes (longest first, each
    drawing its own PNGs into ``out``); and whether the PNGs are drawn."""
    if jobs <= 1 or len(studies) <= 1:
        return [study.run(data, bar) for study in studies], False
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor, as_completed

    out.mkdir(parents=True, exist_ok=True)
    results: dict[int, StudyResult] = {}
    # fresh worker interpreters with one BLAS (and filter) thread each: ``jobs`` workers of two threads on as many
    # cores slow each other (the MRI study by 10 %, preprocessing by 40 %); the workers start as the studies are
    # submitted
    threads = {name: os.environ.get(name) for name in _BLAS_THREADS}
    os.environ.update({name: "1" for name in _BLAS_THREADS})
    try:
        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"))
        order = sorted(range(len(studies)), key=lambda k: -studies[k].cost)
        futures = {pool.submit(_run_study, studies[k], data, out): k for k in order}
    finally:
        for name, value in threads.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
    with pool:
        for future in as_completed(futures):
            k = futures[future]
            results[k] = future.result()
            bar(studies[k].name)
    return [results[k] for k in range(len(studies))], True


def run_validation(out: Path | str = "reports", data: Path | str | None = None, progress: bool = True,
                   studies: tuple[Study, ...] = STUDIES, jobs: int = 1) -> ValidationResult:
    """Run every study and write ``out/validation.pdf``, one PNG per figure and ``out/summary.json``;
    ``jobs`` > 1 runs the studies in that many worker processes (the outputs are the same)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_pdf import PdfPages

    # deferred: report.summary loads matplotlib
    from ..report.summary import title_figure

    out = Path(out)
    data = Path(data) if data is not None else datasets.data_dir()
    # progress steps: one per bundled trial (data summary) and the studies' own (78 in the full run)
    n_items = (sum(1 for rel in datasets.BUNDLED.values() if rel.endswith((".c3d", ".trc"))) + 78 if jobs <= 1
               else len(studies))
    bar = _Progress(n_items, progress)
    results, drawn = _run_studies(studies, data, out, bar, jobs)
    bar.close()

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
    pngs = _write_pngs(figures[:1] if drawn else figures, out)
    pngs += [out / f"{name}.png" for name, _ in figures[1:]] if drawn else []
    metrics = {"version": __version__, "headline": headline, "studies": {r.name: r.metrics for r in results}}
    summary = out / "summary.json"
    with atomic_output(summary) as temporary:
        temporary.write_text(json.dumps(metrics, indent=2, sort_keys=False, default=_json_default) + "\n")
    return ValidationResult(pdf_path, tuple(pngs), summary, len(figures), metrics)


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
