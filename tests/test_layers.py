"""The package layers: autopilot <- comms <- vehicle_sim <- fleet, no cycles, no imports
hidden in functions.

The contracts are import-linter's, in ``pyproject.toml`` (``[tool.importlinter]``); CI runs
``lint-imports`` and so does this test. A deliberate upward import in a copy of the tree
shows that the contract catches one.
"""
from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("autopilot", "comms", "vehicle_sim", "fleet")
LINT = Path(sys.executable).with_name("lint-imports")

pytestmark = pytest.mark.skipif(not LINT.exists(), reason="import-linter not installed")


def _lint(cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(cwd))
    return subprocess.run([str(LINT), "--no-cache"], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def test_the_tree_keeps_every_import_contract():
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "Contracts: 4 kept, 0 broken." in r.stdout, r.stdout[-2000:]


def test_a_deliberate_upward_import_breaks_the_layers_contract(tmp_path):
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, tmp_path / pkg,
                        ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / "autopilot" / "types.py"
    target.write_text(target.read_text() + "\nfrom fleet import report  # upward, on purpose\n")
    r = _lint(tmp_path)
    assert r.returncode == 1, r.stdout[-2000:]
    assert "fleet > vehicle_sim > comms > autopilot BROKEN" in r.stdout, r.stdout[-2000:]
    # the offending line is named (and, through fleet.report, autopilot now reaches
    # matplotlib: the no-I/O contract breaks too)
    assert "- autopilot.types -> fleet.report (l." in r.stdout, r.stdout[-2000:]
    assert "plotting BROKEN" in r.stdout


#: The imports allowed inside a function are lazy ones, for a reason that is not a cycle,
#: written on the line or in the comment block right above the function's imports (the
#: word "lazy" and why).
def _has_reason(lines: list[str], lineno: int) -> bool:
    i = lineno - 1
    if "lazy" in lines[i].lower():
        return True
    i -= 1
    while i >= 0 and lines[i].strip().startswith(("#", "from ", "import ")):
        if lines[i].strip().startswith("#") and "lazy" in lines[i].lower():
            return True
        i -= 1
    return False


def _function_imports() -> list[tuple[str, int, str, bool]]:
    found = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            src = path.read_text()
            lines = src.splitlines()
            tree = ast.parse(src)
            for fn in ast.walk(tree):
                if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    continue
                for node in ast.walk(fn):
                    if isinstance(node, (ast.Import, ast.ImportFrom)):
                        found.append((str(path.relative_to(ROOT)), node.lineno,
                                      lines[node.lineno - 1],
                                      _has_reason(lines, node.lineno)))
    return found


def test_no_import_inside_a_function_without_a_written_reason():
    found = _function_imports()
    bad = [f"{f}:{n}: {line.strip()}" for f, n, line, ok in found if not ok]
    assert not bad, ("imports inside functions (move them to the module top, or move the "
                     "shared piece down a layer; a lazy import needs a comment saying "
                     "'lazy' and why):\n" + "\n".join(bad))
    # the few lazy ones are few (matplotlib for the plots, scipy's spline for waypoints)
    assert len(found) <= 4, found
