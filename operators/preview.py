"""Live preview: the viewport shows the KD pose of the current frame, however it was reached.

The whole scene range is computed in one batch (the same computation as ``ikd.bake``) and
cached per armature; a frame change only copies cached channel values onto the pose bones.
The cache is dropped when keys or IKD settings change. Nothing is written into the action, and
switching the preview off re-evaluates the keys so no stale pose stays behind.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import bpy
import numpy as np
from bpy.app.handlers import persistent

log = logging.getLogger(__name__)


@dataclass
class _Cache:
    frame_start: int
    frame_end: int
    action: str
    bones: list[str]
    props: list[str]
    values: list[np.ndarray]


_caches: dict[str, _Cache] = {}
_applying = False


def invalidate(obj_name: str | None = None) -> None:
    """Forget cached poses (of one armature, or all)."""
    if obj_name is None:
        _caches.clear()
    else:
        _caches.pop(obj_name, None)


def _build(obj: bpy.types.Object, scene: bpy.types.Scene) -> _Cache:
    from ..ikd_addon.rotation_modes import data_path
    from .kd_pose import kd_frames

    frames = np.arange(scene.frame_start, scene.frame_end + 1, dtype=float)
    result = kd_frames(obj, frames)
    props = [data_path(mode) for mode in result.modes]
    return _Cache(scene.frame_start, scene.frame_end, obj.animation_data.action.name,
                  result.bones, props, result.values)


def _cache_for(obj: bpy.types.Object, scene: bpy.types.Scene) -> _Cache:
    cache = _caches.get(obj.name)
    action = obj.animation_data.action.name if obj.animation_data and obj.animation_data.action \
        else ""
    if cache is None or (cache.frame_start, cache.frame_end, cache.action) != (
            scene.frame_start, scene.frame_end, action):
        cache = _build(obj, scene)
        _caches[obj.name] = cache
    return cache


def apply(obj: bpy.types.Object, scene: bpy.types.Scene) -> bool:
    """Pose the dynamic bones of ``obj`` at the scene's current frame. False if nothing to do."""
    if obj.animation_data is None or obj.animation_data.action is None:
        return False
    frame = scene.frame_current_final
    cache = _cache_for(obj, scene)
    k = int(round(frame)) - cache.frame_start
    if abs(frame - round(frame)) > 1e-6 or not 0 <= k <= cache.frame_end - cache.frame_start:
        from .kd_pose import kd_frames

        single = kd_frames(obj, np.array([frame]))
        values = [v[0] for v in single.values]
    else:
        values = [v[k] for v in cache.values]
    bones = obj.pose.bones
    for name, prop, value in zip(cache.bones, cache.props, values, strict=True):
        setattr(bones[name], prop, value)
    return True


def _previewed(scene: bpy.types.Scene) -> list[bpy.types.Object]:
    return [o for o in scene.objects if o.type == "ARMATURE" and o.ikd.live_preview]


@persistent
def on_frame_change(scene: bpy.types.Scene, depsgraph=None) -> None:
    global _applying
    if _applying:
        return
    _applying = True
    try:
        for obj in _previewed(scene):
            try:
                apply(obj, scene)
            except Exception as exc:
                log.warning("IKD live preview of %s: %s", obj.name, exc)
    finally:
        _applying = False


@persistent
def on_depsgraph_update(scene: bpy.types.Scene, depsgraph) -> None:
    if _applying or not _caches:
        return
    for update in depsgraph.updates:
        if isinstance(update.id, bpy.types.Action):
            invalidate()
            return


@persistent
def on_data_reloaded(*_args: object) -> None:
    """Undo, redo and file loads replace the data wholesale: forget every cached pose."""
    invalidate()


_RELOAD_HANDLERS = ("undo_post", "redo_post", "load_post")


def on_toggle(obj: bpy.types.Object) -> None:
    """Called when ``live_preview`` changes: show the KD pose, or put the keyed pose back."""
    invalidate(obj.name)
    scene = bpy.context.scene
    if obj.ikd.live_preview:
        on_frame_change(scene)
    else:
        scene.frame_set(scene.frame_current, subframe=scene.frame_subframe)


def register() -> None:
    if on_frame_change not in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.append(on_frame_change)
    if on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.append(on_depsgraph_update)
    for name in _RELOAD_HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if on_data_reloaded not in handlers:
            handlers.append(on_data_reloaded)


def unregister() -> None:
    pairs = [(bpy.app.handlers.frame_change_post, on_frame_change),
             (bpy.app.handlers.depsgraph_update_post, on_depsgraph_update)]
    pairs += [(getattr(bpy.app.handlers, name), on_data_reloaded) for name in _RELOAD_HANDLERS]
    for handlers, fn in pairs:
        while fn in handlers:
            handlers.remove(fn)
    invalidate()
