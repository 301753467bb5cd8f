"""Each constraint's frame and bell span drawn in the Timeline and Dope Sheet (the active
constraint's frame brighter), for the active armature. No handler in background mode."""

from __future__ import annotations

import bpy
import gpu
from gpu_extras.batch import batch_for_shader

from ..ikd_addon.overlay_geometry import timeline_geometry
from ..operators.checks.context import armature_or_none
from ..operators.preview.overlay_data import overlay_constraints

COLOURS = {
    "spans": (0.2, 0.5, 1.0, 0.12),
    "lines": (0.2, 0.5, 1.0, 0.7),
    "active": (0.35, 0.75, 1.0, 1.0),
}

_handle = None


def draw_geometry(
    geometry: dict, viewport_size: tuple[float, float], line_width: float = 2.0
) -> None:
    """Spans as translucent rectangles, frames as lines, in the region's view coordinates."""
    gpu.state.blend_set("ALPHA")
    if len(geometry["spans"]):
        shader = gpu.shader.from_builtin("UNIFORM_COLOR")
        shader.bind()
        shader.uniform_float("color", COLOURS["spans"])
        batch_for_shader(shader, "TRIS", {"pos": _3d(geometry["spans"])}).draw(shader)
    shader = gpu.shader.from_builtin("POLYLINE_UNIFORM_COLOR")
    shader.bind()
    shader.uniform_float("viewportSize", viewport_size)
    shader.uniform_float("lineWidth", line_width)
    for layer in ("lines", "active"):
        if len(geometry[layer]):
            shader.uniform_float("color", COLOURS[layer])
            batch_for_shader(shader, "LINES", {"pos": _3d(geometry[layer])}).draw(shader)
    gpu.state.blend_set("NONE")


def _3d(points) -> list:
    """(frame, y) points with z = 0, as the 3D built-in shaders take them."""
    return [(float(x), float(y), 0.0) for x, y in points]


def draw_timeline() -> None:
    """The Dope Sheet / Timeline draw handler (POST_VIEW: x is in frames)."""
    context = bpy.context
    obj = armature_or_none(context)
    if obj is None or not len(obj.ikd.constraints):
        return
    region = context.region
    _, bottom = region.view2d.region_to_view(0, 0)
    _, top = region.view2d.region_to_view(0, region.height)
    draw_geometry(
        timeline_geometry(overlay_constraints(obj, context.scene), bottom, top),
        (float(region.width), float(region.height)),
    )


def add_handlers() -> None:
    global _handle
    if _handle is None:
        _handle = bpy.types.SpaceDopeSheetEditor.draw_handler_add(
            draw_timeline, (), "WINDOW", "POST_VIEW"
        )


def remove_handlers() -> None:
    global _handle
    if _handle is not None:
        bpy.types.SpaceDopeSheetEditor.draw_handler_remove(_handle, "WINDOW")
        _handle = None


def handler_added() -> bool:
    return _handle is not None


def register() -> None:
    if not bpy.app.background:
        add_handlers()


def unregister() -> None:
    remove_handlers()
