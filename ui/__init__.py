"""Sidebar panels and lists of IKD: armatures (``panels``) and meshes' shape keys
(``shape_panel``)."""

from __future__ import annotations

from . import panels, shape_panel

_modules = (panels, shape_panel)


def register() -> None:
    for module in _modules:
        module.register()


def unregister() -> None:
    for module in reversed(_modules):
        module.unregister()
