"""Blender side of IKD: property groups, F-curve I/O and thin operators."""

from __future__ import annotations

from . import ops, preview, properties, shape_ops, shape_preview

_modules = (properties, ops, shape_ops, preview, shape_preview)


def register() -> None:
    for module in _modules:
        module.register()


def unregister() -> None:
    for module in reversed(_modules):
        module.unregister()
