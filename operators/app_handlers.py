"""Adding and removing ``bpy.app.handlers`` entries, as tables of (handler list name, function).

The preview, the shape-key preview, the markers and the overlay each keep a table; adding is
idempotent (a reload of the extension never doubles a handler) and removing takes every copy.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import bpy

HandlerTable = Iterable[tuple[str, Callable]]

# Undo, redo and file loads replace the data wholesale.
RELOADS = ("undo_post", "redo_post", "load_post")


def add(table: HandlerTable) -> None:
    """Append each function to its handler list unless it is there already."""
    for name, function in table:
        handlers = getattr(bpy.app.handlers, name)
        if function not in handlers:
            handlers.append(function)


def remove(table: HandlerTable) -> None:
    """Take each function out of its handler list, every copy of it."""
    for name, function in table:
        handlers = getattr(bpy.app.handlers, name)
        while function in handlers:
            handlers.remove(function)
