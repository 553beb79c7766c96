"""The lab archive's database: every batch result in one SQLite file (``DIR/archive.sqlite``, standard library).

One writer (the batch's main process), one transaction per trial: a run killed half-way leaves the database
readable with every finished trial in it.  Angles and scores are in degrees here (the clinicians' unit), lengths
in metres.  Schema (``SCHEMA_VERSION`` 1):

============== ===========================================================================================
table          columns
============== ===========================================================================================
subjects       subject_id, name (unique), subject_file
sessions       session_id, subject_id, path (relative to the batch root, unique)
trials         trial_id, session_id, motion (absolute path, unique), static, subject_file, model, input_key,
               status ('ok' or 'failed'), error, warnings, seconds, output_dir, processed_at,
               cycles_left, cycles_right
events         trial_id, side ('L'/'R'), kind ('strike'/'off'), frame (the C3D's frame number)
spatiotemporal trial_id, side, parameter (cadence, speed, stride_time, stride_length, step_time,
               step_length, stance_percent, double_support_percent), value, unit
scores         trial_id, side ('L', 'R', or 'both' for the overall GPS), variable (a GPS variable, or 'GPS'),
               value_deg (a GVS of the MAP, or the GPS)
curves         trial_id, side, angle (Vicon name without side, e.g. 'KneeAngles'), component ('X'/'Y'/'Z'),
               percent (0-100), mean_deg, sd_deg, cycles
session_scores session_id, side, variable, value_deg (the session's cycles pooled)
meta           key, value (schema_version, normative)
============== ===========================================================================================

Example queries (the README has more)::

    -- every visit's GPS of one patient
    SELECT s.path, sc.value_deg FROM session_scores sc JOIN sessions s USING (session_id)
      JOIN subjects p USING (subject_id) WHERE p.name = 'Patient1' AND sc.side = 'both' AND sc.variable = 'GPS';
    -- all knee flexion curves at 60 % of the cycle
    SELECT t.motion, c.side, c.mean_deg FROM curves c JOIN trials t USING (trial_id)
      WHERE c.angle = 'KneeAngles' AND c.component = 'X' AND c.percent = 60;
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..errors import InputFileError

__all__ = ["SCHEMA_VERSION", "Archive", "open_archive"]

SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT);
CREATE TABLE IF NOT EXISTS subjects (subject_id INTEGER PRIMARY KEY, name TEXT UNIQUE NOT NULL, subject_file TEXT);
CREATE TABLE IF NOT EXISTS sessions (session_id INTEGER PRIMARY KEY,
    subject_id INTEGER NOT NULL REFERENCES subjects ON DELETE CASCADE, path TEXT UNIQUE NOT NULL);
CREATE TABLE IF NOT EXISTS trials (trial_id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions ON DELETE CASCADE, motion TEXT UNIQUE NOT NULL, static TEXT,
    subject_file TEXT, model TEXT, input_key TEXT, status TEXT NOT NULL, error TEXT, warnings INTEGER,
    seconds REAL, output_dir TEXT, processed_at TEXT, cycles_left INTEGER, cycles_right INTEGER);
CREATE TABLE IF NOT EXISTS events (trial_id INTEGER NOT NULL REFERENCES trials ON DELETE CASCADE, side TEXT,
    kind TEXT, frame INTEGER);
CREATE TABLE IF NOT EXISTS spatiotemporal (trial_id INTEGER NOT NULL REFERENCES trials ON DELETE CASCADE,
    side TEXT, parameter TEXT, value REAL, unit TEXT);
CREATE TABLE IF NOT EXISTS scores (trial_id INTEGER NOT NULL REFERENCES trials ON DELETE CASCADE, side TEXT,
    variable TEXT, value_deg REAL);
CREATE TABLE IF NOT EXISTS curves (trial_id INTEGER NOT NULL REFERENCES trials ON DELETE CASCADE, side TEXT,
    angle TEXT, component TEXT, percent INTEGER, mean_deg REAL, sd_deg REAL, cycles INTEGER);
CREATE TABLE IF NOT EXISTS session_scores (session_id INTEGER NOT NULL REFERENCES sessions ON DELETE CASCADE,
    side TEXT, variable TEXT, value_deg REAL);
CREATE INDEX IF NOT EXISTS curves_lookup ON curves (angle, component, percent);
CREATE INDEX IF NOT EXISTS curves_trial ON curves (trial_id);
CREATE INDEX IF NOT EXISTS events_trial ON events (trial_id);
CREATE INDEX IF NOT EXISTS scores_trial ON scores (trial_id);
CREATE INDEX IF NOT EXISTS spatiotemporal_trial ON spatiotemporal (trial_id);
"""


def _number(value) -> float | None:
    """SQLite's NULL for NaN (SQL has no NaN)."""
    value = float(value)
    return value if np.isfinite(value) else None


