"""Batch processing of an archive: discovery, isolated failures, resumability, the SQLite archive, Dask, the CLI.

The archive: two visits of a synthetic patient (seeds 440, 441), btkdata set A (a real Vicon session), a corrupt
C3D file and a walk without a static.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mobilebody.cli import main
from mobilebody.errors import InputFileError, MobileBodyError
from mobilebody.pipeline.batch import BatchSettings, TrialOutcome, input_key, run_batch
from mobilebody.pipeline.discovery import discover
from mobilebody.synthetic.lab import generate, write_session

DATA = Path(__file__).resolve().parents[1] / "data"
BTK_STATIC, BTK_MOTION = "PiG_Calibration-FlatFoot-Full.c3d", "PiG_Motion-FlatFoot-Full.c3d"


def _synthetic_visit(folder: Path, seed: int, strides: int = 4) -> dict:
    session = generate(seed, strides=strides)
    paths = write_session(session, folder)
    for name in ("truth", "truth_json"):
        paths[name].unlink()
    return session.settings


def build_archive(root: Path) -> dict:
    truth = {"P01/visit1": _synthetic_visit(root / "P01" / "visit1", 440),
             "P01/visit2": _synthetic_visit(root / "P01" / "visit2", 441)}
    (root / "BTK" / "visit1").mkdir(parents=True)
    for name in (BTK_STATIC, BTK_MOTION):
        shutil.copy(DATA / "btkdata" / name, root / "BTK" / "visit1" / name)
    (root / "P01" / "visit1" / "Walk02.c3d").write_bytes(b"\x02\x50" + b"not a c3d file" * 64)
    (root / "NoStatic").mkdir()
    shutil.copy(root / "P01" / "visit2" / "walk.c3d", root / "NoStatic" / "walk.c3d")
    return truth


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    root = tmp_path_factory.mktemp("archive")
    truth = build_archive(root)
    out = tmp_path_factory.mktemp("batch-out")
    result = run_batch(root, out, jobs=2)
    return root, out, result, truth


def _by_name(result, tail: str) -> TrialOutcome:
    (found,) = [o for o in result.outcomes if o.motion.endswith(tail)]
    return found


def test_the_manifest_lists_every_walk_with_its_static_and_isolated_failures(archive):
    root, out, result, _ = archive
    with open(out / "manifest.csv", newline="") as handle:
        rows = {Path(r["trial"]).relative_to(root).as_posix(): r for r in csv.DictReader(handle)}
    assert set(rows) == {"P01/visit1/walk.c3d", "P01/visit1/Walk02.c3d", "P01/visit2/walk.c3d",
                         f"BTK/visit1/{BTK_MOTION}", "NoStatic/walk.c3d"}
    assert rows["P01/visit1/walk.c3d"]["status"] == "ok"
    assert rows["P01/visit1/walk.c3d"]["static"] == str(root / "P01" / "visit1" / "static.c3d")
    assert rows["P01/visit1/walk.c3d"]["subject"] == str(root / "P01" / "visit1" / "subject.json")
    assert rows[f"BTK/visit1/{BTK_MOTION}"]["static"].endswith(BTK_STATIC)      # found by its content
    assert rows[f"BTK/visit1/{BTK_MOTION}"]["status"] == "ok"
    broken = rows["P01/visit1/Walk02.c3d"]
    assert broken["status"] == "failed" and "Walk02.c3d" in broken["error"] and "\n" not in broken["error"]
    lonely = rows["NoStatic/walk.c3d"]
    assert lonely["status"] == "not run" and "no static" in lonely["error"] and "batch.toml" in lonely["error"]
    document = json.loads((out / "manifest.json").read_text())
    assert {Path(t["trial"]).relative_to(root).as_posix() for t in document["trials"]} == set(rows)
    # outputs: the kinematics command's files, in a folder named by the input key, mirroring ROOT
    walk = _by_name(result, "P01/visit1/walk.c3d")
    assert Path(walk.output_dir).parent == out / "P01" / "visit1"
    assert Path(walk.output_dir).name == f"walk.{walk.key}"
    for name in ("outputs.c3d", "angles.csv", "kinetics.csv", "outcome.json"):
        assert (Path(walk.output_dir) / name).is_file()
    assert len(result.failed) == 2


def test_batch_scores_and_spatiotemporal_parameters_match_the_synthetic_truth(archive):
    """Through the whole pipeline (Kalman-filtered markers, C3D events): cadence within 0.5 steps/min and stride
    length within 1 cm of the lab's truth; GPS of the synthetic patient small beside the btk walk's."""
    _, _, result, truth = archive
    for session in ("P01/visit1", "P01/visit2"):
        outcome = _by_name(result, f"{session}/walk.c3d")
        settings = truth[session]
        for side in "LR":
            values = {name: value for name, value, _ in outcome.spatiotemporal[side]}
            assert abs(values["cadence"] - 120.0 / settings["stride_time"]) < 0.5
            assert abs(values["stride_length"] - settings["speed"] * settings["stride_time"]) < 0.01
        assert outcome.cycles["L"] >= 2 and outcome.cycles["R"] >= 2
        assert 0.0 < outcome.scores["overall"] < 12.0
    btk = _by_name(result, BTK_MOTION)
    assert btk.scores["overall"] > 0.0 and btk.cycles["L"] + btk.cycles["R"] >= 3
    # the session rows pool the cycles: one trial per session here, so they equal the trial's
    sessions = {s.session: s for s in result.sessions}
    rows = {(side, name): v for side, name, v in sessions["BTK/visit1"].rows}
    assert rows[("both", "GPS")] == pytest.approx(btk.scores["overall"], abs=1e-9)


def test_a_second_run_recomputes_nothing_and_a_changed_subject_file_exactly_its_session(archive, tmp_path):
    root, out, first, _ = archive
    again = run_batch(root, out, jobs=2)
    assert again.computed == ()
    assert [o.status for o in again.outcomes] == [o.status for o in first.outcomes]
    subject = root / "P01" / "visit2" / "subject.json"
    document = json.loads(subject.read_text())
    document["Bodymass"] += 2.0
    subject.write_text(json.dumps(document))
    changed = run_batch(root, out, jobs=2)
    assert [Path(o.motion).relative_to(root).as_posix() for o in changed.computed] == ["P01/visit2/walk.c3d"]
    before, after = _by_name(first, "P01/visit2/walk.c3d"), _by_name(changed, "P01/visit2/walk.c3d")
    assert before.key != after.key and not Path(before.output_dir).exists() and Path(after.output_dir).is_dir()
    with sqlite3.connect(out / "archive.sqlite") as db:
        (key,) = db.execute("SELECT input_key FROM trials WHERE motion = ?", (after.motion,)).fetchone()
    assert key == after.key


def test_the_archive_answers_the_readme_queries(archive):
    root, out, result, _ = archive
    db = sqlite3.connect(out / "archive.sqlite")
    gps = db.execute("SELECT s.path, sc.value_deg FROM session_scores sc JOIN sessions s USING (session_id) "
                     "JOIN subjects p USING (subject_id) WHERE p.name = 'P01' AND sc.side = 'both' "
                     "AND sc.variable = 'GPS' ORDER BY s.path").fetchall()
    assert [path for path, _ in gps] == ["P01/visit1", "P01/visit2"]
    visit1 = _by_name(result, "P01/visit1/walk.c3d")
    assert gps[0][1] == pytest.approx(visit1.scores["overall"], abs=1e-9)
    knee = db.execute("SELECT t.motion, c.side, c.mean_deg FROM curves c JOIN trials t USING (trial_id) "
                      "WHERE c.angle = 'KneeAngles' AND c.component = 'X' AND c.percent = 60 "
                      "ORDER BY t.motion, c.side").fetchall()
    ok = [o for o in result.outcomes if o.status == "ok"]
    assert len(knee) == 2 * len(ok)
    for motion, side, value in knee:
        outcome = next(o for o in ok if o.motion == motion)
        assert value == pytest.approx(outcome.curves[side]["KneeAngles"][0][60][0], abs=1e-9)
    # events are stored in the file's frame numbers; failures keep their error
    (errors,) = db.execute("SELECT COUNT(*) FROM trials WHERE status != 'ok' AND error LIKE '%c3d%'").fetchone()
    assert errors == 2
    (strikes,) = db.execute("SELECT COUNT(*) FROM events e JOIN trials t USING (trial_id) WHERE t.motion = ? "
                            "AND e.kind = 'strike'", (visit1.motion,)).fetchone()
    assert strikes == sum(1 for side, kind, _ in visit1.events if kind == "strike")


def test_each_session_gets_a_report_that_is_rewritten_only_when_it_changes(archive, tmp_path):
    from mobilebody.report.session_report import session_reports

    root, out, result, _ = archive
    written = session_reports(result, BatchSettings().normative_path())
    reports = sorted(p.relative_to(out).as_posix() for p in written)
    assert reports == ["BTK/visit1/session_report.pdf", "P01/visit1/session_report.pdf",
                       "P01/visit2/session_report.pdf"]
    assert (out / reports[0]).read_bytes().startswith(b"%PDF")
    assert session_reports(result, BatchSettings().normative_path()) == []


def test_discovery_rules(tmp_path):
    session = tmp_path / "Patient" / "2024-01-02"
    session.mkdir(parents=True)
    for name in ("Trial01.c3d", "Trial02.c3d", "Trial03.c3d", "KneeCal.c3d", "Vertical01.c3d", "Static 1.c3d"):
        (session / name).write_bytes(b"")             # unreadable: the content rule calls them walks
    (session / "Trial01.Trial.enf").write_text("[TRIAL_INFO]\nTYPE=Static\n")
    (session / "Trial02.Trial.enf").write_text("[TRIAL_INFO]\nTYPE=Motion\n")
    (session / "Patient.mp").write_text("$Bodymass = 70\n")
    found = discover(tmp_path)
    statics = {p.name for p in found.statics}
    assert statics == {"Trial01.c3d", "KneeCal.c3d", "Static 1.c3d"}
    walks = {t.motion.name: t for t in found.trials}
    assert set(walks) == {"Trial02.c3d", "Trial03.c3d", "Vertical01.c3d"}
    # several statics: the last by name; the one subject file of the folder
    assert walks["Trial02.c3d"].static.name == "Trial01.c3d" and walks["Trial02.c3d"].subject.name == "Patient.mp"
    (session / "batch.toml").write_text('static = "KneeCal.c3d"\nexclude = ["Vertical*"]\n'
                                        '[trials."Trial03.c3d"]\nstatic = "none"\nmodel = "mobilebody"\n')
    found = discover(tmp_path)
    walks = {t.motion.name: t for t in found.trials}
    assert set(walks) == {"Trial02.c3d", "Trial03.c3d"}
    assert walks["Trial02.c3d"].static.name == "KneeCal.c3d"
    assert walks["Trial03.c3d"].static is None and walks["Trial03.c3d"].error is None
    assert walks["Trial03.c3d"].model == "mobilebody"
    (session / "batch.toml").write_text('statics = "KneeCal.c3d"\n')
    with pytest.raises(InputFileError, match=r"batch\.toml.*unknown keys statics"):
        discover(tmp_path)
    (session / "batch.toml").write_text('static = "Missing.c3d"\n')
    with pytest.raises(InputFileError, match=r"Missing\.c3d.*not found"):
        discover(tmp_path)


def test_the_input_key_follows_every_input_and_setting(tmp_path):
    root = tmp_path / "a"
    (root / "s").mkdir(parents=True)
    for name in ("walk.c3d", "static.c3d"):
        (root / "s" / name).write_bytes(b"x")
    (root / "s" / "subject.json").write_text("{}")
    (trial,) = discover(root).trials
    base = input_key(trial, BatchSettings(), "pig")
    assert input_key(trial, BatchSettings(), "mobilebody") != base
    assert input_key(trial, BatchSettings(filter="none"), "pig") != base
    (root / "s" / "static.c3d").write_bytes(b"y")
    assert input_key(trial, BatchSettings(), "pig") != base


def test_dask_local_cluster_gives_the_pool_s_results(archive, tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    import mobilebody.pipeline.batch as batch

    root, _, first, _ = archive
    small = tmp_path / "root"
    shutil.copytree(root / "BTK", small / "BTK")
    result = run_batch(small, tmp_path / "out", jobs=2, scheduler="dask")
    (outcome,) = result.outcomes
    assert outcome.status == "ok"
    reference = _by_name(first, BTK_MOTION)
    assert outcome.scores["overall"] == pytest.approx(reference.scores["overall"], abs=1e-12)
    # a running cluster, by its address (as `--scheduler dask tcp://...`)
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None) as cluster:
        remote = run_batch(small, tmp_path / "out-remote", jobs=2, scheduler="dask", address=cluster.scheduler_address)
    assert remote.outcomes[0].scores["overall"] == pytest.approx(reference.scores["overall"], abs=1e-12)
    monkeypatch.setattr(batch, "DASK_CONNECT_TIMEOUT", 2)
    with pytest.raises(MobileBodyError, match="cannot reach the Dask scheduler"):
        run_batch(small, tmp_path / "out-none", jobs=2, scheduler="dask", address="tcp://127.0.0.1:9")


def test_a_run_killed_half_way_leaves_a_readable_archive_with_the_finished_trials(tmp_path):
    root = tmp_path / "root"
    for k in range(4):
        _synthetic_visit(root / f"S{k}" / "visit1", 450 + k, strides=3)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "mobilebody.cli", "batch", str(root), "--out", str(out), "--jobs", "1",
               "--no-reports"]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    database = out / "archive.sqlite"
    deadline = time.monotonic() + 120
    finished = 0
    try:
        while time.monotonic() < deadline and process.poll() is None:
            if database.is_file():
                try:
                    with sqlite3.connect(database, timeout=1) as db:
                        finished = db.execute("SELECT COUNT(*) FROM trials WHERE status = 'ok'").fetchone()[0]
                except sqlite3.OperationalError:
                    finished = 0
                if finished >= 1:
                    break
            time.sleep(0.05)
        assert process.poll() is None, "the batch ended before it could be killed"
        process.send_signal(signal.SIGKILL)
    finally:
        process.wait(timeout=30)
    with sqlite3.connect(database) as db:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        rows = db.execute("SELECT trial_id, motion FROM trials WHERE status = 'ok'").fetchall()
        assert 1 <= len(rows) < 4
        for trial_id, _ in rows:     # a stored trial is whole: every curve point of its ten angles
            (n,) = db.execute("SELECT COUNT(*) FROM curves WHERE trial_id = ?", (trial_id,)).fetchone()
            assert n == 2 * 5 * 3 * 101
    resumed = run_batch(root, out, jobs=1)
    assert all(o.status == "ok" for o in resumed.outcomes)
    assert len(resumed.computed) == 4 - len(rows)


def test_cli_batch_exit_status_and_summary(archive, tmp_path, capsys):
    root, out, _, _ = archive
    assert main(["batch", str(root), "--out", str(out), "--no-reports"]) == 1     # two trials failed
    captured = capsys.readouterr()
    assert "0 processed now" in captured.out and "Walk02.c3d" in captured.err
    assert main(["batch", "--summary", str(out)]) == 0
    summary = capsys.readouterr().out
    assert "3 subjects" in summary and "P01/visit1" in summary and "GPS" in summary
    assert main(["batch", "--summary", str(tmp_path)]) == 1
    assert "no archive database" in capsys.readouterr().err
    assert main(["batch", str(root), "--out", str(tmp_path / "o"), "--scheduler", "slurm"]) == 1
    assert "--scheduler slurm" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert main(["batch", str(root), "--out", str(tmp_path / "o"), "--normative", str(bad)]) == 1
    assert "bad.json" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_an_output_folder_inside_the_archive_is_not_taken_for_trials(tmp_path):
    root = tmp_path / "root"
    (root / "BTK").mkdir(parents=True)
    for name in (BTK_STATIC, BTK_MOTION):
        shutil.copy(DATA / "btkdata" / name, root / "BTK" / name)
    first = run_batch(root, root / "processed", jobs=1)
    second = run_batch(root, root / "processed", jobs=1)
    assert [Path(o.motion).name for o in second.outcomes] == [BTK_MOTION]
    assert len(first.computed) == 1 and second.computed == ()


def _crash_on_marked_trials(job):
    """A worker that dies (as a segfault in a compiled library would) on trials whose name says so."""
    if "crash" in job.trial.motion.name:
        os._exit(3)
    import mobilebody.pipeline.batch as batch

    return batch.run_trial(job)       # in a worker the module is fresh: the real function


def test_a_trial_that_kills_its_worker_fails_alone(tmp_path, monkeypatch):
    import mobilebody.pipeline.batch as batch

    root = tmp_path / "root"
    (root / "BTK").mkdir(parents=True)
    shutil.copy(DATA / "btkdata" / BTK_STATIC, root / "BTK" / BTK_STATIC)
    for name in ("Walk1.c3d", "Walk2-crash.c3d", "Walk3.c3d"):
        shutil.copy(DATA / "btkdata" / BTK_MOTION, root / "BTK" / name)
    # the pool pickles the worker function by name: the workers get this one and run the real one inside it
    monkeypatch.setattr(batch, "run_trial", _crash_on_marked_trials)
    result = run_batch(root, tmp_path / "out", jobs=2)
    status = {Path(o.motion).name: (o.status, o.error) for o in result.outcomes}
    assert status["Walk1.c3d"][0] == "ok" and status["Walk3.c3d"][0] == "ok"
    assert status["Walk2-crash.c3d"][0] == "failed"
    assert "Walk2-crash.c3d" in status["Walk2-crash.c3d"][1] and "worker process died" in status["Walk2-crash.c3d"][1]
