"""Blender side of IKD: property groups, F-curve I/O and thin operators."""

from __future__ import annotations

from . import markers, ops, preview, properties, shape_ops, shape_preview, timeline_ops

_modules = (properties, ops, shape_ops, timeline_ops, preview, shape_preview, markers)


def register() -> None:
    for module in _modules:
        module.register()


def unregister() -> None:
    for module in reversed(_modules):
        module.unregister()
