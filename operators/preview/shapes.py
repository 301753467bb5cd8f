"""The live preview of a mesh's dynamic shape keys: the engine's adapter for key blocks.

The engine caches each dynamic shape key's value, computed exactly as ``ikd.bake`` computes it
(``reading.shape_kd``). A key edit of the shape-key action refills the frames it reaches; a
change of a shape key's IKD settings drops the cache. A shape key without keys would keep the
preview's value as its static value, so that value is kept on its ``Object.ikd`` item before
the first write and put back whenever the engine asks (see ``engine``).
"""

from __future__ import annotations

import bpy
import numpy as np

from ..reading.shape_kd import ShapeFrames, shape_kd_frames
from . import engine, refill
from .engine import Cache, Frames


def _as_frames(result: ShapeFrames) -> Frames:
    """The engine's form of shape-key values: one ``[F, 1]`` column per shape key."""
    values = [result.values[:, [c]] for c in range(len(result.names))]
    return Frames(result.names, values, result.keyed)


class ShapeAdapter:
    kind = "shape keys"
    # Keyed frequency and damping live in the mesh object's own action, inertia in a rig's.
    other_actions_matter = True

    def __init__(self) -> None:
        # (object, shape key) -> the value the preview last wrote into an unkeyed shape key,
        # to tell the animator's edit (the new static value) from the preview's own.
        self.written: dict[tuple[str, str], float] = {}

    def previewed(self, scene: bpy.types.Scene) -> list[bpy.types.Object]:
        return [
            o
            for o in scene.objects
            if o.type == "MESH" and o.data.shape_keys is not None and o.ikd.live_preview
        ]

    def owners(self) -> list[bpy.types.Object]:
        return [o for o in bpy.data.objects if o.type == "MESH" and len(o.ikd.shape_keys)]

    def action_name(self, obj: bpy.types.Object) -> str:
        key = obj.data.shape_keys
        anim = key.animation_data if key is not None else None
        return anim.action.name if anim is not None and anim.action is not None else ""

    def inputs(self, obj: bpy.types.Object, scene: bpy.types.Scene, cache: Cache) -> tuple:
        """The frame rate (inertia bones' motion is read as Blender plays it each build)."""
        return (scene.render.fps, scene.render.fps_base)

    def build(self, obj: bpy.types.Object, frames: np.ndarray) -> Cache:
        result = shape_kd_frames(obj, frames)
        # Inertia bones are read as Blender poses them: any edit rebuilds such a mesh.
        incremental = not result.inertia
        return Cache(
            0,
            len(frames) - 1,
            "",
            (),
            _as_frames(result),
            keys=self.key_snapshot(obj) if incremental else None,
            window_frames=result.window_frames,
        )

    def compute(self, obj: bpy.types.Object, cache: Cache, frames: np.ndarray) -> Frames:
        return _as_frames(shape_kd_frames(obj, frames))

    def key_snapshot(self, obj: bpy.types.Object) -> object:
        return refill.key_snapshot(obj.data.shape_keys)

    def edited_frames(self, cache: Cache, after: object) -> np.ndarray | None:
        return refill.edited_frames(
            cache.keys, after, cache.window_frames, cache.frame_start, cache.frame_end
        )

    def write(self, obj: bpy.types.Object, frames: Frames, row: list[np.ndarray]) -> bool:
        blocks = obj.data.shape_keys.key_blocks
        items = {item.name: item for item in obj.ikd.shape_keys}
        edited = False
        for name, keyed in zip(frames.channels, frames.context, strict=True):
            if not keyed:
                edited |= self._keep_static(obj, items[name], blocks[name])
        if edited:
            return True
        for name, value, keyed in zip(frames.channels, row, frames.context, strict=True):
            block = blocks[name]
            block.value = float(value[0])
            if not keyed:
                self.written[(obj.name, name)] = block.value
        return False

    def _keep_static(self, obj: bpy.types.Object, item, block) -> bool:
        """Keep an unkeyed shape key's own value before the preview first writes it; a value
        that differs from what the preview last wrote was set by the animator: the new
        static value (True then)."""
        if not item.static_kept:
            item.static_value = block.value
            item.static_kept = True
            return False
        last = self.written.get((obj.name, item.name))
        if last is not None and block.value != last:
            item.static_value = block.value
            self.written[(obj.name, item.name)] = block.value
            return True
        return False

    def restore_static(self, obj: bpy.types.Object) -> bool:
        """Put back the own value of every shape key the preview wrote. True if any."""
        key = obj.data.shape_keys if obj.type == "MESH" else None
        restored = False
        for item in obj.ikd.shape_keys:
            if not item.static_kept:
                continue
            if key is not None and item.name in key.key_blocks:
                key.key_blocks[item.name].value = item.static_value
            item.static_kept = False
            self.written.pop((obj.name, item.name), None)
            restored = True
        return restored

    def moved(self, obj: bpy.types.Object) -> bool:
        key = obj.data.shape_keys if obj.type == "MESH" else None
        if key is None:
            return False
        blocks = key.key_blocks
        return any(
            name in blocks and blocks[name].value != value
            for (owner, name), value in self.written.items()
            if owner == obj.name
        )

    def edit_inputs(self, obj: bpy.types.Object) -> tuple:
        """Everything a shape key's KD depends on is in ``inputs``."""
        return ()

    def settle(
        self, scene: bpy.types.Scene, objects: list[bpy.types.Object], frame_change: bool
    ) -> None:
        """Shape keys have no bakes played into their own values: nothing to settle."""

    def persist(self) -> None:
        """The shape-key preview puts every own value back before a save: nothing to keep."""

    def forget_written(self) -> None:
        self.written.clear()

    def data_updated(self, update: bpy.types.DepsgraphUpdate) -> None:
        pass

    def dependents(self, update: bpy.types.DepsgraphUpdate, caches: dict[str, Cache]) -> list[str]:
        """A shape key's KD reads no other object."""
        return []


PREVIEW = engine.engine(ShapeAdapter())
# The shape-key preview's handles, for the operators and the tests.
apply, invalidate, on_toggle = PREVIEW.apply, PREVIEW.invalidate, PREVIEW.toggled
restore_static = PREVIEW.adapter.restore_static
