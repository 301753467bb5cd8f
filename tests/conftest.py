"""Shared set-up: a temporary Blender user folder, and the extension loaded from the tree."""

from __future__ import annotations

import os
import sys
import tempfile

import pytest

os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="ikd-blender-user-"))


def load_extension():
    """The repository loaded as package ``ikd`` (as Blender would) and registered once."""
    from scripts.batch import ensure_extension

    ensure_extension()
    return sys.modules["ikd"]


@pytest.fixture(scope="session")
def ikd():
    import bpy  # noqa: F401 - Blender must be importable for these tests

    return load_extension()
