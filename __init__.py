"""IKD: secondary dynamics for keyed animation that still hits the key poses (wiring only)."""

from __future__ import annotations

import atexit

import bpy

from . import operators, ui

_registered = False


def register() -> None:
    global _registered
    operators.register()
    ui.register()
    _registered = True
    if not bpy.app.binary_path:
        # Under the bpy module, Blender's own shutdown runs from an exit hook after Python
        # is gone: a Python UI class still registered then is freed without an interpreter
        # (a crash at exit on 4.2, see docs/blender_api.md). Exit hooks run last-in
        # first-out, so this one, added after bpy's, unregisters IKD first.
        atexit.unregister(_unregister_at_exit)
        atexit.register(_unregister_at_exit)


def unregister() -> None:
    global _registered
    if not _registered:  # already unregistered at exit; Blender may disable it again
        return
    _registered = False
    atexit.unregister(_unregister_at_exit)
    ui.unregister()
    operators.unregister()


def _unregister_at_exit() -> None:
    if _registered:
        unregister()
