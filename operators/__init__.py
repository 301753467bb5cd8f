"""Blender side of IKD: property groups, F-curve I/O and thin operators."""

from __future__ import annotations

from . import ops, preview, properties

_modules = (properties, ops, preview)


def register() -> None:
    for module in _modules:
        module.register()


def unregister() -> None:
    for module in reversed(_modules):
        module.unregister()
