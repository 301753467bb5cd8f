"""The extension the batch command runs: the installed copy if one is enabled, else this
checkout's; and its modules by name, whichever copy that is."""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def ensure_extension() -> None:
    """Register IKD from this checkout if no installed copy provides it."""
    import bpy

    if hasattr(bpy.types.Object, "ikd"):
        return
    module = sys.modules.get("ikd")
    if module is None:
        spec = importlib.util.spec_from_file_location(
            "ikd", ROOT / "__init__.py", submodule_search_locations=[str(ROOT)]
        )
        module = importlib.util.module_from_spec(spec)
        sys.modules["ikd"] = module
        spec.loader.exec_module(module)
    module.register()  # under the bpy module it unregisters itself before Blender's exit


def _operators_package() -> str:
    """The package of the registered operators (``ikd.operators``, or
    ``bl_ext.<repo>.ikd.operators`` for an installed copy)."""
    import bpy

    return bpy.types.IKD_OT_solve.__module__.split(".operators.")[0] + ".operators"


def operators(name: str):
    """A module of the registered extension's operators package."""
    return importlib.import_module(f"{_operators_package()}.{name}")


def core(name: str):
    """A module of the registered extension's core (``ikd_addon``, beside the operators)."""
    return importlib.import_module(f"{_operators_package().rsplit('.', 1)[0]}.ikd_addon.{name}")
