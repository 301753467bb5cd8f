"""Live preview of dynamic shape keys: the viewport shows each previewed mesh's KD values at the
current frame, however it was reached.

Like the bone preview (``preview.py``): the scene range is computed in one batch (what
``ikd.bake`` writes) and cached per mesh; a frame change copies cached values onto the key
blocks. Nothing is written into any action. A shape key without keys would keep the
preview's value as its static value, so that value is kept aside on its ``Object.ikd``
item the first time the preview writes it, read as the static value meanwhile, and put back
when the preview stops, before the file is saved (and shown again after), and when the
extension is disabled.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import bpy
import numpy as np
from bpy.app.handlers import persistent

from . import app_handlers

log = logging.getLogger(__name__)


@dataclass
class _Cache:
    frame_start: int
    frame_end: int
    action: str
    names: list[str]
    values: np.ndarray  # [F, C]
    keyed: list[bool]


_caches: dict[str, _Cache] = {}
_held = 0
# (object, shape key) -> the value the preview last wrote into an unkeyed shape key, to tell
# the animator's edit (the new static value) from the preview's own.
_written: dict[tuple[str, str], float] = {}


def invalidate(obj_name: str | None = None) -> None:
    """Forget cached values (of one mesh, or all)."""
    if obj_name is None:
        _caches.clear()
    else:
        _caches.pop(obj_name, None)


@contextmanager
def held() -> Iterator[None]:
    """While inside, frame changes neither show nor rebuild the shape key preview (sampling
    the inertia bones visits frames)."""
    global _held
    _held += 1
    try:
        yield
    finally:
        _held -= 1


def _action_name(obj: bpy.types.Object) -> str:
    key = obj.data.shape_keys
    anim = key.animation_data if key is not None else None
    return anim.action.name if anim is not None and anim.action is not None else ""


def _cache_for(obj: bpy.types.Object, scene: bpy.types.Scene) -> _Cache:
    from .shape_keys import shape_kd_frames

    cache = _caches.get(obj.name)
    action = _action_name(obj)
    if cache is None or (cache.frame_start, cache.frame_end, cache.action) != (
        scene.frame_start,
        scene.frame_end,
        action,
    ):
        frames = np.arange(scene.frame_start, scene.frame_end + 1, dtype=float)
        result = shape_kd_frames(obj, frames)
        cache = _Cache(
            scene.frame_start, scene.frame_end, action, result.names, result.values, result.keyed
        )
        _caches[obj.name] = cache
    return cache


def apply(obj: bpy.types.Object, scene: bpy.types.Scene) -> bool:
    """Set the dynamic shape keys of ``obj`` to their KD values at the current frame."""
    if not _action_name(obj):
        return False
    frame = scene.frame_current_final
    cache = _cache_for(obj, scene)
    k = int(round(frame)) - cache.frame_start
    if abs(frame - round(frame)) > 1e-6 or not 0 <= k < len(cache.values):
        from .shape_keys import shape_kd_frames

        values = shape_kd_frames(obj, np.array([frame])).values[0]
    else:
        values = cache.values[k]
    blocks = obj.data.shape_keys.key_blocks
    items = {item.name: item for item in obj.ikd.shape_keys}
    for name, value, keyed in zip(cache.names, values, cache.keyed, strict=True):
        block = blocks[name]
        if not keyed:
            _keep_static(obj, items[name], block)
        block.value = float(value)
        if not keyed:
            _written[(obj.name, name)] = block.value
    return True


def _keep_static(obj: bpy.types.Object, item, block) -> None:
    """Keep an unkeyed shape key's own value before the preview first writes it; a value that
    differs from what the preview last wrote was set by the animator: the new static value."""
    if not item.static_kept:
        item.static_value = block.value
        item.static_kept = True
        return
    last = _written.get((obj.name, item.name))
    if last is not None and block.value != last:
        item.static_value = block.value
        invalidate(obj.name)


def restore_static(obj: bpy.types.Object) -> bool:
    """Put back the own value of every shape key the preview wrote. True if any."""
    key = obj.data.shape_keys if obj.type == "MESH" else None
    restored = False
    for item in obj.ikd.shape_keys:
        if not item.static_kept:
            continue
        if key is not None and item.name in key.key_blocks:
            key.key_blocks[item.name].value = item.static_value
        item.static_kept = False
        _written.pop((obj.name, item.name), None)
        restored = True
    return restored


def _meshes() -> list[bpy.types.Object]:
    return [o for o in bpy.data.objects if o.type == "MESH" and len(o.ikd.shape_keys)]


def _previewed(scene: bpy.types.Scene) -> list[bpy.types.Object]:
    return [
        o
        for o in scene.objects
        if o.type == "MESH" and o.ikd.live_preview and o.data.shape_keys is not None
    ]


@persistent
def on_frame_change(scene: bpy.types.Scene, depsgraph=None) -> None:
    if _held:
        return
    with held():
        for obj in _previewed(scene):
            try:
                apply(obj, scene)
            except Exception as exc:
                log.warning("IKD live preview of %s: %s", obj.name, exc)


@persistent
def on_depsgraph_update(scene: bpy.types.Scene, depsgraph) -> None:
    if _held or not _caches:
        return
    for update in depsgraph.updates:
        if isinstance(update.id, bpy.types.Action):
            invalidate()
            return


@persistent
def on_data_reloaded(*_args: object) -> None:
    """Undo, redo and file loads replace the data wholesale: forget every cached value."""
    invalidate()
    _written.clear()


@persistent
def on_save_pre(*_args: object) -> None:
    """The file gets the animator's own values, never the preview's."""
    global _held
    for obj in _meshes():
        restore_static(obj)
    _held += 1


@persistent
def on_save_post(*_args: object) -> None:
    global _held
    _held = max(0, _held - 1)
    if bpy.context.scene is not None:
        on_frame_change(bpy.context.scene)


def on_toggle(obj: bpy.types.Object) -> None:
    """``live_preview`` of a mesh changed: show the KD values, or put the keyed ones back."""
    invalidate(obj.name)
    scene = bpy.context.scene
    if obj.ikd.live_preview:
        on_frame_change(scene)
    else:
        restore_static(obj)
        scene.frame_set(scene.frame_current, subframe=scene.frame_subframe)


_HANDLERS = (
    ("frame_change_post", on_frame_change),
    ("depsgraph_update_post", on_depsgraph_update),
    *((name, on_data_reloaded) for name in app_handlers.RELOADS),
    ("save_pre", on_save_pre),
    ("save_post", on_save_post),
)


def register() -> None:
    app_handlers.add(_HANDLERS)


def unregister() -> None:
    app_handlers.remove(_HANDLERS)
    try:
        for obj in _meshes():
            restore_static(obj)
    except (AttributeError, RuntimeError) as exc:  # data not reachable while Blender quits
        log.debug("IKD shape key preview: values not restored on unregister: %s", exc)
    invalidate()
    _written.clear()
