"""Function-local imports of project modules only where they defer a heavy optional dependency (or break an import
cycle), each with its reason on the line above: ``# deferred: <why>``."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "mobilebody"
MARK = "# deferred:"


def _is_project_import(node: ast.AST) -> bool:
    if isinstance(node, ast.ImportFrom):
        module = node.module or ""
        return node.level > 0 or module == "mobilebody" or module.startswith("mobilebody.")
    if isinstance(node, ast.Import):
        return any(a.name == "mobilebody" or a.name.startswith("mobilebody.") for a in node.names)
    return False


def local_import_offenders(root: Path = ROOT) -> list[str]:
    """``file:line: import`` of every project import inside a function body that lacks a ``# deferred: <reason>``
    comment on the line directly above it."""
    found = set()
    for path in sorted(root.rglob("*.py")):
        text = path.read_text()
        lines = text.splitlines()
        for function in ast.walk(ast.parse(text, str(path))):
            if not isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(function):
                if not _is_project_import(node):
                    continue
                above = lines[node.lineno - 2].strip() if node.lineno >= 2 else ""
                if not (above.startswith(MARK) and above[len(MARK):].strip()):
                    found.add((str(path.relative_to(root.parent)), node.lineno, lines[node.lineno - 1].strip()))
    return [f"{file}:{line}: {source}" for file, line, source in sorted(found)]


def test_function_local_project_imports_say_why_they_are_deferred():
    offenders = local_import_offenders()
    assert offenders == [], ("function-local imports of project modules without a '# deferred: <reason>' line "
                             "above (move them to the top of the module):\n" + "\n".join(offenders))


def test_the_check_flags_an_unexplained_local_import(tmp_path):
    package = tmp_path / "mobilebody"
    (package / "sub").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "sub" / "mod.py").write_text(
        "from ..errors import MobileBodyError\n"            # top level: fine
        "\n\ndef bare():\n"
        "    from ..io import read_c3d\n"                    # line 5: offends
        "\n\ndef explained():\n"
        "    # deferred: report.summary loads matplotlib\n"
        "    from ..report.summary import table_figure\n"    # explained: fine
        "\n\ndef nested():\n"
        "    def inner():\n"
        "        import mobilebody.trial\n"                  # line 15: offends, reported once
        "    # deferred:\n"
        "    from . import other\n"                          # line 17: a mark without a reason offends
        "\n\ndef third_party():\n"
        "    import exudyn\n")                               # not a project module: fine
    assert local_import_offenders(package) == [
        "mobilebody/sub/mod.py:5: from ..io import read_c3d",
        "mobilebody/sub/mod.py:15: import mobilebody.trial",
        "mobilebody/sub/mod.py:17: from . import other",
    ]
