"""Safe output: never write over an input, never leave a half-written file under the final name."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

from ..errors import OutputPathError

__all__ = ["atomic_output", "check_not_input", "check_output_paths", "OutputSet"]


def check_not_input(output: str | Path, inputs: Iterable[str | Path]) -> None:
    """Raise OutputPathError if ``output`` is (or links to) one of ``inputs``."""
    output = Path(output)
    for source in inputs:
        source = Path(source)
        same = output.resolve() == source.resolve()
        if not same and output.exists() and source.exists():
            same = os.path.samefile(output, source)
        if same:
            raise OutputPathError(f"{output}: refusing to overwrite the input file {source}")


def check_output_paths(outputs: Iterable[str | Path], inputs: Iterable[str | Path | None]) -> None:
    """Before any work: raise OutputPathError if an output is one of the inputs (resolved, hard links too), is an
    existing folder, lies below an existing file, or its folder cannot be created or written."""
    inputs = [Path(i) for i in inputs if i is not None]
    for output in map(Path, outputs):
        check_not_input(output, inputs)
        if output.is_dir():
            raise OutputPathError(f"{output}: is a folder, not a file name")
        ancestor = output.parent.absolute()
        while not ancestor.exists() and ancestor != ancestor.parent:
            ancestor = ancestor.parent
        if not ancestor.is_dir():
            raise OutputPathError(f"{output}: {ancestor} is a file, not a folder")
        if not os.access(ancestor, os.W_OK | os.X_OK):
            raise OutputPathError(f"{output}: the folder {ancestor} is not writable")


class OutputSet:
    """A run's outputs staged as temporary files next to their final names and renamed together when the block
    succeeds: the set appears whole or not at all.  On an error or an interruption (SIGINT, and SIGTERM once the
    CLI turns it into ``SystemExit``) every temporary file is removed and earlier outputs stay as they were.

    ``stage(path)`` gives the temporary file to write ``path``'s content to; declared outputs a run does not
    produce (kinetics of a trial without plates) are removed on success, so no output of an earlier run is left
    beside the new ones.
    """

    def __init__(self, outputs: Sequence[str | Path], inputs: Iterable[str | Path | None] = ()):
        self.outputs = [Path(o) for o in outputs]
        check_output_paths(self.outputs, inputs)
        self._staged: dict[Path, Path] = {}

    def stage(self, path: str | Path) -> Path:
        path = Path(path)
        if path not in self.outputs:
            raise OutputPathError(f"{path}: not one of this run's declared outputs")
        if path not in self._staged:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                handle, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix,
                                                dir=path.parent)
            except OSError as exc:
                raise OutputPathError(f"{path}: cannot create ({exc.strerror})") from None
            os.close(handle)
            self._staged[path] = Path(name)
        return self._staged[path]

    def __enter__(self) -> OutputSet:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            umask = os.umask(0)
            os.umask(umask)
            for final, temporary in self._staged.items():
                os.chmod(temporary, 0o666 & ~umask)      # mkstemp creates 0600; outputs get the usual permissions
                os.replace(temporary, final)
            for stale in set(self.outputs) - set(self._staged):
                with contextlib.suppress(FileNotFoundError):
                    stale.unlink()
        else:
            for temporary in self._staged.values():
                with contextlib.suppress(OSError):
                    temporary.unlink()


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it to ``path`` when the block succeeds.

    The temporary file is removed if the block raises, so a failed run leaves any previous output intact.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputPathError(f"{directory}: cannot create output folder ({exc.strerror})") from None
    handle, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=directory)
    os.close(handle)
    temporary = Path(name)
    try:
        yield temporary
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)      # mkstemp creates 0600; outputs get the usual permissions
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(OSError):
            temporary.unlink()
        raise
