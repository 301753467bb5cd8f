"""Shared set-up: a temporary Blender user folder, the extension loaded from the tree, and the
test tiers (``-m core`` collects only the modules that declare the core tier, with Blender's
modules blocked, so tier 1 proves it needs numpy alone)."""

from __future__ import annotations

import ast
import os
import sys
import tempfile
from pathlib import Path

import pytest


def own_blender_user_folder() -> None:
    """A temporary Blender user folder (preferences, extensions), set before bpy is imported.
    An xdist worker inherits the controller's environment, so each worker makes its own: two
    Blenders must not install into, or read preferences from, one folder."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker:
        folder = tempfile.mkdtemp(prefix=f"ikd-blender-user-{worker}-")
        os.environ["BLENDER_USER_RESOURCES"] = folder
    else:
        os.environ.setdefault(
            "BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="ikd-blender-user-")
        )


own_blender_user_folder()

TIERS = ("core", "blender", "packaging", "realdata")
BLENDER_MODULES = ("bpy", "mathutils", "bmesh", "bpy_extras", "gpu", "addon_utils")


def declared_tiers(path: Path) -> set[str]:
    """The tier markers of a test module's top-level ``pytestmark``, read without importing it
    (importing a Blender test module needs bpy)."""
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "pytestmark" for t in node.targets
        ):
            marks = (
                node.value.elts if isinstance(node.value, ast.List | ast.Tuple) else [node.value]
            )
            return {m.attr for m in marks if isinstance(m, ast.Attribute)} & set(TIERS)
    return set()


def core_only(config: pytest.Config) -> bool:
    return config.getoption("markexpr", "") == "core"


def pytest_configure(config: pytest.Config) -> None:
    if core_only(config):
        # Tier 1 must not reach Blender, directly or through scripts/, conftest or operators/.
        for name in BLENDER_MODULES:
            sys.modules[name] = None


def pytest_ignore_collect(collection_path: Path, config: pytest.Config) -> bool | None:
    """Under ``-m core``, a module without the core tier is not even imported."""
    if (
        core_only(config)
        and collection_path.suffix == ".py"
        and collection_path.name.startswith("test_")
    ):
        return "core" not in declared_tiers(collection_path) or None
    return None


_exit_status = 0


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    global _exit_status
    _exit_status = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    """Leave with pytest's status once everything is reported, without the bpy module's own
    shutdown: on 4.5 it hangs for good in a C++ exit destructor once the GPU was used (its
    shader-compilation worker threads are still waiting); see docs/blender_api.md."""
    if sys.modules.get("bpy") is None:
        return
    from scripts.exit_code import leave

    leave(_exit_status)


def load_extension():
    """The repository loaded as package ``ikd`` (as Blender would) and registered once."""
    from scripts.batch import ensure_extension

    ensure_extension()
    return sys.modules["ikd"]


@pytest.fixture(scope="session")
def ikd():
    import bpy  # noqa: F401 - Blender must be importable for these tests

    return load_extension()
