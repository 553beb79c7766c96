"""Batch processing of a lab's archive: every walk through the pipeline, the same way, resumable, failures isolated.

``run_batch(root, out)`` discovers the sessions (:mod:`~mobilebody.pipeline.discovery`), then runs each trial in a
process pool (or on a Dask cluster) and, in the main process, stores each finished trial in ``out/archive.sqlite``
(:mod:`~mobilebody.pipeline.archive`) as it comes in.  A trial's outputs go to
``out/<session>/<trial>.<key>/`` where ``key`` is a SHA-256 of its input files' bytes, the settings and the
MobileBody version: a rerun finds the folder's ``outcome.json`` and does nothing for it, a changed subject file
changes the keys of exactly the trials that read it.  ``outcome.json`` is written last, so a folder without it
(a killed run) is recomputed.

Per trial: outputs.c3d, angles.csv (and kinetics.csv with plates) as ``mobilebody kinematics`` writes them, and
``outcome.json``: status, one-line error, warnings, timings, gait events, spatio-temporal parameters, the
cycle-normalised curves (mean ± SD) and the GVS/MAP/GPS against the normative data.
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import os
import shutil
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import MobileBodyError
from ..io._atomic import atomic_output
from ..io.normative import BUNDLED_NORMATIVE, read_normative
from ..kinematics.conventions import ANGLE_NAMES
from ..kinematics.scores import GPS_VARIABLES, gait_scores, variable_curves
from ..preprocess.gait import (
    SpatioTemporal,
    cycles,
    gait_events,
    mean_sd,
    normalise,
    spatiotemporal,
)
from ..threads import ENVIRONMENT_VARIABLE as THREADS_VARIABLE
from .archive import open_archive
from .discovery import SUBJECT_NAMES, BatchTrial, Discovery, discover
from .output import write_kinematics
from .run import KinematicsOptions, process
from .session import load_session

__all__ = ["BatchSettings", "TrialJob", "TrialOutcome", "SessionScores", "BatchResult", "input_key", "run_trial",
           "run_batch", "MANIFEST_COLUMNS"]

MANIFEST_COLUMNS = ("trial", "static", "subject", "session", "status", "reused", "error", "warnings", "seconds",
                    "outputs", "pairing", "key")
_OUTCOME = "outcome.json"
#: how long to wait for a Dask scheduler to answer, s
DASK_CONNECT_TIMEOUT = 20
_COMPONENTS = "XYZ"


@dataclass(frozen=True)
class BatchSettings:
    """How every trial is processed: the model (a folder's batch.toml may override it), the marker filter, whether
    to run inverse dynamics, and the normative data (a ``.json``/``.csv`` file; None: the bundled one)."""

    model: str = "pig"
    filter: str = "kalman"
    kinetics: bool = True
    normative: Path | None = None

    def normative_path(self) -> Path:
        return Path(self.normative) if self.normative is not None else BUNDLED_NORMATIVE


@dataclass(frozen=True)
class TrialJob:
    """One trial's work order: the trial, where its outputs go, its input key and the settings."""

    trial: BatchTrial
    out_dir: Path
    key: str
    settings: BatchSettings
    model: str


@dataclass(frozen=True)
class TrialOutcome:
    """What processing one trial gave, as stored in ``outcome.json`` and the archive (angles in degrees).

    ``status`` is ``ok``, ``failed`` (the pipeline stopped with ``error``) or ``not run`` (discovery found no
    static, or a batch.toml names an unknown model); ``reused``: taken from an earlier run's ``outcome.json``.

    ``curves[side][angle]`` is ``(mean (101, 3), sd (101, 3))``; ``gps_curves[side]`` the nine GPS variables of
    every cycle ``(cycles, 101, 9)`` (to pool a session's cycles); ``scores`` has ``map`` (side → 9 GVS),
    ``gps`` (side → value) and ``overall``; ``spatiotemporal[side]`` rows (parameter, value, unit)."""

    motion: str
    static: str | None
    subject: str | None
    subject_name: str
    session: str
    model: str
    key: str
    status: str
    error: str | None
    warnings: tuple[str, ...]
    seconds: float
    output_dir: str
    outputs: tuple[str, ...]
    pairing: str
    processed_at: str
    cycles: dict = field(default_factory=dict)
    events: tuple = ()
    spatiotemporal: dict = field(default_factory=dict)
    scores: dict = field(default_factory=dict)
    curves: dict = field(default_factory=dict)
    gps_curves: dict = field(default_factory=dict)
    reused: bool = False

    def score_rows(self) -> list[tuple[str, str, float]]:
        """(side, variable, degrees): the MAP's GVS per side, the side GPS, and ('both', 'GPS', overall)."""
        return _score_rows(self.scores) if self.scores else []

    def curve_rows(self, trial_id: int) -> list[tuple]:
        rows = []
        for side, angles in self.curves.items():
            for angle, (mean, sd) in angles.items():
                mean, sd = np.asarray(mean, float), np.asarray(sd, float)
                for k, component in enumerate(_COMPONENTS):
                    rows += [(trial_id, side, angle, component, p,
                              float(mean[p, k]) if np.isfinite(mean[p, k]) else None,
                              float(sd[p, k]) if np.isfinite(sd[p, k]) else None, self.cycles.get(side, 0))
                             for p in range(mean.shape[0])]
        return rows

    def to_json(self) -> str:
        document = asdict(self)
        document.pop("reused")
        return json.dumps(document, default=_plain) + "\n"

    @classmethod
    def from_json(cls, text: str) -> TrialOutcome:
        document = json.loads(text)
        document["warnings"] = tuple(document["warnings"])
        document["outputs"] = tuple(document["outputs"])
        document["events"] = tuple(tuple(e) for e in document["events"])
        document["gps_curves"] = {s: np.asarray(v, float).reshape(-1, 101, 9)
                                  for s, v in document["gps_curves"].items()}
        return cls(**document)


def _scores_in_degrees(scores, normative: str) -> dict:
    """A :class:`~mobilebody.kinematics.scores.GaitScores` as the outcome keeps it: MAP, GPS per side and overall
    in degrees."""
    return {"map": {s: np.degrees(scores.map[s]) for s in "LR"},
            "gps": {s: float(np.degrees(scores.gps[s])) for s in "LR"},
            "overall": float(np.degrees(scores.overall_gps)), "normative": normative}


def _score_rows(scores: dict) -> list[tuple[str, str, float]]:
    """(side, variable, degrees) of :func:`_scores_in_degrees`: each side's MAP, its GPS, ('both', 'GPS', overall)."""
    rows = [(side, name, float(value)) for side in "LR"
            for (name, _, _), value in zip(GPS_VARIABLES, scores["map"][side])]
    rows += [(side, "GPS", scores["gps"][side]) for side in "LR"]
    return rows + [("both", "GPS", scores["overall"])]


def _plain(value):
    if isinstance(value, np.ndarray):
        return np.where(np.isfinite(value), value, None).tolist() if value.dtype.kind == "f" else value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON: {type(value)}")


@dataclass(frozen=True)
class SessionScores:
    """A session's cycles of all its processed trials pooled: GVS/MAP/GPS rows (side, variable, degrees)."""

    session: str
    subject_name: str
    trials: tuple[str, ...]
    rows: tuple[tuple[str, str, float], ...]
    key: str


@dataclass(frozen=True)
class BatchResult:
    """A batch run: every trial's outcome (discovery failures included), the sessions' pooled scores, the files
    written, and what was found but not processed (statics, excluded files)."""

    root: Path
    out: Path
    outcomes: tuple[TrialOutcome, ...]
    sessions: tuple[SessionScores, ...]
    excluded: tuple[tuple[Path, str], ...]
    manifest: tuple[Path, ...]
    seconds: float

    @property
    def failed(self) -> tuple[TrialOutcome, ...]:
        return tuple(o for o in self.outcomes if o.status != "ok")

    @property
    def computed(self) -> tuple[TrialOutcome, ...]:
        """The trials processed in this run (neither reused from an earlier run nor left out by discovery)."""
        return tuple(o for o in self.outcomes if not o.reused and o.status != "not run")


def _digest(hasher, path: Path | None) -> None:
    if path is None:
        hasher.update(b"\0none\0")
        return
    hasher.update(str(path.name).encode() + b"\0")
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            hasher.update(block)


def input_key(trial: BatchTrial, settings: BatchSettings, model: str) -> str:
    """SHA-256 (16 hex digits) of the trial's input files' bytes, the settings and the MobileBody version."""
    hasher = hashlib.sha256()
    hasher.update(json.dumps({"version": __version__, "model": model, "filter": settings.filter,
                              "kinetics": settings.kinetics}, sort_keys=True).encode())
    for path in (trial.motion, trial.static, trial.subject, settings.normative_path()):
        _digest(hasher, path)
    return hasher.hexdigest()[:16]


def _subject_name(trial: BatchTrial) -> str:
    """The patient: the subject file's stem (Vicon names it after the subject), else the session's parent folder
    (a folder per patient and visit), else the session folder."""
    if trial.subject is not None and trial.subject.name.lower() not in SUBJECT_NAMES:
        return trial.subject.stem
    parts = trial.session.parts
    return parts[-2] if len(parts) >= 2 else (parts[-1] if parts else trial.motion.parent.name)


def _process(job: TrialJob) -> dict:
    """The pipeline on one trial; its outputs written into ``job.out_dir``; the outcome's numbers."""
    trial = job.trial
    normative = read_normative(job.settings.normative_path())
    session = load_session(trial.motion, trial.static, trial.subject)
    result = process(session, KinematicsOptions(model=job.model, filter=job.settings.filter),
                     kinetics=job.settings.kinetics)
    kinetics = result.kinetics.kinetics.vicon_outputs() if result.kinetics is not None else None
    inputs = [p for p in (trial.motion, trial.static, trial.subject) if p is not None]
    c3d_path, csv_path = write_kinematics(job.out_dir, session.motion, result.kinematics, kinetics, inputs)
    outputs = [c3d_path, csv_path] + ([job.out_dir / "kinetics.csv"] if kinetics is not None else [])
    outputs += [job.out_dir / "model.json"] if job.model == "mobilebody" else []
    filtered = result.kinematics.trial
    events = gait_events(filtered)
    longest = int(2.5 * filtered.rate)
    spans = {s: cycles(events, s, max_length=longest) for s in "LR"}
    angles = result.kinematics.result.angles
    curves = {}
    for side in "LR":
        curves[side] = {}
        for name in ANGLE_NAMES:
            if name[0] == side:
                mean, sd = mean_sd(normalise(np.degrees(angles[name]), spans[side]))
                curves[side][name[1:]] = (mean, sd)
    gps_curves = variable_curves(angles, spans)
    scores = gait_scores(gps_curves, normative)
    notes = []
    if not any(spans.values()):
        notes.append(f"{trial.motion}: no complete gait cycle ({events.source}): no curves or scores")
    st = {s: spatiotemporal(filtered, events, s, longest) for s in "LR"}
    frame = filtered.first_frame
    return dict(
        outputs=tuple(str(p) for p in outputs),
        cycles={s: len(spans[s]) for s in "LR"},
        events=tuple((s, kind, int(k) + frame) for s in "LR"
                     for kind, found in (("strike", events.strikes[s]), ("off", events.offs[s])) for k in found),
        spatiotemporal={s: [(name, getattr(st[s], name), unit) for name, unit in SpatioTemporal.FIELDS]
                        for s in "LR"},
        scores=_scores_in_degrees(scores, normative.name),
        curves=curves, gps_curves={s: np.degrees(gps_curves[s]) for s in "LR"}, notes=notes)


def run_trial(job: TrialJob) -> TrialOutcome:
    """Process one trial and write its ``outcome.json`` last; never raises (a failure is the outcome's error)."""
    start = time.perf_counter()
    trial = job.trial
    numbers, error = {}, trial.error
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if error is None:
            try:
                job.out_dir.mkdir(parents=True, exist_ok=True)
                numbers = _process(job)
            except MobileBodyError as exc:
                error = str(exc)
            except MemoryError:
                error = f"{trial.motion}: out of memory"
            except Exception as exc:            # isolation: one trial's bug never stops the batch
                error = f"{trial.motion}: internal error {type(exc).__name__}: {exc} (rerun it alone with " \
                        f"`mobilebody kinematics ... --debug`)"
    notes = tuple(str(w.message) for w in caught) + tuple(numbers.pop("notes", ()))
    status = "ok" if error is None else ("failed" if trial.error is None else "not run")
    outcome = _outcome(job, status, error, notes, time.perf_counter() - start, numbers)
    if trial.error is None and job.out_dir.is_dir():
        with atomic_output(job.out_dir / _OUTCOME) as temporary:
            temporary.write_text(outcome.to_json())
    return outcome


def _outcome(job: TrialJob, status: str, error: str | None, notes: tuple[str, ...], seconds: float,
             numbers: dict) -> TrialOutcome:
    trial = job.trial
    return TrialOutcome(
        motion=str(trial.motion), static=str(trial.static) if trial.static else None,
        subject=str(trial.subject) if trial.subject else None, subject_name=_subject_name(trial),
        session=trial.session.as_posix(), model=job.model, key=job.key, status=status, error=error,
        warnings=notes, seconds=round(seconds, 4), output_dir=str(job.out_dir) if status != "not run" else "",
        outputs=numbers.pop("outputs", ()), pairing=trial.pairing,
        processed_at=datetime.now(timezone.utc).isoformat(timespec="seconds"), **numbers)


def _worker_failure(job: TrialJob, problem: str) -> TrialOutcome:
    """The outcome of a trial whose worker, not the pipeline, failed (nothing is cached: a rerun tries again)."""
    return _outcome(job, "failed", f"{job.trial.motion}: {problem}", (), 0.0, {})


def _cached(job: TrialJob, retry_failed: bool) -> TrialOutcome | None:
    path = job.out_dir / _OUTCOME
    if not path.is_file():
        return None
    try:
        outcome = TrialOutcome.from_json(path.read_text())
    except (ValueError, KeyError, TypeError):
        return None                           # unreadable: recomputed
    if outcome.key != job.key or (retry_failed and outcome.status != "ok"):
        return None
    return replace(outcome, reused=True)


def _jobs(discovery: Discovery, out: Path, settings: BatchSettings) -> list[TrialJob]:
    jobs = []
    for trial in discovery.trials:
        model = trial.model or settings.model
        if model not in ("pig", "mobilebody"):
            trial = BatchTrial(trial.motion, trial.static, trial.subject, trial.session, trial.pairing, None,
                               f"{trial.motion}: unknown model {model!r} (pig or mobilebody)")
            model = settings.model
        key = input_key(trial, settings, model) if trial.error is None else "-"
        jobs.append(TrialJob(trial, out / trial.session / f"{trial.motion.stem}.{key}", key, settings, model))
    return jobs


def _remove_stale(job: TrialJob) -> None:
    """Earlier outputs of the same trial under other keys (its inputs changed since)."""
    for folder in job.out_dir.parent.glob(f"{job.trial.motion.stem}.*"):
        if folder != job.out_dir and folder.is_dir() and (folder / _OUTCOME).is_file():
            shutil.rmtree(folder, ignore_errors=True)


#: one BLAS/OpenMP thread and one filter thread (:mod:`mobilebody.threads`) per worker: the trials are the parallel
#: work (Dask's nannies set the same)
_WORKER_ENVIRONMENT = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                       THREADS_VARIABLE: "1"}


