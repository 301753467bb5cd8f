"""Long work shows it is working: the window manager's progress indicator and a status bar
line for the length of a solve or bake (headless, where there is no window, nothing shows)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import bpy


@contextmanager
def progress(
    context: bpy.types.Context, text: str = "IKD working (Blender waits until it is done)"
) -> Iterator[None]:
    """Progress from 0 to 1 around the block; ended however the block ends."""
    wm = getattr(context, "window_manager", None)
    workspace = getattr(context, "workspace", None)
    started = wm is not None and context.window is not None
    if started:
        wm.progress_begin(0.0, 1.0)
        wm.progress_update(0.0)
        if workspace is not None:
            workspace.status_text_set(text)
    try:
        yield
    finally:
        if started:
            wm.progress_update(1.0)
            wm.progress_end()
            if workspace is not None:
                workspace.status_text_set(None)
