"""Import modules of the extension as the package ``ikd`` (relative imports need a package).

Tests run with the repo root on ``sys.path`` (``pythonpath = ..``), so ``ikd_addon`` is also a
top-level package there; modules under ``operators/`` use ``from ..ikd_addon import ...`` and so
need a parent package. This registers the repo root as package ``ikd`` without executing its
``__init__.py`` (which registers Blender classes), then imports ``ikd.<name>``.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

REPO_ROOT = Path(__file__).resolve().parent.parent


def import_extension_module(name: str) -> ModuleType:
    """``import_extension_module("operators.fcurve_io")`` -> module ``ikd.operators.fcurve_io``."""
    if "ikd" not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            "ikd", REPO_ROOT / "__init__.py", submodule_search_locations=[str(REPO_ROOT)]
        )
        assert spec is not None
        sys.modules["ikd"] = importlib.util.module_from_spec(spec)
    return importlib.import_module(f"ikd.{name}")
