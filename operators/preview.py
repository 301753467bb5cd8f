"""Live preview: the viewport shows the KD pose of the current frame, however it was reached.

The whole scene range is computed in one batch (the same computation as ``ikd.bake``) and
cached per armature; a frame change only copies cached channel values onto the pose bones.
The cache is dropped when keys, IKD settings, the object's placement (moved by hand), gravity,
the frame rate, the frame range, the rest pose or the static pose of an unkeyed dynamic bone
change; a solve's own frame changes neither show nor rebuild it. Nothing is written into the
action.

Looking never changes the animator's data: the preview writes the rotation of dynamic bones,
and where no key sets a channel (a tail, hair) that value would be the bone's static pose. So
the static rotation is kept aside in ``PoseBone.ikd`` when the preview first writes a bone,
read as the static pose meanwhile, and put back when the preview is switched off, before the
file is saved (and shown again after), and when the extension is disabled.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import bpy
import numpy as np
from bpy.app.handlers import persistent

from . import app_handlers, preview_refill

log = logging.getLogger(__name__)


@dataclass
class _Cache:
    frame_start: int
    frame_end: int
    action: str
    bones: list[str]
    props: list[str]
    values: list[np.ndarray]
    keyed: list[np.ndarray]  # per bone: which rotation channels a key sets
    inputs: tuple = ()  # what else the poses depend on (see _inputs)
    dirty: np.ndarray | None = None  # per frame: an edit reached it, compute it again
    keys: dict | None = None  # the keys the values were made from (None: refill all on edit)
    window_frames: float = 0.0
    sim: object | None = None  # the rig's simulator: keys do not change it

    def __post_init__(self) -> None:
        if self.dirty is None:
            self.dirty = np.zeros(self.frame_end - self.frame_start + 1, dtype=bool)


_caches: dict[str, _Cache] = {}
_applying = False
_suspended = 0
# (object, bone) -> the rotation the preview last wrote, to tell an animator's edit of an
# unkeyed channel (it becomes the new static value) from the preview's own value.
_written: dict[tuple[str, str], tuple[float, ...]] = {}


def invalidate(obj_name: str | None = None) -> None:
    """Forget cached poses (of one armature, or all)."""
    if obj_name is None:
        _caches.clear()
    else:
        _caches.pop(obj_name, None)


def _build(obj: bpy.types.Object, scene: bpy.types.Scene) -> _Cache:
    from ..ikd_addon.rotation_modes import data_path
    from .kd_pose import kd_frames, kd_trajectory
    from .solving import simulator

    frames = np.arange(scene.frame_start, scene.frame_end + 1, dtype=float)
    trajectory = kd_trajectory(obj, frames)
    sim = simulator(obj, trajectory)
    result = kd_frames(obj, frames, trajectory, sim)
    props = [data_path(mode) for mode in result.modes]
    # Frames an edit reaches are known from the keys alone when only keys move the bones
    # (what else Blender plays is read over the whole range: refilled whole).
    incremental = trajectory.offsets is None and trajectory.cycle is None
    return _Cache(
        scene.frame_start,
        scene.frame_end,
        obj.animation_data.action.name,
        result.bones,
        props,
        result.values,
        result.keyed,
        _inputs(obj, scene),
        keys=preview_refill.key_snapshot(obj) if incremental else None,
        window_frames=sim.window * trajectory.fps,
        sim=sim,
    )


def _fill(obj: bpy.types.Object, cache: _Cache, rows: np.ndarray) -> None:
    """Compute the cached frames ``rows`` (indices from the cache's first frame) again."""
    from .kd_pose import kd_frames
    from .scene_data import read_trajectory

    frames = cache.frame_start + rows.astype(float)
    if cache.keys is not None:  # only keys move the bones: read them, keep the simulator
        trajectory = read_trajectory(obj, obj.animation_data.action)
        result = kd_frames(obj, frames, trajectory, cache.sim)
    else:
        result = kd_frames(obj, frames)
    if result.bones != cache.bones:  # the dynamic bones changed: nothing cached holds
        invalidate(obj.name)
        return
    for values, new in zip(cache.values, result.values, strict=True):
        values[rows] = new
    cache.dirty[rows] = False


REFILL_CHUNK = 16  # frames per timer call: a window simulation costs its steps, batched or not


def refill_step() -> float | None:
    """One chunk of dirty frames (a ``bpy.app.timers`` callback: 0.0 = call again soon)."""
    for name, cache in list(_caches.items()):
        obj = bpy.data.objects.get(name)
        rows = np.flatnonzero(cache.dirty)[:REFILL_CHUNK]
        if obj is None or not rows.size:
            continue
        try:
            _fill(obj, cache, rows)
        except Exception as exc:
            log.warning("IKD live preview of %s: %s", name, exc)
            invalidate(name)
        return 0.0
    return None


def _schedule_refill() -> None:
    if not bpy.app.timers.is_registered(refill_step):
        bpy.app.timers.register(refill_step, first_interval=0.0)


def _keys_edited(action_name: str) -> bool:
    """Mark the frames an edit of ``action_name`` reaches; True if any cache changed."""
    touched = False
    for name, cache in list(_caches.items()):
        obj = bpy.data.objects.get(name)
        if cache.action != action_name:
            continue
        touched = True
        if obj is None or cache.keys is None:
            invalidate(name)
            continue
        after = preview_refill.key_snapshot(obj)
        mask = preview_refill.edited_frames(
            cache.keys, after, cache.window_frames, cache.frame_start, cache.frame_end
        )
        if mask is None:
            invalidate(name)
            continue
        cache.keys = after
        cache.dirty |= mask
    return touched


def _inputs(obj: bpy.types.Object, scene: bpy.types.Scene) -> tuple:
    """What the cached poses depend on besides keys and IKD settings (those drop the cache
    through their own updates): gravity, frame rate and the rest pose."""
    bones = obj.data.bones
    rest = np.empty(len(bones) * 16, np.float32)
    bones.foreach_get("matrix_local", rest)
    return (
        tuple(scene.gravity),
        scene.use_gravity,
        scene.render.fps,
        scene.render.fps_base,
        rest.tobytes(),
    )


def _cache_for(obj: bpy.types.Object, scene: bpy.types.Scene) -> _Cache:
    cache = _caches.get(obj.name)
    action = (
        obj.animation_data.action.name if obj.animation_data and obj.animation_data.action else ""
    )
    if cache is None or (cache.frame_start, cache.frame_end, cache.action, cache.inputs) != (
        scene.frame_start,
        scene.frame_end,
        action,
        _inputs(obj, scene),
    ):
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
        if cache.dirty[k]:  # the visible frame first: never a stale one
            _fill(obj, cache, np.array([k]))
            cache = _caches.get(obj.name) or _cache_for(obj, scene)
        values = [v[k] for v in cache.values]
    bones = obj.pose.bones
    edited = False
    for name, prop, keyed in zip(cache.bones, cache.props, cache.keyed, strict=True):
        edited |= _keep_static(obj, bones[name], prop, keyed)
    if edited:  # the animator moved an unkeyed bone: its static pose is an input
        invalidate(obj.name)
        return apply(obj, scene)
    for name, prop, value in zip(cache.bones, cache.props, values, strict=True):
        pb = bones[name]
        setattr(pb, prop, value)
        _written[(obj.name, name)] = tuple(getattr(pb, prop))
    return True


def _keep_static(
    obj: bpy.types.Object, pb: bpy.types.PoseBone, prop: str, keyed: np.ndarray
) -> bool:
    """Keep the bone's static rotation before the preview first writes it; an unkeyed value
    that differs from what the preview last wrote was set by the animator: it is the new
    static value (True then)."""
    current = tuple(getattr(pb, prop))
    settings = pb.ikd
    if not settings.static_kept:
        settings.static_rotation = (*current, 0.0)[:4] if len(current) == 3 else current
        settings.static_kept = True
        return False
    last = _written.get((obj.name, pb.name))
    if last is None or len(last) != len(current):
        return False
    static = list(settings.static_rotation)
    changed = False
    for i, (now, before) in enumerate(zip(current, last, strict=True)):
        if not keyed[i] and now != before:
            static[i] = now
            changed = True
    if changed:
        settings.static_rotation = static
        _written[(obj.name, pb.name)] = current
    return changed


def restore_static(obj: bpy.types.Object) -> bool:
    """Put back the static rotation of every bone the preview wrote. True if any."""
    from ..ikd_addon.rotation_modes import data_path

    restored = False
    for pb in obj.pose.bones:
        settings = getattr(pb, "ikd", None)
        if settings is None or not settings.static_kept:
            continue
        prop = data_path(pb.rotation_mode)
        # A whole-tuple assignment: from Blender 5.3 on, a slice assignment to a fresh
        # rotation_euler resets the bone's rotation_mode to XYZ.
        setattr(pb, prop, tuple(settings.static_rotation)[: len(getattr(pb, prop))])
        settings.static_kept = False
        _written.pop((obj.name, pb.name), None)
        restored = True
    return restored


def _armatures() -> list[bpy.types.Object]:
    return [o for o in bpy.data.objects if o.type == "ARMATURE"]


@contextmanager
def suspended() -> Iterator[None]:
    """Blender's own pose while inside: the preview's handlers hold back and the static pose
    of the bones it wrote is back in place. Frame changes made inside (a solve samples what
    Blender plays) neither show nor rebuild the preview; call :func:`refresh` after."""
    global _suspended
    _suspended += 1
    try:
        if _suspended == 1:
            for obj in _armatures():
                restore_static(obj)
        yield
    finally:
        _suspended -= 1


def refresh(scene: bpy.types.Scene | None = None) -> None:
    """Show the preview of the current frame again (after a suspension or a save)."""
    on_frame_change(scene or bpy.context.scene)


def _previewed(scene: bpy.types.Scene) -> list[bpy.types.Object]:
    return [o for o in scene.objects if o.type == "ARMATURE" and o.ikd.live_preview]


@persistent
def on_frame_change(scene: bpy.types.Scene, depsgraph=None) -> None:
    global _applying
    if _applying or _suspended:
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
    if _applying or _suspended or not _caches:
        return
    for update in depsgraph.updates:
        if isinstance(update.id, bpy.types.Action):
            name = getattr(update.id, "original", update.id).name
            if _keys_edited(name):
                _schedule_refill()
                on_frame_change(scene)
            continue
        if isinstance(update.id, bpy.types.Object) and update.is_updated_transform:
            invalidate(update.id.name)  # moved by hand: the placement drives the dynamics


@persistent
def on_data_reloaded(*_args: object) -> None:
    """Undo, redo and file loads replace the data wholesale: forget every cached pose."""
    invalidate()
    _written.clear()


@persistent
def on_save_pre(*_args: object) -> None:
    """The file gets the animator's static pose, never the preview's."""
    global _suspended
    for obj in _armatures():
        restore_static(obj)
    _suspended += 1


@persistent
def on_save_post(*_args: object) -> None:
    global _suspended
    _suspended = max(0, _suspended - 1)
    if bpy.context.scene is not None:
        refresh(bpy.context.scene)


_HANDLERS = (
    ("frame_change_post", on_frame_change),
    ("depsgraph_update_post", on_depsgraph_update),
    *((name, on_data_reloaded) for name in app_handlers.RELOADS),
    ("save_pre", on_save_pre),
    ("save_post", on_save_post),
)


def on_toggle(obj: bpy.types.Object) -> None:
    """Called when ``live_preview`` changes: show the KD pose, or put the keyed pose back."""
    invalidate(obj.name)
    scene = bpy.context.scene
    if obj.ikd.live_preview:
        on_frame_change(scene)
    else:
        restore_static(obj)
        scene.frame_set(scene.frame_current, subframe=scene.frame_subframe)


def register() -> None:
    app_handlers.add(_HANDLERS)


def unregister() -> None:
    app_handlers.remove(_HANDLERS)
    if bpy.app.timers.is_registered(refill_step):
        bpy.app.timers.unregister(refill_step)
    try:
        for obj in _armatures():
            restore_static(obj)
    except (AttributeError, RuntimeError) as exc:  # data not reachable while Blender quits
        log.debug("IKD preview: static pose not restored on unregister: %s", exc)
    invalidate()
    _written.clear()
