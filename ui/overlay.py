"""The viewport overlay of the active armature: each constrained bone's keyed path (grey), its
KD path before the solve (orange) and after it (blue), the part under each bell (thick),
the targets and the solved tail at each constraint frame; the armature's colliders, its bones'
collision capsules and a cross at each contact at the current frame; and a line of text while
the live preview of the active armature is stopped by an error (``outcomes.stopped_preview``).

The geometry is computed once (``operators.overlay_data``) and kept as GPU batches until keys,
settings or constraints change; a redraw only binds a shader and draws a few batches. No
handler is added in background mode (there is no viewport to draw into)."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import blf
import bpy
import gpu
import numpy as np
from bpy.app.handlers import persistent
from gpu_extras.batch import batch_for_shader

from ..ikd_addon.overlay_geometry import OverlayGeometry
from ..operators import app_handlers
from ..operators.checks.context import armature_or_none
from ..operators.preview.collider_overlay import collider_overlay
from ..operators.preview.overlay_data import overlay_geometry
from .outcomes import stopped_preview

log = logging.getLogger(__name__)

COLOURS = {
    "kinematic": (0.55, 0.55, 0.55, 0.9),
    "before": (0.95, 0.5, 0.1, 0.9),
    "after": (0.2, 0.5, 1.0, 1.0),
    "span": (0.35, 0.75, 1.0, 1.0),
    "target": (1.0, 0.2, 0.2, 1.0),
    "contact": (0.2, 0.5, 1.0, 1.0),
    "colliders": (0.3, 0.85, 0.45, 0.8),
    "capsules": (0.95, 0.8, 0.3, 0.8),
    "touching": (1.0, 0.15, 0.15, 1.0),
}
SPAN_WIDTH = 4.0
POINT_SIZE = 8.0


@dataclass
class Batches:
    """GPU batches of one armature's overlay, by layer."""

    lines: dict[str, object]
    points: dict[str, object]


_cache: dict[str, Batches] = {}
# The colliders' batch of an armature and the frame it shows (None: nothing to draw).
_collider_cache: dict[str, tuple[float, object | None]] = {}
_handle = None
_text_handle = None
NOTICE_COLOUR = (1.0, 0.45, 0.3, 1.0)


def invalidate() -> None:
    _cache.clear()
    _collider_cache.clear()


def path_shader():
    return gpu.shader.from_builtin("FLAT_COLOR")


def line_shader():
    return gpu.shader.from_builtin("POLYLINE_UNIFORM_COLOR")


def point_shader():
    # UNIFORM_COLOR drawn as POINTS: POINT_UNIFORM_COLOR is not in Blender 4.2.
    return gpu.shader.from_builtin("UNIFORM_COLOR")


_PATH_LAYERS = ("kinematic", "before", "after")
_COLLIDER_LAYERS = ("colliders", "capsules", "touching")


def _coloured_lines(lines: dict[str, np.ndarray], layers: tuple[str, ...]):
    """One batch of one-pixel lines with a colour per vertex for ``layers`` (None: empty)."""
    parts = [(lines[k], COLOURS[k]) for k in layers if len(lines.get(k, ()))]
    if not parts:
        return None
    pos = np.concatenate([p for p, _ in parts]).astype("float32")
    colour = np.concatenate([np.tile(np.array(c, "float32"), (len(p), 1)) for p, c in parts])
    return batch_for_shader(path_shader(), "LINES", {"pos": pos, "color": colour})


def make_collider_batch(geometry: OverlayGeometry):
    """The colliders, capsules and contact crosses as one batch (None: nothing to draw)."""
    return _coloured_lines(geometry.lines, _COLLIDER_LAYERS)


def draw_collider_batch(batch) -> None:
    gpu.state.blend_set("ALPHA")
    gpu.state.depth_test_set("NONE")
    shader = path_shader()
    shader.bind()
    batch.draw(shader)
    gpu.state.blend_set("NONE")


def collider_batch_for(obj: bpy.types.Object, scene: bpy.types.Scene):
    frame = float(scene.frame_current)
    cached = _collider_cache.get(obj.name)
    if cached is None or cached[0] != frame:
        cached = (frame, make_collider_batch(collider_overlay(obj, scene)))
        _collider_cache[obj.name] = cached
    return cached[1]


