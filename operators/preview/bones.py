"""The live preview of an armature's dynamic bones: the engine's adapter for pose bones.

What the engine caches are the rotation channels of the dynamic bones, computed exactly as
``ikd.bake`` computes them (``reading.kd_pose``). The cache is dropped when keys (only the
frames an edit reaches), IKD settings, the object's placement (moved by hand), gravity, the
frame rate, the frame range, the rest pose, a rotation mode, the parenting or the static pose
of an unkeyed dynamic bone change; a solve's own frame changes neither show nor rebuild it.

Where no key sets a rotation channel (a tail, hair) the value the preview writes would be the
bone's static pose, so the static rotation is kept in ``PoseBone.ikd.static_rotation`` before
the first write and put back whenever the engine asks (see ``engine``).
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ...ikd_addon.dynamics.simulation import KDSimulator
from ...ikd_addon.numerics.rotation_modes import data_path
from ..layer import carriers
from ..layer.deltas import LayerFrames, preview_layers_every_chain
from ..reading.kd_pose import kd_frames, kd_trajectory
from ..reading.kd_setup import simulator
from ..reading.scene_data import read_trajectory
from . import engine, refill
from .engine import REFILL_CHUNK, Cache, Frames


@dataclass
class BoneContext:
    """What writing the cached values needs, and the simulator the keys do not change."""

    props: list[str]
    keyed: list[np.ndarray]  # per bone: which rotation channels a key sets
    sim: KDSimulator
    incremental: bool  # only keys move the bones: an edit refills the frames it reaches
    watched: list[str]  # the dynamic bones and their ancestors: their modes and parents count
    layer: LayerFrames | None = None  # the bones shown through the IKD layer, their deltas


class BoneAdapter:
    kind = "bones"
    other_actions_matter = False  # keyed settings live in the armature's own action

    def __init__(self) -> None:
        # (object, bone) -> the rotation the preview last wrote, to tell an animator's edit
        # of an unkeyed channel (it becomes the new static value) from the preview's own.
        self.written: dict[tuple[str, str], tuple[float, ...]] = {}

    def previewed(self, scene: bpy.types.Scene) -> list[bpy.types.Object]:
        return [o for o in scene.objects if o.type == "ARMATURE" and o.ikd.live_preview]

    def owners(self) -> list[bpy.types.Object]:
        return [o for o in bpy.data.objects if o.type == "ARMATURE"]

    def action_name(self, obj: bpy.types.Object) -> str:
        anim = obj.animation_data
        return anim.action.name if anim is not None and anim.action is not None else ""

    def inputs(self, obj: bpy.types.Object, scene: bpy.types.Scene, cache: Cache) -> tuple:
        """Gravity, frame rate, the rest pose, and the rotation modes and parents of the bones
        the dynamics read (a big rig's other bones cost nothing here)."""
        bones = obj.data.bones
        rest = np.empty(len(bones) * 16, np.float32)
        bones.foreach_get("matrix_local", rest)
        pose = obj.pose.bones
        watched = cache.frames.context.watched
        return (
            tuple(scene.gravity),
            scene.use_gravity,
            scene.render.fps,
            scene.render.fps_base,
            rest.tobytes(),
            tuple(pose[name].rotation_mode if name in pose else "" for name in watched),
            tuple(_parent_name(bones.get(name)) for name in watched),
        )

    def build(self, obj: bpy.types.Object, frames: np.ndarray) -> Cache:
        trajectory = kd_trajectory(obj, frames)
        sim = simulator(obj, trajectory)
        every_chain = preview_layers_every_chain(obj)
        result = kd_frames(obj, frames, trajectory, sim, every_chain=every_chain)
        # Frames an edit reaches are known from the keys alone when only keys move the
        # bones (what else Blender plays is read over the whole range, and the layer is keyed
        # over it: rebuilt whole).
        incremental = (
            trajectory.offsets is None and trajectory.cycle is None and result.layer is None
        )
        context = BoneContext(
            [data_path(mode) for mode in result.modes],
            result.keyed,
            sim,
            incremental,
            _with_ancestors(obj, result.bones + result.layer_bones),
            result.layer,
        )
        return Cache(
            0,
            len(frames) - 1,
            "",
            (),
            Frames(result.bones, result.values, context),
            keys=refill.key_snapshot(obj) if incremental else None,
            window_frames=sim.window * trajectory.fps,
        )

    def compute(self, obj: bpy.types.Object, cache: Cache, frames: np.ndarray) -> Frames:
        context: BoneContext = cache.frames.context
        if context.incremental:  # only keys move the bones: read them, keep the simulator
            trajectory = read_trajectory(obj, obj.animation_data.action)
            result = kd_frames(obj, frames, trajectory, context.sim, with_layer=False)
        else:  # the placement of a moving object is read with the frames: all anew
            every_chain = context.layer is not None and preview_layers_every_chain(obj)
            result = kd_frames(obj, frames, with_layer=False, every_chain=every_chain)
        return Frames(result.bones, result.values, context)

    def key_snapshot(self, obj: bpy.types.Object) -> object:
        return refill.key_snapshot(obj)

    def edited_frames(self, cache: Cache, after: object) -> np.ndarray | None:
        return refill.edited_frames(
            cache.keys, after, cache.window_frames, cache.frame_start, cache.frame_end
        )

    def write(self, obj: bpy.types.Object, frames: Frames, row: list[np.ndarray]) -> bool:
        context: BoneContext = frames.context
        if context.layer is not None:  # keyed once for every cached frame: nothing a frame
            layer = context.layer
            if layer.static_moved(obj):  # the animator posed an unkeyed bone: an input
                return True
            carriers.show(obj, layer.bones, layer.frames, layer.deltas)
        bones = obj.pose.bones
        edited = False
        for name, prop, keyed in zip(frames.channels, context.props, context.keyed, strict=True):
            edited |= self._keep_static(obj, bones[name], prop, keyed)
        if edited:  # the animator moved an unkeyed bone: its static pose is an input
            return True
        for name, prop, value in zip(frames.channels, context.props, row, strict=True):
            pb = bones[name]
            setattr(pb, prop, value)
            self.written[(obj.name, name)] = tuple(getattr(pb, prop))
        return False

    def _keep_static(
        self, obj: bpy.types.Object, pb: bpy.types.PoseBone, prop: str, keyed: np.ndarray
    ) -> bool:
        """Keep the bone's static rotation before the preview first writes it; an unkeyed
        value that differs from what the preview last wrote was set by the animator: it is
        the new static value (True then)."""
        current = tuple(getattr(pb, prop))
        settings = pb.ikd
        if not settings.static_kept:
            settings.static_rotation = (*current, 0.0)[:4] if len(current) == 3 else current
            settings.static_kept = True
            return False
        last = self.written.get((obj.name, pb.name))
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
            self.written[(obj.name, pb.name)] = current
        return changed

    def restore_static(self, obj: bpy.types.Object) -> bool:
        """Put back the static rotation of every bone the preview wrote, and Blender's own
        pose where the IKD layer shows the dynamics. True if any."""
        restored = False
        carriers.set_active(obj, False)
        for pb in obj.pose.bones:
            settings = getattr(pb, "ikd", None)
            if settings is None or not settings.static_kept:
                continue
            prop = data_path(pb.rotation_mode)
            # A whole-tuple assignment: from Blender 5.3 on, a slice assignment to a fresh
            # rotation_euler resets the bone's rotation_mode to XYZ.
            setattr(pb, prop, tuple(settings.static_rotation)[: len(getattr(pb, prop))])
            settings.static_kept = False
            self.written.pop((obj.name, pb.name), None)
            restored = True
        return restored

    def forget_written(self) -> None:
        self.written.clear()


def _parent_name(bone: bpy.types.Bone | None) -> str:
    if bone is None:
        return "\0"  # the bone is gone
    return bone.parent.name if bone.parent else ""


def _with_ancestors(obj: bpy.types.Object, names: list[str]) -> list[str]:
    """``names`` and every bone above them, parents first."""
    bones = obj.data.bones
    seen: dict[str, None] = {}
    for name in names:
        chain = []
        bone = bones.get(name)
        while bone is not None and bone.name not in seen:
            chain.append(bone.name)
            bone = bone.parent
        for item in reversed(chain):
            seen[item] = None
    return list(seen)


PREVIEW = engine.engine(BoneAdapter())
_caches = PREVIEW.caches
invalidate = PREVIEW.invalidate
refresh = engine.refresh
refill_step = engine.refill_step
on_frame_change = engine.on_frame_change
__all__ = ["REFILL_CHUNK", "apply", "invalidate", "refresh", "restore_static"]


def apply(obj: bpy.types.Object, scene: bpy.types.Scene) -> bool:
    """Pose the dynamic bones of ``obj`` at the scene's current frame. False if nothing to do."""
    return PREVIEW.apply(obj, scene)


def restore_static(obj: bpy.types.Object) -> bool:
    return PREVIEW.adapter.restore_static(obj)


def on_toggle(obj: bpy.types.Object) -> None:
    """Called when ``live_preview`` changes: show the KD pose, or put the keyed pose back."""
    PREVIEW.toggled(obj, bpy.context.scene, obj.ikd.live_preview)
    if not obj.ikd.live_preview:
        carriers.remove(obj)
