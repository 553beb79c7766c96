"""CLI start-up (issue 30), checked by structure, not by timing: the parser that ``mobilebody --help`` needs loads
no NumPy, ezc3d or trial readers, and the lazy names of ``mobilebody.io`` load their submodule only when used.
The times themselves are measured by ``bench/bench_startup.py``."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("numpy", "ezc3d", "scipy", "matplotlib", "mobilebody.trial", "mobilebody.io.c3d", "mobilebody.io.opensim",
         "mobilebody.io.vertical")


def _loaded_after(code: str) -> list[str]:
    """The HEAVY modules in ``sys.modules`` after running ``code`` in a fresh interpreter."""
    probe = f"import sys, json\n{code}\nprint(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return json.loads(result.stdout.splitlines()[-1])


def test_importing_the_cli_loads_no_numpy_or_ezc3d():
    assert _loaded_after("import mobilebody.cli") == []


def test_building_the_parser_loads_no_numpy_or_ezc3d():
    assert _loaded_after("from mobilebody.cli import build_parser; build_parser().format_help()") == []


def test_help_exits_0_and_lists_the_commands():
    result = subprocess.run([sys.executable, "-m", "mobilebody.cli", "--help"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "info" in result.stdout and "kinematics" in result.stdout


def test_io_submodules_do_not_load_the_readers():
    assert _loaded_after("import mobilebody.io, mobilebody.io.marker_maps, mobilebody.io._atomic") == []
    assert "ezc3d" not in _loaded_after("import mobilebody.io.vertical")


def test_io_names_load_on_first_use():
    code = ("import mobilebody.io as io\n"
            "assert set(io.__all__) <= set(dir(io))\n"
            "from mobilebody.io import read_mot\n"
            "assert io.read_mot is read_mot and 'read_mot' in vars(io)")
    loaded = _loaded_after(code)
    assert "mobilebody.io.opensim" in loaded and "ezc3d" not in loaded
    result = subprocess.run([sys.executable, "-c", "import mobilebody.io; mobilebody.io.no_such_name"],
                            capture_output=True, text=True)
    assert result.returncode != 0 and "AttributeError" in result.stderr
