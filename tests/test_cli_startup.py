"""CLI start-up (issue 30), checked by structure, not by timing: the parser that ``mobilebody --help`` needs loads
no NumPy, ezc3d or trial readers, the lazy names of ``mobilebody.io`` load their submodule only when used, and
``mobilebody info`` on a C3D trial loads no parser of files it does not read and no package beyond those the
bench's ``INFO_MODULES`` import.  The times themselves are measured by ``bench/bench_startup.py``."""

from __future__ import annotations

import ast
import importlib.util
import subprocess
import sys
from pathlib import Path

HEAVY = ("numpy", "ezc3d", "scipy", "matplotlib", "mobilebody.trial", "mobilebody.io.c3d", "mobilebody.io.opensim",
         "mobilebody.io.vertical")
ROOT = Path(__file__).resolve().parents[1]
TRIAL = ROOT / "data" / "btkdata" / "FunctionalWalk.c3d"
#: `mobilebody info TRIAL`, in the interpreter's own process, so that its ``sys.modules`` can be read after it
INFO = f"from mobilebody.cli import main\nmain(['info', {str(TRIAL)!r}])"
#: what only other commands need: the subject-file and marker-map parsers, the other readers, the stages
NOT_FOR_INFO = ("json", "tomllib", "xml.etree.ElementTree", "scipy", "matplotlib", "mobilebody.io.opensim",
                "mobilebody.pipeline", "mobilebody.preprocess")


def _loaded_after(code: str, modules: tuple[str, ...] = HEAVY) -> list[str]:
    """The ``modules`` (default HEAVY) in ``sys.modules`` after running ``code`` in a fresh interpreter."""
    # the probe prints a repr, not JSON: json is among the modules looked for
    probe = f"import sys\n{code}\nprint([m for m in {modules!r} if m in sys.modules])"
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return ast.literal_eval(result.stdout.splitlines()[-1])


def _packages_after(code: str) -> set[str]:
    """The modules outside the standard library (the project's, NumPy's, ezc3d's) in ``sys.modules`` after running
    ``code`` in a fresh interpreter."""
    probe = f"import sys\n{code}\nprint([m for m in sys.modules if m.split('.')[0] not in sys.stdlib_module_names])"
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return set(ast.literal_eval(result.stdout.splitlines()[-1]))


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


def test_info_on_a_c3d_trial_loads_no_parser_of_files_it_does_not_read():
    assert _loaded_after(INFO, NOT_FOR_INFO) == []


def test_the_bench_imports_the_packages_info_loads():
    spec = importlib.util.spec_from_file_location("bench_startup", ROOT / "bench" / "bench_startup.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    info, imported = _packages_after(INFO), _packages_after(f"import {bench.INFO_MODULES}")
    assert info == imported, (f"info loads {sorted(info - imported)} beyond the bench's INFO_MODULES, which load "
                              f"{sorted(imported - info)} beyond info's")
