"""A lab's archive on disk: which C3D files are walks, which static calibrates each, which subject file goes with it.

Sessions are folders holding motion trials (a folder per patient and visit, as Nexus keeps them).  For each C3D
file, in order of precedence:

1. the folder's ``batch.toml`` (or a parent's: the nearest one that says) names the static, the subject file, or
   excludes the file;
2. a Nexus trial file beside it (``NAME.Trial*.enf``) says ``TYPE=Static`` or another type;
3. a name with ``static``, ``cal`` or ``calibration`` as a word (``Static01``, ``Cal 02``, ``KneeCal``) is a static;
4. otherwise its content: a trial with gait events is a walk (read from the parameter section alone); one without
   whose pelvis travels less than :data:`~mobilebody.pipeline.session.STATIC_PELVIS_TRAVEL` stands still, so it
   is a static.

A walk is paired with the static of its own folder (the last by name when there are several, so a repeated
calibration wins), else of the nearest parent folder.  The subject file is the one ``.mp``/``.vsk``/
``subject.json``/``subject.toml`` in the walk's folder or the nearest parent that has exactly one.

``batch.toml``::

    static = "Cal02.c3d"        # the static of this folder's walks; "none": process them without one
    subject = "Patient1.mp"     # the subject file (relative to this folder)
    exclude = ["Walk05.c3d"]    # C3D files that are not processed (glob patterns)
    model = "mobilebody"        # pig or mobilebody, overriding --model for this folder
    [trials."Walk03.c3d"]       # per-trial overrides of static, subject and model
    static = "Cal01.c3d"
"""

from __future__ import annotations

import fnmatch
import glob
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputFileError, MobileBodyError
from ..io import read_trial
from ..io.c3d_parameters import parameter_records, parameter_value
from .session import STATIC_PELVIS_TRAVEL, pelvis_travel

__all__ = ["BatchTrial", "Discovery", "discover", "SUBJECT_SUFFIXES"]

SUBJECT_SUFFIXES = (".mp", ".vsk")
SUBJECT_NAMES = ("subject.json", "subject.toml")
#: ``static``, ``cal`` or ``calibration`` as a word (``Static01``, ``Cal 02``, ``PiG_Calibration3``) ...
_STATIC_WORD = re.compile(r"(^|[^a-z])(static|cal|calib[a-z]*)([^a-z]|$)", re.IGNORECASE)
#: ... or as the last camel-case word (``KneeCal``, ``HipStatic2``), not inside a word (``Vertical``)
_STATIC_SUFFIX = re.compile(r"[a-z](Static|Cal)(\d*)$")
_OVERRIDE_KEYS = {"static", "subject", "exclude", "model", "trials"}


@dataclass(frozen=True)
class BatchTrial:
    """One walking trial to process: its files (absolute), its session folder relative to the root, and how the
    static and subject were chosen (``pairing``, for the manifest).  ``static`` None with ``error`` set: no static
    was found and none was waived; ``model`` the batch.toml override or None."""

    motion: Path
    static: Path | None
    subject: Path | None
    session: Path
    pairing: str
    model: str | None = None
    error: str | None = None


@dataclass(frozen=True)
class Discovery:
    """What :func:`discover` found: the trials to process, the statics, and the C3D files it left out (with why)."""

    root: Path
    trials: tuple[BatchTrial, ...]
    statics: tuple[Path, ...]
    excluded: tuple[tuple[Path, str], ...]


def _overrides(folder: Path, root: Path, cache: dict) -> list[tuple[Path, dict]]:
    """The batch.toml documents from ``folder`` up to ``root``, nearest first, with the folder each is in."""
    out = []
    for directory in [folder, *folder.parents]:
        if directory not in cache:
            path = directory / "batch.toml"
            document = {}
            if path.is_file():
                try:
                    document = tomllib.loads(path.read_text())
                except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
                    raise InputFileError(path, f"not valid TOML: {error}") from None
                unknown = set(document) - _OVERRIDE_KEYS
                if unknown:
                    raise InputFileError(path, f"unknown keys {', '.join(sorted(unknown))} (known: "
                                               f"{', '.join(sorted(_OVERRIDE_KEYS))})")
            cache[directory] = document
        if cache[directory]:
            out.append((directory, cache[directory]))
        if directory == root:
            break
    return out


def _setting(motion: Path, overrides: list[tuple[Path, dict]], key: str) -> tuple[str | None, Path | None]:
    """The nearest batch.toml value of ``key`` for ``motion`` (per-trial entries first) and its folder."""
    for directory, document in overrides:
        trial = document.get("trials", {}).get(motion.name, {})
        if key in trial:
            return trial[key], directory
        if key in document:
            return document[key], directory
    return None, None


def _excluded(motion: Path, overrides: list[tuple[Path, dict]]) -> Path | None:
    for directory, document in overrides:
        patterns = document.get("exclude", [])
        relative = motion.relative_to(directory).as_posix()
        if any(fnmatch.fnmatch(relative, p) or fnmatch.fnmatch(motion.name, p) for p in patterns):
            return directory / "batch.toml"
    return None


