"""The import contracts (pyproject.toml [tool.importlinter], run by ``make test``) hold, and would catch a new
upward import, a driver importing an emulator, and a cycle inside a package.

Each breaking case copies the package to a temporary tree, adds one import line to one module, and runs
``lint-imports`` on that tree (first on the path) with the project's own contracts."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("importlinter")

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(src: Path, cwd: Path) -> subprocess.CompletedProcess:
    exe = [str(LINT)] if LINT.exists() else [sys.executable, "-c",
                                             "from importlinter.cli import lint_imports_command as c; c()"]
    env = {**os.environ, "PYTHONPATH": str(src), "NO_COLOR": "1", "COLUMNS": "200"}
    return subprocess.run([*exe, "--no-cache"], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def _tree_with(tmp_path: Path, module: str, line: str) -> Path:
    """A copy of the package and the contracts, with ``line`` appended to ``module`` (a dotted name)."""
    src = tmp_path / "src"
    shutil.copytree(ROOT / "src" / "powersteer", src / "powersteer",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    path = src.joinpath(*module.split(".")).with_suffix(".py")
    assert path.is_file(), path
    path.write_text(path.read_text() + f"\n{line}  # noqa\n")
    return src


def test_the_contracts_are_kept():
    r = _lint(ROOT / "src", ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Contracts: 3 kept, 0 broken." in r.stdout


def test_an_upward_import_from_core_breaks_the_layers_and_core_independence(tmp_path):
    src = _tree_with(tmp_path, "powersteer.core.vectors", "import powersteer.cli")
    r = _lint(src, tmp_path)
    assert r.returncode != 0
    out = r.stdout
    assert "Contracts: 1 kept, 2 broken." in out, out
    assert "Layers: the commands on top, the pure codecs and maths at the bottom BROKEN" in out
    assert "core is pure: it imports nothing else of the project BROKEN" in out
    assert "powersteer.core.vectors -> powersteer.cli" in out


def test_a_driver_importing_an_emulator_breaks_the_layers(tmp_path):
    """devices and emulators sit side by side in one layer, independent of each other."""
    src = _tree_with(tmp_path, "powersteer.devices.variense", "import powersteer.emulators.sensors")
    r = _lint(src, tmp_path)
    assert r.returncode != 0
    assert "Layers: the commands on top, the pure codecs and maths at the bottom BROKEN" in r.stdout
    assert "powersteer.devices.variense -> powersteer.emulators.sensors" in r.stdout


def test_a_cycle_inside_a_package_breaks_the_acyclic_contract(tmp_path):
    """reader.py importing one of its subclasses again (what the device factories' move ended)."""
    src = _tree_with(tmp_path, "powersteer.devices.reader", "import powersteer.devices.robotiq")
    r = _lint(src, tmp_path)
    assert r.returncode != 0
    assert "No cycles between the modules of one package BROKEN" in r.stdout
    assert "powersteer.devices" in r.stdout and ".robotiq -> .reader" in r.stdout


def test_a_stale_ignore_entry_is_an_error(tmp_path):
    """An ignored import that no longer exists fails the run, so the entries go when their imports go."""
    src = _tree_with(tmp_path, "powersteer.core.vectors", "")
    pyproject = tmp_path / "pyproject.toml"
    text = pyproject.read_text()
    layers_end = '  "powersteer.core | powersteer.protocols",\n]\n'
    assert layers_end in text and "\nignored_imports" not in text  # the contracts hold without exceptions
    pyproject.write_text(text.replace(
        layers_end, layers_end + 'ignored_imports = [\n  "powersteer.loop -> powersteer.twin",\n]\n', 1))
    r = _lint(src, tmp_path)
    assert r.returncode != 0
    assert "powersteer.loop -> powersteer.twin" in r.stdout + r.stderr
