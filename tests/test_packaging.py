"""Tier 3: the real extension zip, built by Blender's tool, installed and used."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = [pytest.mark.blender, pytest.mark.packaging]

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory) -> Path:
    sys.path.insert(0, str(ROOT))
    from scripts.build_extension import build

    return build(tmp_path_factory.mktemp("dist"))


def test_zip_holds_the_extension_and_not_the_dev_files(built_zip):
    names = set(zipfile.ZipFile(built_zip).namelist())
    assert {
        "blender_manifest.toml",
        "__init__.py",
        "ikd_addon/solver/solve.py",
        "operators/ops/ikd_ops.py",
        "operators/preview/engine.py",
        "ui/panels.py",
    } <= names
    # What Blender runs, nothing test-only: the demo rigs live with the scripts.
    assert not any("demo_rigs" in n for n in names)
    assert not any(
        n.startswith(
            (
                "tests/",
                "bench/",
                "docs/",
                "scripts/",
                "pipeline/",
                ".ci/",
                ".venv",
                "requirements",
                "Makefile",
            )
        )
        for n in names
    )


def test_installed_zip_solves_in_an_isolated_user_folder(built_zip):
    out = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "installed_solve.py"), str(built_zip)],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["install"] == ["FINISHED"]
    assert result["enabled"]
    assert result["module"].startswith("bl_ext.user_default.ikd.")
    assert result["solve"] == ["FINISHED"]
    assert result["status"] == "CONVERGED"
    assert result["error"] < 1e-4
    assert result["installed_manifests"], "the zip must be unpacked in the isolated folder"


def test_run_py_runs_the_suite_with_the_bpy_python():
    """``tests/run.py`` as a Blender binary would run it, here with the venv's python."""
    out = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "run.py"), "-k", "held_pose or clear_restores"],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "passed" in out.stdout
    failing = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "run.py"), "-k", "no_such_test_name"],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
        cwd=ROOT,
    )
    assert failing.returncode != 0, "no test collected must not look like success"
