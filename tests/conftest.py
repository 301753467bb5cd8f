"""Shared set-up: a temporary Blender user folder, and the extension loaded from the tree."""

from __future__ import annotations

import importlib.util
import os
import sys
import tempfile
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="ikd-blender-user-"))


def load_extension():
    """Import the repository as package ``ikd`` (as Blender would) and register it once."""
    module = sys.modules.get("ikd")
    if module is not None and getattr(module, "_ikd_registered", False):
        return module
    spec = importlib.util.spec_from_file_location(
        "ikd", REPO_ROOT / "__init__.py", submodule_search_locations=[str(REPO_ROOT)])
    module = importlib.util.module_from_spec(spec)
    sys.modules["ikd"] = module
    spec.loader.exec_module(module)
    module.register()
    module._ikd_registered = True
    return module


@pytest.fixture(scope="session")
def ikd():
    import bpy  # noqa: F401 - Blender must be importable for these tests

    return load_extension()
