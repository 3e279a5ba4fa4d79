"""The habits that keep the layout right (issue 15, docs/architecture.md), checked by the test
suite so that CI fails on a violation: ruff (lint and format), mypy (strict on the planner and
the file formats), import-linter (the layers, a planner without I/O, no cycles), the MAVLink 2
switch in one place, and modules of a readable size.

The tools are pinned in the ``test`` extra (pyproject.toml), so a new release of one cannot
fail the suite on a rule we never chose; their configuration is in pyproject.toml.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "groundstation"
SOURCES = ["groundstation", "tests", "scripts"]

# A module longer than this says why at its top, in a docstring line starting with this marker.
MAX_MODULE_LINES = 500
LONG_MODULE_MARKER = "Why this module is long:"


def run_tool(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=600)


def report(result: subprocess.CompletedProcess) -> str:
    return f"exit {result.returncode}\n{result.stdout[-6000:]}\n{result.stderr[-3000:]}"


def test_ruff_finds_nothing_to_lint():
    result = run_tool("-m", "ruff", "check", "--no-cache", *SOURCES)
    assert result.returncode == 0, report(result)


def test_the_code_is_formatted_as_ruff_formats_it():
    result = run_tool("-m", "ruff", "format", "--check", "--no-cache", *SOURCES)
    assert result.returncode == 0, report(result)


def test_mypy_finds_no_type_error():
    # strict on groundstation.planning.*, trajectory, mission, show, fields, endpoints, errors
    result = run_tool("-m", "mypy", "--no-incremental", "--cache-dir", "/dev/null")
    assert result.returncode == 0, report(result)
    assert "Success: no issues found" in result.stdout, report(result)


def test_the_import_contracts_hold():
    # the layers, a planner that imports no I/O library, no import cycle between siblings
    result = run_tool(
        "-c",
        "import sys; from importlinter.cli import lint_imports_command; sys.exit(lint_imports_command())",
        "--no-cache",
    )
    assert result.returncode == 0, report(result)
    assert "0 broken" in result.stdout, report(result)


def module_docstring(path: Path) -> str:
    return ast.get_docstring(ast.parse(path.read_text())) or ""


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_module_says_what_it_owns_and_a_long_one_says_why(path):
    lines = len(path.read_text().splitlines())
    doc = module_docstring(path)
    assert doc or path.name == "__main__.py", f"{path.relative_to(ROOT)} has no module docstring"
    if lines > MAX_MODULE_LINES:
        assert LONG_MODULE_MARKER in doc, (
            f"{path.relative_to(ROOT)} has {lines} lines (> {MAX_MODULE_LINES}): split it, or say why "
            f"at its top in a docstring line starting '{LONG_MODULE_MARKER}'"
        )


def test_mavlink2_is_switched_on_in_one_place():
    setters = [path.relative_to(ROOT).as_posix() for path in PACKAGE.rglob("*.py") if "MAVLINK20" in path.read_text()]
    assert setters == ["groundstation/wire.py"]


@pytest.mark.parametrize("path", sorted((ROOT / "scripts").glob("*.py")), ids=lambda p: p.name)
def test_every_script_still_imports_what_it_uses(path):
    # the benchmarks and generators are not run by the suite, but a moved name must not break them
    result = run_tool("-c", f"import runpy; runpy.run_path({str(path)!r}, run_name='imported')")
    assert result.returncode == 0, report(result)
