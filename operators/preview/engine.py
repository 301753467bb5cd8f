"""One live-preview engine for every kind of dynamic channel (bones, shape keys).

The viewport shows the KD value of the current frame however it was reached. The scene range
is computed in one batch (what ``ikd.bake`` writes) and cached per object; a frame change
copies the cached row onto the channels. A key edit marks only the frames it can reach; a
marked frame is computed before it is shown, so a stale one never is, and a timer brings the
rest forward. Subframes and frames outside the range go through the cached simulator as
well. Nothing is written into any action.

Looking never changes the animator's data: where no key sets a channel (a tail, a shape key
without keys) the value the preview writes would become the channel's static value. So each
adapter keeps that value aside before the first write, reads it as the static value
meanwhile, and puts it back when the preview stops, while anything samples what Blender plays
(:func:`held`), before a save (and after it, whether or not it succeeded), and when the
extension is disabled.

An adapter says, for its kind of object, what is previewed and how to compute, write and
restore it; this module owns the cache, the edit spans, the refill, the hold and the
handlers, so the kinds cannot drift apart.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Protocol

import bpy
import numpy as np
from bpy.app.handlers import persistent

from ...ikd_addon.motion.refill_batches import RefillCost
from .. import app_handlers
from ..checks.context import last_refusal

log = logging.getLogger(__name__)

# Seconds a refill batch may hold the interface while not playing (an edit's refill in one
# batch at 60 bones takes about 0.4 s); while playing, a frame's time (1 / fps).
REFILL_BUDGET_S = 0.5


@dataclass
class Frames:
    """An adapter's KD values over frames: per channel ``[F, n]``, and what it needs to write
    them (``context``: the bones' properties, keyed flags, the simulator...)."""

    channels: list[str]
    values: list[np.ndarray]
    context: object = None


@dataclass
class Cache:
    frame_start: int
    frame_end: int
    action: str
    inputs: tuple
    frames: Frames
    keys: object | None = None  # the keys the values came from (None: any edit rebuilds)
    window_frames: float = 0.0
    edit_inputs: tuple = ()  # what Blender reports edits of (constraints, drivers, NLA)
    dirty: np.ndarray = field(default=None)  # per frame: an edit reached it
    refill_cost: RefillCost = field(default_factory=RefillCost)  # what batches have cost

    def __post_init__(self) -> None:
        if self.dirty is None:
            self.dirty = np.zeros(self.frame_end - self.frame_start + 1, dtype=bool)

    def row(self, frame: float) -> int | None:
        """The cache row of a whole ``frame`` in range, else None (a subframe or outside)."""
        k = int(round(frame)) - self.frame_start
        if abs(frame - round(frame)) > 1e-6 or not 0 <= k <= self.frame_end - self.frame_start:
            return None
        return k


class Adapter(Protocol):
    """What the engine needs to know about one kind of previewed object."""

    kind: str
    other_actions_matter: bool  # an edit of any other action drops the cache

    def previewed(self, scene: bpy.types.Scene) -> list[bpy.types.Object]: ...

    def owners(self) -> list[bpy.types.Object]:
        """Every object that may hold a kept static value."""

    def action_name(self, obj: bpy.types.Object) -> str: ...

    def inputs(self, obj: bpy.types.Object, scene: bpy.types.Scene, cache: Cache) -> tuple:
        """What the values of ``cache`` depend on besides keys and IKD settings (compared on
        each show, so it must be cheap)."""

    def edit_inputs(self, obj: bpy.types.Object) -> tuple:
        """What else they depend on, compared when Blender reports an edit of the object."""

    def build(self, obj: bpy.types.Object, frames: np.ndarray) -> Cache:
        """Compute ``frames`` from scratch (the frame range fields are set by the engine)."""

    def compute(self, obj: bpy.types.Object, cache: Cache, frames: np.ndarray) -> Frames:
        """Compute ``frames`` again with what the cache keeps (its simulator)."""

    def key_snapshot(self, obj: bpy.types.Object) -> object: ...

    def edited_frames(self, cache: Cache, after: object) -> np.ndarray | None:
        """Mask of cached frames an edit reaches; None: rebuild."""

    def write(self, obj: bpy.types.Object, frames: Frames, row: list[np.ndarray]) -> bool:
        """Show ``row`` (per channel); True if the animator had changed a static value
        meanwhile (then the cache is rebuilt and shown again)."""

    def restore_static(self, obj: bpy.types.Object) -> bool: ...

    def moved(self, obj: bpy.types.Object) -> bool:
        """What ``obj`` shows is no longer what the preview last wrote (a value set by hand)."""

    def settle(
        self, scene: bpy.types.Scene, objects: list[bpy.types.Object], frame_change: bool
    ) -> None:
        """Objects not previewed that Blender evaluated: what a played bake left in a
        static value goes back (see ``reading.static_pose``)."""

    def persist(self) -> None:
        """Before a save: what tells a leftover from the animator's edit goes into the file."""

    def forget_written(self) -> None: ...

    def data_updated(self, update: bpy.types.DepsgraphUpdate) -> None:
        """A datablock other than an action changed (for inputs too dear to read each show)."""

    def dependents(self, update: bpy.types.DepsgraphUpdate, caches: dict[str, Cache]) -> list[str]:
        """The cached objects whose values another datablock's edit changes (colliders)."""


class Preview:
    """The cache and the show of one adapter's objects."""

    def __init__(self, adapter: Adapter) -> None:
        self.adapter = adapter
        self.caches: dict[str, Cache] = {}
        self.errors: dict[str, str] = {}  # object -> why its preview cannot run

    def invalidate(self, obj_name: str | None = None) -> None:
        if obj_name is None:
            self.caches.clear()
        else:
            self.caches.pop(obj_name, None)

    def cache_for(self, obj: bpy.types.Object, scene: bpy.types.Scene) -> Cache:
        cache = self.caches.get(obj.name)
        action = self.adapter.action_name(obj)
        if (
            cache is None
            or (cache.frame_start, cache.frame_end, cache.action)
            != (scene.frame_start, scene.frame_end, action)
            or cache.inputs != self.adapter.inputs(obj, scene, cache)
        ):
            frames = np.arange(scene.frame_start, scene.frame_end + 1, dtype=float)
            started = time.perf_counter()
            cache = self.adapter.build(obj, frames)
            cache.refill_cost.record(len(frames), time.perf_counter() - started)
            cache.frame_start, cache.frame_end = scene.frame_start, scene.frame_end
            cache.action = action
            cache.inputs = self.adapter.inputs(obj, scene, cache)
            cache.edit_inputs = self.adapter.edit_inputs(obj)
            cache.dirty = np.zeros(len(frames), dtype=bool)
            self.caches[obj.name] = cache
        return cache

    def edited(self, obj: bpy.types.Object) -> None:
        """Blender reports an edit of ``obj``: drop its cache if what it depends on changed."""
        cache = self.caches.get(obj.name)
        if cache is not None and self.adapter.edit_inputs(obj) != cache.edit_inputs:
            self.invalidate(obj.name)

    def fill(self, obj: bpy.types.Object, cache: Cache, rows: np.ndarray) -> bool:
        """Compute the cached ``rows`` again; False if the channels changed (cache dropped)."""
        started = time.perf_counter()
        result = self.adapter.compute(obj, cache, cache.frame_start + rows.astype(float))
        cache.refill_cost.record(rows.size, time.perf_counter() - started)
        if result.channels != cache.frames.channels:
            self.invalidate(obj.name)
            return False
        for values, new in zip(cache.frames.values, result.values, strict=True):
            values[rows] = new
        cache.dirty[rows] = False
        return True

    def values_at(self, obj: bpy.types.Object, scene: bpy.types.Scene) -> tuple[Frames, list]:
        """The channels and their values at the scene's current frame, subframe included."""
        frame = scene.frame_current_final
        cache = self.cache_for(obj, scene)
        k = cache.row(frame)
        if k is None:
            single = self.adapter.compute(obj, cache, np.array([frame]))
            if single.channels == cache.frames.channels:
                return cache.frames, [v[0] for v in single.values]
            self.invalidate(obj.name)
            cache = self.cache_for(obj, scene)
            single = self.adapter.compute(obj, cache, np.array([frame]))
            return cache.frames, [v[0] for v in single.values]
        if cache.dirty[k] and not self.fill(obj, cache, np.array([k])):
            cache = self.cache_for(obj, scene)
        return cache.frames, [v[k] for v in cache.frames.values]

    def apply(self, obj: bpy.types.Object, scene: bpy.types.Scene) -> bool:
        """Show the KD values of ``obj`` at the current frame. False if nothing to do."""
        if not self.adapter.action_name(obj):
            return False
        frames, row = self.values_at(obj, scene)
        if self.adapter.write(obj, frames, row):
            self.invalidate(obj.name)
            frames, row = self.values_at(obj, scene)
            self.adapter.write(obj, frames, row)
        return True

    def show(self, scene: bpy.types.Scene) -> None:
        for obj in self.adapter.previewed(scene):
            try:
                self.apply(obj, scene)
                self.errors.pop(obj.name, None)
            except Exception as exc:
                if self.errors.get(obj.name) != str(exc):
                    log.warning("IKD live preview of %s: %s", obj.name, exc)
                self.errors[obj.name] = str(exc)

    def keys_edited(self, action_name: str) -> bool:
        """Mark the frames an edit of ``action_name`` reaches; True if any cache changed."""
        touched = False
        for name, cache in list(self.caches.items()):
            if cache.action != action_name:
                if self.adapter.other_actions_matter or cache.keys is None:
                    self.invalidate(name)
                    touched = True
                continue
            touched = True
            obj = bpy.data.objects.get(name)
            if obj is None or cache.keys is None:
                self.invalidate(name)
                continue
            after = self.adapter.key_snapshot(obj)
            mask = self.adapter.edited_frames(cache, after)
            if mask is None:
                self.invalidate(name)
                continue
            cache.keys = after
            cache.dirty |= mask
        return touched

    def refill_chunk(self) -> bool:
        """Compute one batch of dirty frames of one object, as many as its measured cost fits
        in the budget (all of them, usually); False if none was dirty."""
        budget = refill_budget(bpy.context)
        for name, cache in list(self.caches.items()):
            obj = bpy.data.objects.get(name)
            dirty = np.flatnonzero(cache.dirty)
            rows = dirty[: cache.refill_cost.batch(dirty.size, budget)]
            if obj is None or not rows.size:
                continue
            try:
                self.fill(obj, cache, rows)
            except Exception as exc:
                log.warning("IKD live preview of %s: %s", name, exc)
                self.invalidate(name)
            return True
        return False

    def restore_all(self) -> None:
        for obj in self.adapter.owners():
            self.adapter.restore_static(obj)

    def toggled(self, obj: bpy.types.Object) -> None:
        """``live_preview`` of ``obj`` changed: show the KD values, or put Blender's back."""
        scene = bpy.context.scene
        self.invalidate(obj.name)
        self.errors.pop(obj.name, None)
        if obj.ikd.live_preview:
            on_frame_change(scene)
        else:
            self.adapter.restore_static(obj)
            scene.frame_set(scene.frame_current, subframe=scene.frame_subframe)


def refill_budget(context: bpy.types.Context) -> float:
    """Seconds one refill batch may take: a frame's time while playing, else the budget."""
    screen = getattr(context, "screen", None)
    scene = getattr(context, "scene", None)
    if screen is not None and scene is not None and screen.is_animation_playing:
        return scene.render.fps_base / max(scene.render.fps, 1)
    return REFILL_BUDGET_S


_previews: list[Preview] = []
_hold = 0
_applying = False


def engine(adapter: Adapter) -> Preview:
    """The preview of ``adapter``'s kind (made once, shown by the shared handlers)."""
    for preview in _previews:
        if type(preview.adapter) is type(adapter):
            return preview
    preview = Preview(adapter)
    _previews.append(preview)
    return preview


def invalidate_all() -> None:
    for preview in _previews:
        preview.invalidate()


@contextmanager
def held() -> Iterator[None]:
    """Blender's own values while inside: no preview shows or rebuilds, and every kept static
    value is back in place, so sampling what Blender plays (frame changes) reads the
    animator's data. Call :func:`refresh` after to show the preview again."""
    global _hold
    _hold += 1
    try:
        if _hold == 1:
            for preview in _previews:
                preview.restore_all()
        yield
    finally:
        _hold -= 1


@contextmanager
def visiting_frames(scene: bpy.types.Scene) -> Iterator[None]:
    """Visit frames to read what Blender plays: every preview held, the scene's frame and
    subframe put back afterwards."""
    frame, subframe = scene.frame_current, scene.frame_subframe
    with held():
        try:
            yield
        finally:
            scene.frame_set(frame, subframe=subframe)


def refresh(scene: bpy.types.Scene | None = None) -> None:
    """Show every preview at the current frame again (after a hold or a save)."""
    on_frame_change(scene or bpy.context.scene)


def refill_step() -> float | None:
    """One batch of dirty frames (a ``bpy.app.timers`` callback: 0.0 = call again soon)."""
    for preview in _previews:
        if preview.refill_chunk():
            return 0.0
    return None


def _schedule_refill() -> None:
    if not bpy.app.timers.is_registered(refill_step):
        bpy.app.timers.register(refill_step, first_interval=0.0)


@persistent
def on_frame_change(scene: bpy.types.Scene, depsgraph=None) -> None:
    global _applying
    if _applying or _hold:
        return
    _applying = True
    try:
        for preview in _previews:
            preview.adapter.settle(scene, list(scene.objects), frame_change=True)
            preview.show(scene)
    finally:
        _applying = False


@persistent
def on_depsgraph_update(scene: bpy.types.Scene, depsgraph) -> None:
    global _applying
    if _applying or _hold:
        return
    updated = [
        bpy.data.objects.get(u.id.name)
        for u in depsgraph.updates
        if isinstance(u.id, bpy.types.Object)
    ]
    if updated:  # an action switched back: what the old one played is not a static pose
        _applying = True
        try:
            for preview in _previews:
                preview.adapter.settle(
                    scene, [o for o in updated if o is not None], frame_change=False
                )
        finally:
            _applying = False
    # A previewed object without a cache (an operator dropped it) is shown again at once:
    # what Blender evaluates meanwhile is the keyed pose (one stopped by an error: when edited).
    names = {o.name for o in updated if o is not None}
    unshown = [
        o
        for p in _previews
        for o in p.adapter.previewed(scene)
        if o.name not in p.caches and (o.name not in p.errors or o.name in names)
    ]
    if not unshown and not any(p.caches for p in _previews):
        return
    # A value set by hand in a previewed channel: the frame is shown again (an animator's
    # static pose is an input, and a value put back as it was still shows the KD pose).
    edited = any(
        p.adapter.moved(o)
        for p in _previews
        for o in updated
        if o is not None and o.name in p.caches
    )
    for update in depsgraph.updates:
        for preview in _previews:
            for name in preview.adapter.dependents(update, preview.caches):
                preview.invalidate(name)
                edited = True
        if isinstance(update.id, bpy.types.Action):
            name = getattr(update.id, "original", update.id).name
            for preview in _previews:
                edited |= preview.keys_edited(name)
        else:
            for preview in _previews:
                preview.adapter.data_updated(update)
            if isinstance(update.id, bpy.types.Object) and update.is_updated_transform:
                for preview in _previews:  # moved by hand: the placement drives the dynamics
                    preview.invalidate(update.id.name)
            elif isinstance(update.id, bpy.types.Object):
                obj = bpy.data.objects.get(update.id.name)
                for preview in _previews:  # a constraint, a driver, the NLA
                    if obj is not None and obj.name in preview.caches:
                        preview.edited(obj)
                        edited |= obj.name not in preview.caches
    if edited or unshown:
        _schedule_refill()
        on_frame_change(scene)


@persistent
def on_data_reloaded(*_args: object) -> None:
    """Undo, redo and file loads replace the data wholesale: forget every cached value, and
    what the sidebar says by object name (another file's object may have the same name)."""
    for preview in _previews:
        preview.invalidate()
        preview.errors.clear()
        preview.adapter.forget_written()
    last_refusal.clear()


@persistent
def on_save_pre(*_args: object) -> None:
    """The file gets the animator's static values, never the preview's."""
    global _hold
    for preview in _previews:
        preview.restore_all()
        preview.adapter.persist()
    _hold += 1


@persistent
def on_save_post(*_args: object) -> None:
    """After a save, whether it succeeded or failed: show the preview again."""
    global _hold
    _hold = max(0, _hold - 1)
    if bpy.context.scene is not None:
        refresh(bpy.context.scene)


_HANDLERS = (
    ("frame_change_post", on_frame_change),
    ("depsgraph_update_post", on_depsgraph_update),
    *((name, on_data_reloaded) for name in app_handlers.RELOADS),
    ("save_pre", on_save_pre),
    ("save_post", on_save_post),
    ("save_post_fail", on_save_post),  # a failed save must not leave the preview held
)


def register() -> None:
    app_handlers.add(_HANDLERS)


def unregister() -> None:
    global _hold
    app_handlers.remove(_HANDLERS)
    if bpy.app.timers.is_registered(refill_step):
        bpy.app.timers.unregister(refill_step)
    for preview in _previews:
        try:
            preview.restore_all()
        except (AttributeError, RuntimeError) as exc:  # data not reachable while Blender quits
            log.debug("IKD preview: static values not restored on unregister: %s", exc)
        preview.invalidate()
        preview.adapter.forget_written()
    _hold = 0
