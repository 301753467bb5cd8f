"""Sidebar panels and lists of IKD (armatures: ``panels``; meshes' shape keys:
``shape_panel``), the viewport overlay and the timeline drawing."""

from __future__ import annotations

from . import collision_panel, overlay, panels, shape_panel, timeline

_modules = (panels, collision_panel, shape_panel, overlay, timeline)


def register() -> None:
    for module in _modules:
        module.register()


def unregister() -> None:
    for module in reversed(_modules):
        module.unregister()