def _enf_type(motion: Path) -> str | None:
    """The ``TYPE=`` of the Nexus trial file beside ``motion`` (lower case), None without one."""
    for enf in sorted(motion.parent.glob(f"{glob.escape(motion.stem)}.*.enf")):
        if ".session." in enf.name.lower():
            continue
        try:
            text = enf.read_text(errors="replace")
        except OSError:
            continue
        for line in text.splitlines():
            key, _, value = line.partition("=")
            if key.strip().upper() == "TYPE" and value.strip():
                return value.strip().lower()
    return None


def _event_count(path: Path) -> int | None:
    """``EVENT:USED`` from the C3D's parameter section alone (the frames are not read); None if unreadable."""
    try:
        with open(path, "rb") as handle:
            header = handle.read(512)
            if len(header) < 512 or header[1] != 0x50 or header[0] < 2:
                return None
            handle.seek((header[0] - 1) * 512)
            first = handle.read(512)
            if len(first) < 4:
                return None
            handle.seek(0)
            data = handle.read((header[0] - 1 + first[2]) * 512)
        used = parameter_value(data, parameter_records(data, path), "EVENT", "USED")
    except (OSError, MobileBodyError):
        return None
    return int(used[0]) if used is not None and used.size else 0


def _stands_still(path: Path) -> bool:
    """The content test of a static: the file holds no gait events and the pelvis barely travels."""
    if _event_count(path):
        return False                       # a trial with gait events is a walk: its frames need not be read
    try:
        trial = read_trial(path)
    except MobileBodyError:
        return False                       # unreadable: processed as a walk, where its error is reported
    travel = pelvis_travel(trial)
    return travel is not None and travel < STATIC_PELVIS_TRAVEL and not trial.events


def _is_static(motion: Path) -> tuple[bool, str]:
    kind = _enf_type(motion)
    if kind is not None:
        return kind == "static", f"Nexus .enf TYPE={kind}"
    if _STATIC_WORD.search(motion.stem) or _STATIC_SUFFIX.search(motion.stem):
        return True, "name"
    if _stands_still(motion):
        return True, "content (stands still, no events)"
    return False, "content"


def _subject_file(folder: Path, root: Path) -> Path | None:
    for directory in [folder, *folder.parents]:
        found = sorted(p for p in directory.iterdir() if p.is_file() and (p.suffix.lower() in SUBJECT_SUFFIXES
                                                                          or p.name.lower() in SUBJECT_NAMES))
        if len(found) == 1:
            return found[0]
        if directory == root:
            break
    return None


def _resolve(directory: Path, name: str, key: str, motion: Path) -> Path:
    path = (directory / name).resolve()
    if not path.is_file():
        raise InputFileError(directory / "batch.toml", f"{key} {name!r} for {motion.name}: file not found")
    return path


def discover(root: str | Path, skip: tuple[Path, ...] = ()) -> Discovery:
    """Find every walking trial under ``root`` with its static and subject file (rules in the module docstring);
    C3D files below a folder of ``skip`` (e.g. the batch's own output folder inside ``root``) are not looked at."""
    root = Path(root).resolve()
    if not root.is_dir():
        raise InputFileError(root, "not a folder")
    cache: dict = {}
    skip = tuple(Path(p).resolve() for p in skip)
    files = sorted(p for p in root.rglob("*") if p.is_file() and p.suffix.lower() == ".c3d"
                   and not any(folder in p.parents for folder in skip))
    statics, walks, excluded = [], [], []
    for path in files:
        overrides = _overrides(path.parent, root, cache)
        by = _excluded(path, overrides)
        if by is not None:
            excluded.append((path, f"excluded by {by}"))
            continue
        declared = {(d / n).resolve() for d, doc in overrides
                    for n in [doc.get("static"), *(t.get("static") for t in doc.get("trials", {}).values())]
                    if isinstance(n, str) and n.lower() != "none"}
        static, why = (True, "named in batch.toml") if path in declared else _is_static(path)
        if static:
            statics.append(path)
            excluded.append((path, f"static trial ({why})"))
        else:
            walks.append(path)
    trials = []
    for motion in walks:
        overrides = _overrides(motion.parent, root, cache)
        model, _ = _setting(motion, overrides, "model")
        named, where = _setting(motion, overrides, "static")
        error = None
        if named is not None and str(named).lower() == "none":
            static, pairing = None, f"no static ({where / 'batch.toml'})"
        elif named is not None:
            static, pairing = _resolve(where, named, "static", motion), f"static from {where / 'batch.toml'}"
        else:
            static = None
            for directory in [motion.parent, *motion.parent.parents]:
                candidates = [s for s in statics if s.parent == directory]
                if candidates:
                    static = candidates[-1]
                    pairing = "static of the same folder" if directory == motion.parent else f"static of {directory}"
                    break
                if directory == root:
                    break
            if static is None:
                pairing = "no static found"
                error = (f"{motion}: no static trial in its folder or above; name one in batch.toml "
                         f"(static = \"FILE.c3d\", or \"none\" to process without)")
        named_subject, where = _setting(motion, overrides, "subject")
        subject = (_resolve(where, named_subject, "subject", motion) if named_subject is not None
                   else _subject_file(motion.parent, root))
        trials.append(BatchTrial(motion, static, subject, motion.parent.relative_to(root), pairing, model, error))
    return Discovery(root, tuple(trials), tuple(statics), tuple(excluded))
