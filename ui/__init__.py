"""Sidebar panel and constraint list, viewport overlay and timeline drawing of IKD."""

from __future__ import annotations

from . import overlay, panels, timeline

_modules = (panels, overlay, timeline)


def register() -> None:
    for module in _modules:
        module.register()


def unregister() -> None:
    for module in reversed(_modules):
        module.unregister()
