"""The import-boundary gate: it passes on the tree, and fails on a deliberate violation."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dronet_collect", "collector", "labeling", "firmware_stubs", "formats", "schemas")
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def _contracts() -> list[dict[str, object]]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    contracts: list[dict[str, object]] = config["tool"]["importlinter"]["contracts"]
    return contracts


def _pure_modules_declared() -> set[str]:
    """Modules whose docstring starts with "Pure"."""
    found = set()
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            doc = ast.get_docstring(ast.parse(path.read_text())) or ""
            if doc.startswith("Pure"):
                module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
                found.add(module.removesuffix(".__init__"))
    return found


def _copy_tree(tmp_path: Path) -> Path:
    for package in PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package)
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def _lint(tree: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache"],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )


def test_every_declared_pure_module_is_in_the_contract() -> None:
    (pure,) = [c for c in _contracts() if c["name"] == "pure modules do no I/O"]
    listed = set(pure["source_modules"])  # type: ignore[call-overload]
    assert _pure_modules_declared() <= listed, "add new pure modules to pyproject's contract"
    assert listed <= _pure_modules_declared(), "a listed module no longer says it is pure"


def test_the_tree_passes(tmp_path: Path) -> None:
    result = _lint(_copy_tree(tmp_path))
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.parametrize(
    ("module", "line", "contract"),
    [
        ("firmware_stubs/__init__.py", "import labeling.errors", "layers"),
        ("labeling/__init__.py", "import collector.errors", "layers"),
        ("collector/errors.py", "import dronet_collect.cli", "layers"),
        ("formats/atomic.py", "import labeling.errors", "layers"),
        ("schemas/topics.py", "import collector", "layers"),
        ("schemas/wire.py", "import socket", "pure modules do no I/O"),
        ("schemas/overrides.py", "import mcap", "pure modules do no I/O"),
    ],
)
def test_a_violation_fails(tmp_path: Path, module: str, line: str, contract: str) -> None:
    tree = _copy_tree(tmp_path)
    path = tree / module
    path.write_text(path.read_text() + f"\n{line}  # deliberate violation\n")
    result = _lint(tree)
    assert result.returncode != 0
    assert contract in result.stdout
    assert "BROKEN" in result.stdout


# ---------------------------------------------------------------------------- conventions
SOURCES = (*PACKAGES, "tests", "benchmarks")
MAX_MODULE_DOCSTRING_LINES = 3  # what the module owns, units, invariants; rationale in DESIGN


def _python_files(roots: tuple[str, ...]) -> list[Path]:
    return sorted(p for root in roots for p in (ROOT / root).rglob("*.py"))


def _private_imports(source: str) -> list[str]:
    """``module.name`` of every private name imported from another module (``from m import _x``);
    a private *module* (``from package import _module``) is its package's internal, allowed."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module and not node.level:
            folder = ROOT.joinpath(*node.module.split("."))
            for alias in node.names:
                name = alias.name
                private = name.startswith("_") and not name.startswith("__")
                if private and not any(folder.glob(f"{name}.*")):
                    found.append(f"{node.module}.{name}")
    return found


def _module_docstring_lines(source: str) -> int:
    doc = ast.get_docstring(ast.parse(source), clean=False)
    return len(doc.strip().splitlines()) if doc else 0


def test_no_private_name_is_imported_across_modules() -> None:
    found = {
        str(path.relative_to(ROOT)): names
        for path in _python_files(SOURCES)
        if (names := _private_imports(path.read_text()))
    }
    assert not found, f"make these public in the module that owns them: {found}"


def test_the_private_import_check_catches_one() -> None:
    assert _private_imports("from labeling.recordings.load import _x, y\n") == [
        "labeling.recordings.load._x"
    ]
    assert _private_imports("from collector.camera import _jpegscan\n") == []  # a module
    assert _private_imports("from collector import __version__\n") == []


def test_module_docstrings_are_three_lines_at_most() -> None:
    long = [
        str(path.relative_to(ROOT))
        for path in _python_files(PACKAGES)
        if _module_docstring_lines(path.read_text()) > MAX_MODULE_DOCSTRING_LINES
    ]
    assert not long, f"module docstrings of 1-3 lines (rationale -> docs/DESIGN.md): {long}"


def test_the_docstring_check_counts_lines() -> None:
    assert _module_docstring_lines('"""Pure. One line."""\n') == 1
    assert _module_docstring_lines('"""One.\n\nThree.\nFour.\n"""\nx = 1\n') == 4
