"""IKD: secondary dynamics for keyed animation that still hits the key poses (wiring only)."""

from __future__ import annotations

from . import operators, ui


def register() -> None:
    operators.register()
    ui.register()


def unregister() -> None:
    ui.unregister()
    operators.unregister()