def _single_threaded_worker() -> None:
    """Pool initializer: the forked worker's BLAS libraries (loaded by the parent with a thread per core) and its
    filters use one thread, so the workers do not compete for the cores with their own threads."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    os.environ[THREADS_VARIABLE] = "1"


def _worker_context():
    """Workers forked from a fork server that has imported the pipeline: they start warm, and never inherit a lock
    another thread of this process held (forking a process with threads, e.g. a Dask client's, can deadlock).
    As with every multiprocessing start method but fork, a script calling :func:`run_batch` needs the
    ``if __name__ == "__main__":`` guard."""
    import multiprocessing

    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["mobilebody.pipeline.batch"])
    return context


def _executor(scheduler: str, jobs: int, address: str | None):
    """(submit, as_completed, close) of a process pool or a Dask client."""
    if scheduler == "local":
        from concurrent.futures import as_completed

        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=_worker_context(),
                                   initializer=_single_threaded_worker)
        return pool.submit, as_completed, lambda: pool.shutdown(wait=True, cancel_futures=True)
    if scheduler != "dask":
        raise MobileBodyError(f"unknown scheduler {scheduler!r}: local or dask")
    try:
        # deferred: dask is the optional `cluster` extra
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise MobileBodyError("--scheduler dask needs dask.distributed: pip install 'mobilebody[cluster]'") from None
    # the scheduler's and workers' start-up chatter is not the batch's report
    logging.getLogger("distributed").setLevel(logging.WARNING)
    cluster = None
    if address is None:
        import dask

        # the workers' stack profiler samples every 10 ms: a cost on the trials' Python-heavy work, no use here
        with dask.config.set({"distributed.worker.profile.enabled": False}):
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None,
                                   env=_WORKER_ENVIRONMENT)
    try:
        client = Client(address or cluster, timeout=f"{DASK_CONNECT_TIMEOUT}s")
    except OSError as error:
        raise MobileBodyError(f"cannot reach the Dask scheduler {address}: {error}") from None

    def submit(function, job):
        return client.submit(function, job, pure=False)

    def close():
        client.close()
        if cluster is not None:
            cluster.close()

    return submit, as_completed, close


def session_scores(outcomes, normative_path: Path) -> tuple[SessionScores, ...]:
    """Each session's processed cycles pooled into one GVS/MAP/GPS."""
    normative = read_normative(normative_path)
    by_session: dict = {}
    for outcome in outcomes:
        if outcome.status == "ok" and outcome.gps_curves:
            by_session.setdefault(outcome.session, []).append(outcome)
    out = []
    for session, members in sorted(by_session.items()):
        curves = {s: np.radians(np.concatenate([np.asarray(o.gps_curves[s], float).reshape(-1, 101, 9)
                                                for o in members])) for s in "LR"}
        rows = _score_rows(_scores_in_degrees(gait_scores(curves, normative), normative.name))
        key = hashlib.sha256("".join(sorted(o.key for o in members)).encode()).hexdigest()[:16]
        out.append(SessionScores(session, members[0].subject_name, tuple(o.motion for o in members), tuple(rows),
                                 key))
    return tuple(out)


def _write_manifest(out: Path, outcomes: list[TrialOutcome]) -> tuple[Path, Path]:
    rows = []
    for o in outcomes:
        rows.append({"trial": o.motion, "static": o.static or "", "subject": o.subject or "", "session": o.session,
                     "status": o.status, "reused": "yes" if o.reused else "no", "error": o.error or "",
                     "warnings": len(o.warnings), "seconds": o.seconds, "outputs": ";".join(o.outputs),
                     "pairing": o.pairing, "key": o.key})
    csv_path, json_path = out / "manifest.csv", out / "manifest.json"
    with atomic_output(csv_path) as temporary:
        with open(temporary, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=MANIFEST_COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
    with atomic_output(json_path) as temporary:
        temporary.write_text(json.dumps({"mobilebody": __version__, "trials": [
            {**row, "warnings": list(o.warnings), "outputs": list(o.outputs)} for row, o in zip(rows, outcomes)]},
            indent=1) + "\n")
    return csv_path, json_path


def _write_scores_csv(out: Path, outcomes: list[TrialOutcome]) -> Path:
    """The archive summary: one row per processed trial with its GPS, MAP and spatio-temporal parameters."""
    import csv

    names = [n for n, _, _ in GPS_VARIABLES]
    header = ["subject", "session", "trial", "model", "GPS overall (deg)", "GPS L (deg)", "GPS R (deg)"]
    header += [f"{side} {n} GVS (deg)" for side in "LR" for n in names]
    header += [f"{side} {n} ({u})" for side in "LR" for n, u in SpatioTemporal.FIELDS]
    path = out / "scores.csv"
    with atomic_output(path) as temporary:
        with open(temporary, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(header)
            for o in outcomes:
                if o.status != "ok" or not o.scores:
                    continue
                row = [o.subject_name, o.session, o.motion, o.model, o.scores["overall"], o.scores["gps"]["L"],
                       o.scores["gps"]["R"]]
                row += [v for side in "LR" for v in o.scores["map"][side]]
                row += [v for side in "LR" for _, v, _ in o.spatiotemporal[side]]
                writer.writerow(["" if isinstance(v, float) and not np.isfinite(v) else
                                 (f"{v:.6g}" if isinstance(v, float) else v) for v in row])
    return path


def _dispatch(pending: list[TrialJob], workers: int, scheduler: str, address: str | None,
              finished: Callable[[TrialJob, TrialOutcome], None]) -> None:
    """Run the pending trials serially, in a process pool or on Dask, handing each outcome to ``finished`` in this
    process as it arrives."""
    broken: list[TrialJob] = []
    if workers == 1 and scheduler == "local":
        for job in pending:                     # serial: in this process, no pool to start
            finished(job, run_trial(job))
    elif pending:
        submit, as_completed, close = _executor(scheduler, workers, address)
        try:
            futures = {submit(run_trial, job): job for job in pending}
            for future in as_completed(futures):
                job = futures[future]
                try:
                    outcome = future.result()
                except BrokenProcessPool:       # some worker died: which trial killed it is found below
                    broken.append(job)
                    continue
                except Exception as exc:        # the worker or the cluster failed, not the trial
                    outcome = _worker_failure(job, f"worker failed: {type(exc).__name__}: {exc}")
                finished(job, outcome)
        finally:
            close()
    for job in broken:
        # one at a time, each in a process of its own: the trial that kills its worker fails alone
        with ProcessPoolExecutor(max_workers=1, mp_context=_worker_context(),
                                 initializer=_single_threaded_worker) as alone:
            try:
                outcome = alone.submit(run_trial, job).result()
            except BrokenProcessPool:
                outcome = _worker_failure(job, "the worker process died while processing it (a crash in a "
                                               "compiled library, or out of memory)")
        finished(job, outcome)


def run_batch(root: str | Path, out: str | Path, settings: BatchSettings = BatchSettings(), *,
              jobs: int | None = None, scheduler: str = "local", address: str | None = None,
              retry_failed: bool = False,
              progress: Callable[[int, int, int, float | None], None] | None = None) -> BatchResult:
    """Process every walk under ``root`` into ``out`` (see the module docstring); ``progress(done, failed, left,
    eta_seconds)`` is called as trials finish."""
    start = time.perf_counter()
    root, out = Path(root).resolve(), Path(out).resolve()
    # an output folder inside the archive: its C3D files are outputs, not trials
    discovery = discover(root, skip=(out,))
    out.mkdir(parents=True, exist_ok=True)
    jobs_list = _jobs(discovery, out, settings)
    outcomes: dict[str, TrialOutcome] = {}
    pending = []
    for job in jobs_list:
        cached = _cached(job, retry_failed) if job.trial.error is None else None
        if job.trial.error is not None:
            outcomes[str(job.trial.motion)] = run_trial(job)
        elif cached is not None:
            outcomes[str(job.trial.motion)] = cached
        else:
            pending.append(job)
    workers = max(1, min(jobs or os.cpu_count() or 1, max(len(pending), 1)))
    with open_archive(out / "archive.sqlite") as archive:
        archive.set_meta(normative=str(settings.normative_path()), mobilebody=__version__, root=str(root))
        for outcome in outcomes.values():
            if archive.stored_key(outcome.motion) != outcome.key:
                archive.store_trial(outcome)
        done = failed = 0
        began = time.perf_counter()

        def finished(job: TrialJob, outcome: TrialOutcome) -> None:
            nonlocal done, failed
            archive.store_trial(outcome)
            if outcome.status == "ok":
                _remove_stale(job)
            outcomes[str(job.trial.motion)] = outcome
            done += 1
            failed += outcome.status != "ok"
            if progress is not None:
                left = len(pending) - done
                eta = (time.perf_counter() - began) / done * left
                progress(done, failed, left, eta)

        if progress is not None and pending:
            progress(0, 0, len(pending), None)
        _dispatch(pending, workers, scheduler, address, finished)
        ordered = [outcomes[str(j.trial.motion)] for j in jobs_list]
        archive.remove_missing([o.motion for o in ordered], str(root))
        sessions = session_scores(ordered, settings.normative_path())
        for scores in sessions:
            archive.store_session_scores(scores.session, scores.rows)
    manifest = _write_manifest(out, ordered) + (_write_scores_csv(out, ordered),)
    return BatchResult(root, out, tuple(ordered), sessions, discovery.excluded, manifest,
                       time.perf_counter() - start)
