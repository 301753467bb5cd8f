"""Leaving a script with its exit code, under the bpy module or inside a Blender binary."""

from __future__ import annotations

import sys


def leave(code: int) -> None:
    """Exit with ``code``; inside a Blender binary, ``sys.exit`` would give Blender's own code."""
    sys.stdout.flush()
    bpy_module = sys.modules.get("bpy")
    if bpy_module is not None and bpy_module.app.binary_path:
        import os

        os._exit(code)
    sys.exit(code)
