"""Layers hold: no module imports from a higher layer (function-local imports included), no circles between
subpackages, io stays light, and each CLI command opens each input file once."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "mobilebody"

#: the data flow, bottom up: a module may import its own layer and those below
LAYERS = (("errors",), ("constants", "subject", "threads"), ("trial",), ("io", "datasets"), ("preprocess",),
          ("kinematics",), ("model",), ("mri",), ("synthetic",), ("pipeline",), ("report",), ("validation",), ("cli",))
RANK = {name: rank for rank, names in enumerate(LAYERS) for name in names}


def _unit(module: str) -> str:
    """The layer unit of a dotted module name: its subpackage, or the top-level module itself."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def project_imports(root: Path = ROOT) -> list[tuple[str, str, int]]:
    """(importing module, imported module, line) for every import of a project module, anywhere in a file."""
    found = []
    for path in sorted(root.rglob("*.py")):
        parts = ("mobilebody",) + path.relative_to(root).with_suffix("").parts
        is_package = parts[-1] == "__init__"
        module = ".".join(parts[:-1] if is_package else parts)
        package = parts[:-1] if is_package else parts[:-1]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = list(package[:len(package) - node.level + 1])
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                if target.startswith("mobilebody"):
                    # `from . import x` imports the submodule x when there is one, else a name of the package
                    folder = root.joinpath(*target.split(".")[1:])
                    names = [f"{target}.{a.name}" if (folder / a.name).is_dir()
                             or (folder / f"{a.name}.py").is_file() else target for a in node.names] \
                        if node.module is None else [target]
                    found += [(module, name, node.lineno) for name in names]
            elif isinstance(node, ast.Import):
                found += [(module, a.name, node.lineno) for a in node.names if a.name.startswith("mobilebody")]
    return found


def layer_violations(imports) -> list[str]:
    bad = []
    for module, target, line in imports:
        a, b = _unit(module), _unit(target)
        if a == b or a == "__init__" or b == "__init__":
            continue
        if a not in RANK or b not in RANK:
            bad.append(f"{module}:{line} imports {target}: {a if a not in RANK else b} has no layer in LAYERS")
        elif RANK[b] > RANK[a]:
            bad.append(f"{module}:{line} imports {target} from a higher layer ({b} above {a})")
    return bad


def subpackage_cycles(imports) -> list[tuple[str, ...]]:
    graph: dict[str, set[str]] = {}
    for module, target, _ in imports:
        a, b = _unit(module), _unit(target)
        if a != b:
            graph.setdefault(a, set()).add(b)
    cycles, state = [], {}

    def visit(node, stack):
        state[node] = "open"
        for nxt in graph.get(node, ()):
            if state.get(nxt) == "open":
                cycles.append(tuple(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"

    for node in list(graph):
        if node not in state:
            visit(node, [node])
    return cycles


def test_every_module_has_a_layer_and_imports_only_downward():
    imports = project_imports()
    assert len(imports) > 100                      # the parser sees the project's imports
    assert layer_violations(imports) == []
    assert subpackage_cycles(imports) == []


def test_the_check_fails_on_an_upward_import(tmp_path):
    copy = tmp_path / "mobilebody"
    shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns("__pycache__"))
    target = copy / "kinematics" / "frames.py"
    target.write_text(target.read_text() + "\n\ndef _late():\n    from ..pipeline import process\n")
    violations = layer_violations(project_imports(copy))
    assert any("mobilebody.kinematics.frames" in v and "mobilebody.pipeline" in v for v in violations)
    assert subpackage_cycles(project_imports(copy))      # pipeline imports kinematics: a circle too


def test_io_imports_stay_light():
    code = ("import sys, mobilebody.io, mobilebody.trial; "
            "print(','.join(m for m in ('matplotlib', 'exudyn', 'cv2', 'filterpy') if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == ""


@pytest.mark.skipif(shutil.which("strace") is None, reason="needs strace")
def test_kinematics_opens_each_input_once(tmp_path):
    from conftest import DATA

    motion, static = DATA / "pycgm/Movement_trial.c3d", DATA / "pycgm/Static_trial.c3d"
    subject = DATA / "pycgm/Test.vsk"
    log = tmp_path / "strace.log"
    command = ["strace", "-f", "-e", "trace=openat", "-o", str(log), sys.executable, "-m", "mobilebody.cli",
               "kinematics", str(motion), "--static", str(static), "--subject", str(subject), "--out",
               str(tmp_path / "out")]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0 and "PTRACE" in (result.stderr + log.read_text() if log.exists() else result.stderr):
        pytest.skip("ptrace is not permitted here")
    assert result.returncode == 0, result.stderr
    opened = log.read_text()
    for path in (motion, static, subject):
        assert opened.count(f'"{path}"') == 1, (path, [line for line in opened.splitlines() if str(path) in line])


#: the longest function body a reader should have to hold at once (issue 22)
MAX_FUNCTION_LINES = 80


def test_functions_are_of_a_readable_size():
    """No function is longer than 80 lines, its docstring aside (a long docstring explains; it is not code)."""
    long = []
    for path in sorted(ROOT.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            lines = node.end_lineno - node.lineno + 1
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and \
                    isinstance(first.value.value, str):
                lines -= first.end_lineno - first.lineno + 1
            if lines > MAX_FUNCTION_LINES:
                long.append(f"{path.relative_to(ROOT.parent)}:{node.lineno} {node.name} ({lines} lines)")
    assert not long, long
