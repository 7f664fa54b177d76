"""The package's shape, held by tests: small files, short functions, imports down the layers.

Issue 27 laid the source out in packages that show its layers and asked that it stay so: no
source file over 800 lines, no function over 80, and no import running back up a layer or
round a circle. Left to review alone these erode one commit at a time; here each is a test that
names every offender and its size.

- Files: every Python file under ``src/``, counted in lines.
- Functions: every function and method (nested ones too, on their own and inside the one around
  them), from its ``def`` line to its last line, without its docstring (decorators are not
  counted), measured with :mod:`ast`.
- Imports: the contracts in ``pyproject.toml``'s ``[tool.importlinter]`` (the layers, and no
  cycle among the modules of a package), checked by import-linter on the source beside this
  file, the same check as CI's ``lint-imports``.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
MAX_FILE_LINES = 800
MAX_FUNCTION_LINES = 80


def _sources() -> list[Path]:
    return sorted(p for p in SRC.rglob("*.py") if "__pycache__" not in p.parts)


def _function_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines from ``def`` to the function's last line, less its docstring's."""
    size = node.end_lineno - node.lineno + 1
    first = node.body[0]
    if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
            and isinstance(first.value.value, str)):
        size -= first.end_lineno - first.lineno + 1
    return size


def _long_functions(path: Path) -> list[str]:
    """``file:line name (N lines)`` for each function in ``path`` over the limit."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            size = _function_lines(node)
            if size > MAX_FUNCTION_LINES:
                owner = parents.get(node)
                name = f"{owner.name}.{node.name}" if isinstance(owner, ast.ClassDef) else node.name
                found.append(f"{path.relative_to(ROOT)}:{node.lineno} {name} ({size} lines)")
    return found


def test_source_files_are_at_most_800_lines():
    sizes = {p: len(p.read_text(encoding="utf-8").splitlines()) for p in _sources()}
    long = [f"{p.relative_to(ROOT)} ({n} lines)" for p, n in sizes.items() if n > MAX_FILE_LINES]
    assert sizes, f"no Python source found under {SRC}"
    if long:
        pytest.fail(f"{len(long)} source file(s) over {MAX_FILE_LINES} lines:\n  "
                    + "\n  ".join(long), pytrace=False)


def test_functions_are_at_most_80_lines_without_their_docstring():
    long = [entry for p in _sources() for entry in _long_functions(p)]
    if long:
        pytest.fail(f"{len(long)} function(s) over {MAX_FUNCTION_LINES} lines (docstring not "
                    "counted):\n  " + "\n  ".join(long), pytrace=False)


def test_import_contracts_hold():
    """import-linter on this tree's ``src`` (put first on the path, whatever is installed) with
    this tree's ``pyproject.toml``; its report is the failure message."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), *filter(None, [env.get("PYTHONPATH")])])
    run = subprocess.run(
        [sys.executable, "-c", "from importlinter.cli import lint_imports_command as main; main()",
         "--no-cache", "--no-logo", str(ROOT / "pyproject.toml")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    report = run.stdout + run.stderr
    if run.returncode != 0:
        pytest.fail(f"import contracts broken (exit {run.returncode}):\n{report}", pytrace=False)
