"""Leaving a script with its exit code, under the bpy module or inside a Blender binary."""

from __future__ import annotations

import os
import sys


def leave(code: int) -> None:
    """Exit with ``code``, without Blender's own shutdown where bpy is loaded: inside a Blender
    binary, ``sys.exit`` would give Blender's own code; under the bpy module, its exit hangs
    on 4.5 once the GPU was used (a render, an offscreen draw) and crashed on 4.2 with Python
    handlers registered. Nothing is left to save by then."""
    sys.stdout.flush()
    sys.stderr.flush()
    if sys.modules.get("bpy") is not None:
        os._exit(code)
    sys.exit(code)
