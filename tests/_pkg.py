"""Import modules of the extension as the package ``ikd``, the way Blender loads it.

Modules under ``operators/`` use relative imports (``from ..ikd_addon import ...``), so they need
the repository loaded as a package; ``conftest.load_extension`` does that once per session.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from conftest import load_extension


def import_extension_module(name: str) -> ModuleType:
    """``import_extension_module("operators.curves.fcurve_io")`` imports ``ikd.operators...``."""
    load_extension()
    return importlib.import_module(f"ikd.{name}")
