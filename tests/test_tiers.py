"""Tier 1: every test module declares its tiers, and ``-m core`` runs without Blender."""

from __future__ import annotations

import configparser
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import TIERS, declared_tiers

pytestmark = pytest.mark.core

TESTS = Path(__file__).resolve().parent
MODULES = sorted(TESTS.glob("test_*.py"))


def collected_modules(tests: Path, *args: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", *args],
        cwd=tests,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    return {line.split("::")[0] for line in out.stdout.splitlines() if "::" in line}


def test_markers_registered_strictly():
    ini = configparser.ConfigParser()
    ini.read(TESTS / "pytest.ini")
    registered = {
        line.split(":")[0].strip() for line in ini["pytest"]["markers"].splitlines() if line.strip()
    }
    assert registered == set(TIERS)
    assert "--strict-markers" in ini["pytest"]["addopts"].split()


@pytest.mark.parametrize("module", MODULES, ids=[m.name for m in MODULES])
def test_module_declares_consistent_tiers(module: Path):
    tiers = declared_tiers(module)
    assert tiers, f"{module.name} needs a pytestmark with one of {TIERS}"
    if "core" in tiers:
        assert tiers == {"core"}, "a core module runs without bpy, so it has no other tier"
    else:
        assert "blender" in tiers, "packaging and real-data tests need bpy as well"


def test_core_selection_collects_exactly_the_core_modules():
    core = {m.name for m in MODULES if "core" in declared_tiers(m)}
    assert {"test_tiers.py", "test_solver.py"} <= core
    assert collected_modules(TESTS, "-m", "core") == core


def test_core_selection_blocks_blender_modules(tmp_path: Path):
    """A core test that reaches bpy fails under ``-m core`` even where bpy is installed."""
    for name in ("conftest.py", "pytest.ini"):
        shutil.copy(TESTS / name, tmp_path / name)
    (tmp_path / "test_probe.py").write_text(
        "import pytest\n\npytestmark = pytest.mark.core\n\n\n"
        "def test_probe():\n    import bpy  # noqa: F401\n"
    )
    # A Blender module imports bpy at the top: under -m core it must not even be imported.
    (tmp_path / "test_blender_probe.py").write_text(
        "import bpy  # noqa: F401\nimport pytest\n\npytestmark = pytest.mark.blender\n\n\n"
        "def test_blender_probe():\n    pass\n"
    )
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "core"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert out.returncode == 1, out.stdout[-2000:]
    assert out.stdout.splitlines()[-1].startswith("1 failed in "), "the Blender probe ran"
    assert "ModuleNotFoundError" in out.stdout and "bpy" in out.stdout
    assert "error" not in out.stdout.lower().replace("modulenotfounderror", "")