def make_batches(geometry: OverlayGeometry) -> Batches:
    """Batches for every non-empty layer (needs a GPU context). The three paths share one
    batch of one-pixel lines with a colour per vertex (one draw call; wide lines cost several
    times more to rasterise); the bell spans are wide lines of their own."""
    lines: dict[str, object] = {}
    paths = _coloured_lines(geometry.lines, _PATH_LAYERS)
    if paths is not None:
        lines["paths"] = paths
    if len(geometry.lines.get("span", ())):
        lines["span"] = batch_for_shader(
            line_shader(), "LINES", {"pos": geometry.lines["span"].astype("float32")}
        )
    points = point_shader()
    return Batches(
        lines,
        {
            k: batch_for_shader(points, "POINTS", {"pos": v.astype("float32")})
            for k, v in geometry.points.items()
            if len(v)
        },
    )


def draw_batches(batches: Batches, viewport_size: tuple[float, float]) -> None:
    """Draw the layers with the current view and projection matrices."""
    gpu.state.blend_set("ALPHA")
    gpu.state.depth_test_set("NONE")
    paths = batches.lines.get("paths")
    if paths is not None:
        shader = path_shader()
        shader.bind()
        paths.draw(shader)
    span = batches.lines.get("span")
    if span is not None:
        shader = line_shader()
        shader.bind()
        shader.uniform_float("viewportSize", viewport_size)
        shader.uniform_float("lineWidth", SPAN_WIDTH)
        shader.uniform_float("color", COLOURS["span"])
        span.draw(shader)
    if batches.points:
        gpu.state.point_size_set(POINT_SIZE)
        shader = point_shader()
        shader.bind()
        for layer, batch in batches.points.items():
            shader.uniform_float("color", COLOURS[layer])
            batch.draw(shader)
    gpu.state.blend_set("NONE")


def batches_for(obj: bpy.types.Object, scene: bpy.types.Scene) -> Batches:
    batches = _cache.get(obj.name)
    if batches is None:
        batches = make_batches(overlay_geometry(obj, scene))
        _cache[obj.name] = batches
    return batches


def draw_viewport() -> None:
    """The draw handler of the 3D view (POST_VIEW)."""
    context = bpy.context
    obj = armature_or_none(context)
    if obj is None:
        return
    if obj.ikd.show_colliders:
        try:
            colliders = collider_batch_for(obj, context.scene)
        except Exception as exc:  # a broken overlay must never break the viewport
            log.warning("IKD collider overlay of %s: %s", obj.name, exc)
            colliders = None
            _collider_cache[obj.name] = (float(context.scene.frame_current), None)
        if colliders is not None:
            draw_collider_batch(colliders)
    if not obj.ikd.show_overlay:
        return
    try:
        batches = batches_for(obj, context.scene)
    except Exception as exc:  # a broken overlay must never break the viewport
        log.warning("IKD overlay of %s: %s", obj.name, exc)
        _cache[obj.name] = Batches({}, {})
        return
    region = context.region
    draw_batches(batches, (float(region.width), float(region.height)))


def draw_notice() -> None:
    """The text draw handler of the 3D view (POST_PIXEL): a stopped preview says so, or the
    viewport would show the keyed motion silently."""
    context = bpy.context
    line = stopped_preview(armature_or_none(context))
    if line is None:
        return
    font = 0
    blf.size(font, 13.0)
    blf.color(font, *NOTICE_COLOUR)
    blf.position(font, 20.0, 40.0, 0.0)
    blf.draw(font, line)


@persistent
def on_depsgraph_update(scene: bpy.types.Scene, depsgraph) -> None:
    """Keys, settings, constraints or targets changed: rebuild the overlay at the next draw."""
    if not _cache and not _collider_cache:
        return
    for update in depsgraph.updates:
        if isinstance(update.id, bpy.types.Action | bpy.types.Object):
            invalidate()
            return


@persistent
def on_data_reloaded(*_args: object) -> None:
    invalidate()


def register() -> None:
    if not bpy.app.background:
        add_handlers()


def unregister() -> None:
    remove_handlers()


def _handlers() -> tuple:
    return (
        ("depsgraph_update_post", on_depsgraph_update),
        *((name, on_data_reloaded) for name in app_handlers.RELOADS),
    )


def add_handlers() -> None:
    """The draw handler and the handlers that keep its batches fresh."""
    global _handle, _text_handle
    if _handle is not None:
        return
    _handle = bpy.types.SpaceView3D.draw_handler_add(draw_viewport, (), "WINDOW", "POST_VIEW")
    _text_handle = bpy.types.SpaceView3D.draw_handler_add(draw_notice, (), "WINDOW", "POST_PIXEL")
    app_handlers.add(_handlers())


def remove_handlers() -> None:
    global _handle, _text_handle
    if _handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handle, "WINDOW")
        _handle = None
    if _text_handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_text_handle, "WINDOW")
        _text_handle = None
    app_handlers.remove(_handlers())
    invalidate()


def handler_added() -> bool:
    return _handle is not None