class Archive:
    """The batch's database connection: one writer, each trial stored in one transaction."""

    def __init__(self, path: Path, connection: sqlite3.Connection):
        self.path = path
        self.connection = connection

    def close(self) -> None:
        self.connection.close()

    def __enter__(self) -> Archive:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _id(self, table: str, key: str, value: str, **columns) -> int:
        row = self.connection.execute(f"SELECT {table[:-1]}_id FROM {table} WHERE {key} = ?", (value,)).fetchone()
        if row is not None:
            if columns:
                sets = ", ".join(f"{c} = ?" for c in columns)
                self.connection.execute(f"UPDATE {table} SET {sets} WHERE {key} = ?", (*columns.values(), value))
            return int(row[0])
        names = [key, *columns]
        cursor = self.connection.execute(f"INSERT INTO {table} ({', '.join(names)}) VALUES "
                                         f"({', '.join('?' * len(names))})", (value, *columns.values()))
        return int(cursor.lastrowid)

    def stored_key(self, motion: str) -> str | None:
        """The input key the archive holds for ``motion`` (None: not stored)."""
        row = self.connection.execute("SELECT input_key FROM trials WHERE motion = ?", (motion,)).fetchone()
        return None if row is None else row[0]

    def set_meta(self, **values: str) -> None:
        with self.connection:
            self.connection.executemany("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)",
                                        list(values.items()))

    def store_trial(self, outcome) -> None:
        """Replace the trial's rows with ``outcome`` (a :class:`~mobilebody.pipeline.batch.TrialOutcome`),
        all in one transaction."""
        c = self.connection
        with c:
            subject_id = self._id("subjects", "name", outcome.subject_name, subject_file=outcome.subject)
            session_id = self._id("sessions", "path", outcome.session, subject_id=subject_id)
            c.execute("DELETE FROM trials WHERE motion = ?", (outcome.motion,))
            cursor = c.execute(
                "INSERT INTO trials (session_id, motion, static, subject_file, model, input_key, status, error, "
                "warnings, seconds, output_dir, processed_at, cycles_left, cycles_right) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (session_id, outcome.motion, outcome.static, outcome.subject, outcome.model, outcome.key,
                 outcome.status, outcome.error, len(outcome.warnings), outcome.seconds, outcome.output_dir,
                 outcome.processed_at, outcome.cycles.get("L", 0), outcome.cycles.get("R", 0)))
            trial_id = cursor.lastrowid
            c.executemany("INSERT INTO events VALUES (?, ?, ?, ?)",
                          [(trial_id, side, kind, int(frame)) for side, kind, frame in outcome.events])
            c.executemany("INSERT INTO spatiotemporal VALUES (?, ?, ?, ?, ?)",
                          [(trial_id, side, name, _number(value), unit)
                           for side, rows in outcome.spatiotemporal.items() for name, value, unit in rows])
            c.executemany("INSERT INTO scores VALUES (?, ?, ?, ?)",
                          [(trial_id, side, name, _number(value)) for side, name, value in outcome.score_rows()])
            c.executemany("INSERT INTO curves VALUES (?, ?, ?, ?, ?, ?, ?, ?)", outcome.curve_rows(trial_id))

    def store_session_scores(self, session: str, rows: Iterable[tuple[str, str, float]]) -> None:
        """Replace a session's pooled scores (side, variable, degrees)."""
        c = self.connection
        with c:
            found = c.execute("SELECT session_id FROM sessions WHERE path = ?", (session,)).fetchone()
            if found is None:
                return
            c.execute("DELETE FROM session_scores WHERE session_id = ?", (found[0],))
            c.executemany("INSERT INTO session_scores VALUES (?, ?, ?, ?)",
                          [(found[0], side, name, _number(value)) for side, name, value in rows])

    def remove_missing(self, motions: Iterable[str], root: str) -> int:
        """Forget trials under ``root`` whose file is no longer there (not among ``motions``); how many."""
        keep = set(motions)
        rows = self.connection.execute("SELECT motion FROM trials").fetchall()
        gone = [m for (m,) in rows if m not in keep and m.startswith(root) and not Path(m).exists()]
        with self.connection:
            self.connection.executemany("DELETE FROM trials WHERE motion = ?", [(m,) for m in gone])
        return len(gone)

    def overview(self) -> dict:
        """Counts and each session's overall GPS, for ``mobilebody batch --summary``."""
        c = self.connection
        counts = {name: c.execute(f"SELECT COUNT(*) FROM {name}").fetchone()[0]
                  for name in ("subjects", "sessions", "trials")}
        counts["ok"] = c.execute("SELECT COUNT(*) FROM trials WHERE status = 'ok'").fetchone()[0]
        counts["failed"] = counts["trials"] - counts["ok"]
        sessions = c.execute(
            "SELECT p.name, s.path, COUNT(t.trial_id), SUM(t.status = 'ok'), "
            "(SELECT value_deg FROM session_scores x WHERE x.session_id = s.session_id AND x.side = 'both' "
            " AND x.variable = 'GPS') FROM sessions s JOIN subjects p USING (subject_id) "
            "LEFT JOIN trials t USING (session_id) GROUP BY s.session_id ORDER BY p.name, s.path").fetchall()
        meta = dict(c.execute("SELECT key, value FROM meta").fetchall())
        return {"counts": counts, "sessions": sessions, "meta": meta}


def open_archive(path: str | Path, *, create: bool = True) -> Archive:
    """Open (or create) the archive database at ``path``; an existing file must be a MobileBody archive."""
    path = Path(path)
    if not create and not path.is_file():
        raise InputFileError(path, "no archive database here (run `mobilebody batch ROOT --out DIR` first)")
    try:
        connection = sqlite3.connect(path, timeout=30.0)
        connection.execute("PRAGMA foreign_keys = ON")
        connection.executescript(_SCHEMA)
        version = connection.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        if version is None:
            with connection:
                connection.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
        elif int(version[0]) != SCHEMA_VERSION:
            raise InputFileError(path, f"archive schema {version[0]}, this MobileBody writes {SCHEMA_VERSION}")
    except sqlite3.DatabaseError as error:
        raise InputFileError(path, f"not a readable archive database ({error})") from None
    return Archive(path, connection)
