"""OpenSim's ScaleTool, IK and ID run on an exported project, and their results read back.

OpenSim (the optional ``opensim`` package, ``pip install mobilebody[opensim]``) runs in a child process
(``python -m mobilebody.pipeline.opensim_tools FOLDER``) with the project as its working directory: the tools
resolve the setups' relative paths there and write their log there, a crash in OpenSim's C++ ends the child only,
and no part of MobileBody imports ``opensim``.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from ..errors import MobileBodyError
from ..io.opensim import Table, read_mot, read_trc
from ..trial import Trial

__all__ = ["OpenSimResults", "run_opensim", "read_results", "opensim_available", "TOOLS"]

#: the setups in the order they run, and the file each one must leave
TOOLS = (("setup_scale.xml", "scaled.osim"), ("setup_ik.xml", "ik.mot"), ("setup_id.xml", "inverse_dynamics.sto"))


@dataclass(frozen=True)
class OpenSimResults:
    """OpenSim's outputs of a project: IK coordinates (degrees, metres as written), the IK marker errors per frame
    (m), the ID generalised forces (N·m, N), the model markers' positions on the IK solution."""

    ik: Table
    marker_errors: Table
    inverse_dynamics: Table
    model_markers: Trial | None
    scaled_model: Path


def opensim_available() -> bool:
    return importlib.util.find_spec("opensim") is not None


def run_opensim(folder: str | Path, timeout: float = 1800.0) -> OpenSimResults:
    """Run ScaleTool, IK and ID on the project in ``folder`` and read their results.

    Raises MobileBodyError naming the tool when OpenSim is not installed, a tool fails (its last log lines), or a
    tool leaves no result."""
    folder = Path(folder)
    if not opensim_available():
        raise MobileBodyError("OpenSim is not installed: pip install 'mobilebody[opensim]' (the opensim package)")
    try:
        done = subprocess.run([sys.executable, "-m", __name__, "."], cwd=folder, capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        raise MobileBodyError(f"{folder}: OpenSim's tools did not finish within {timeout:g} s") from None
    if done.returncode != 0:
        tail = "; ".join((done.stderr or done.stdout).strip().splitlines()[-3:])
        raise MobileBodyError(f"{folder}: OpenSim failed: {tail}")
    return read_results(folder)


def read_results(folder: str | Path) -> OpenSimResults:
    """The results the three tools wrote into ``folder``."""
    folder = Path(folder)
    located = folder / "ik_model_marker_locations.sto"
    return OpenSimResults(read_mot(folder / "ik.mot"), read_mot(folder / "walk_ik_marker_errors.sto"),
                          read_mot(folder / "inverse_dynamics.sto"),
                          read_trc(folder / "ik_model_markers.trc") if (folder / "ik_model_markers.trc").exists()
                          else None if not located.exists() else None, folder / "scaled.osim")


def _run_tools(folder: Path) -> int:
    # deferred: OpenSim is an optional extra, imported by this child process only
    import opensim

    opensim.Logger.setLevelString("error")      # the shipped model's bone surfaces are absent: one warning each
    tools = {"setup_scale.xml": opensim.ScaleTool, "setup_ik.xml": opensim.InverseKinematicsTool,
             "setup_id.xml": opensim.InverseDynamicsTool}
    for setup, result in TOOLS:
        tool = tools[setup](str(folder / setup))
        ok = tool.run()
        if ok is False or not (folder / result).exists():
            print(f"{setup}: the tool failed (no {result})", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(_run_tools(Path(sys.argv[1])))
