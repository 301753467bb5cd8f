"""The live preview of an armature's dynamic bones: the engine's adapter for pose bones.

What the engine caches are the rotation channels of the dynamic bones, computed exactly as
``ikd.bake`` computes them (``reading.kd_pose``). The cache is dropped when keys (only the
frames an edit reaches), IKD settings, the object's placement (moved by hand), gravity, the
frame rate, the frame range, the rest pose, a rotation mode, the parenting, a constraint (its
kind, switch, influence or target), a driver, the NLA or the static pose of an unkeyed
dynamic bone change; a solve's own frame changes neither show nor rebuild it.

Where no key sets a rotation channel (a tail, hair) the value the preview writes would be the
bone's static pose, so IKD keeps the animator's static rotation (``reading.static_pose``)
before the first write and puts it back whenever the engine asks (see ``engine``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import bpy
import numpy as np

from ...ikd_addon.dynamics.simulation import KDSimulator
from ...ikd_addon.numerics.rotation_modes import data_path
from ..reading import static_pose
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


def _constraint(con: bpy.types.Constraint) -> tuple:
    target = getattr(con, "target", None)
    return (
        con.name,
        con.type,
        con.mute,
        getattr(con, "enabled", True),
        round(con.influence, 9),
        target.name if target is not None else "",
        getattr(con, "subtarget", ""),
    )


def constraint_state(obj: bpy.types.Object) -> tuple:
    """The object's and its bones' constraints (kind, switch, influence, target)."""
    bones = tuple(
        (pb.name, tuple(_constraint(c) for c in pb.constraints))
        for pb in obj.pose.bones
        if len(pb.constraints)
    )
    return tuple(_constraint(c) for c in obj.constraints), bones


def animation_state(obj: bpy.types.Object) -> tuple:
    """The drivers (paths and expressions) and the NLA (tracks, strips, their actions)."""
    anim = obj.animation_data
    if anim is None:
        return ()
    drivers = tuple(
        (fc.data_path, fc.array_index, fc.mute, fc.driver.expression, fc.driver.type)
        for fc in anim.drivers
    )
    nla = tuple(
        (
            track.name,
            track.mute,
            track.is_solo,
            tuple(
                (
                    s.action.name if s.action else "",
                    s.frame_start,
                    s.frame_end,
                    s.mute,
                    s.influence,
                    s.blend_type,
                )
                for s in track.strips
            ),
        )
        for track in anim.nla_tracks
    )
    return drivers, nla, anim.action_blend_type, anim.action_influence


class BoneAdapter:
    kind = "bones"
    other_actions_matter = False  # keyed settings live in the armature's own action

    def previewed(self, scene: bpy.types.Scene) -> list[bpy.types.Object]:
        return [o for o in scene.objects if o.type == "ARMATURE" and o.ikd.live_preview]

    def owners(self) -> list[bpy.types.Object]:
        return [o for o in bpy.data.objects if o.type == "ARMATURE"]

    def action_name(self, obj: bpy.types.Object) -> str:
        anim = obj.animation_data
        return anim.action.name if anim is not None and anim.action is not None else ""

    def inputs(self, obj: bpy.types.Object, scene: bpy.types.Scene) -> tuple:
        """Gravity, frame rate, the rest pose, the rotation modes and the parenting."""
        bones = obj.data.bones
        rest = np.empty(len(bones) * 16, np.float32)
        bones.foreach_get("matrix_local", rest)
        pose = obj.pose.bones
        return (
            tuple(scene.gravity),
            scene.use_gravity,
            scene.render.fps,
            scene.render.fps_base,
            rest.tobytes(),
            tuple(pb.rotation_mode for pb in pose),
            tuple(b.parent.name if b.parent else "" for b in bones),
        )

    def edit_inputs(self, obj: bpy.types.Object) -> tuple:
        """The constraints, the drivers and the NLA: read when Blender reports an edit of
        the object, not on every frame change (that must stay cheap)."""
        return constraint_state(obj), animation_state(obj)

    def build(self, obj: bpy.types.Object, frames: np.ndarray) -> Cache:
        trajectory = kd_trajectory(obj, frames)
        sim = simulator(obj, trajectory)
        result = kd_frames(obj, frames, trajectory, sim, continuous=False)
        # Frames an edit reaches are known from the keys alone when only keys move the
        # bones (what else Blender plays is read over the whole range: rebuilt whole).
        incremental = trajectory.offsets is None and trajectory.cycle is None
        context = BoneContext(
            [data_path(mode) for mode in result.modes], result.keyed, sim, incremental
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
            result = kd_frames(obj, frames, trajectory, context.sim, continuous=False)
        else:  # the placement of a moving object is read with the frames: all anew
            result = kd_frames(obj, frames, continuous=False)
        return Frames(result.bones, result.values, context)

    def key_snapshot(self, obj: bpy.types.Object) -> object:
        return refill.key_snapshot(obj)

    def edited_frames(self, cache: Cache, after: object) -> np.ndarray | None:
        return refill.edited_frames(
            cache.keys, after, cache.window_frames, cache.frame_start, cache.frame_end
        )

    def write(self, obj: bpy.types.Object, frames: Frames, row: list[np.ndarray]) -> bool:
        context: BoneContext = frames.context
        bones = obj.pose.bones
        for name, prop, keyed, value in zip(
            frames.channels, context.props, context.keyed, row, strict=True
        ):
            pb = bones[name]
            last = static_pose.last_noted(obj.name, name)
            current = tuple(getattr(pb, prop))
            touched = (
                last is None
                or len(last) != len(current)
                or any(
                    now != before and not k
                    for now, before, k in zip(current, last, keyed, strict=True)
                )
            )
            # Not what the preview last wrote: the whole rule (an animator's edit of an
            # unkeyed bone is a new static pose, an input: rebuild).
            if touched and static_pose.settle(obj, keep=True, restore=False):
                return True
            setattr(pb, prop, value)
            static_pose.note_shown(obj, pb, tuple(getattr(pb, prop)))
        return False

    def settle(self, scene: bpy.types.Scene, objects: list[bpy.types.Object]) -> None:
        """Objects not previewed: what a played bake left goes back (the preview settles
        its own objects as it writes them)."""
        for obj in objects:
            if obj.type == "ARMATURE" and not obj.ikd.live_preview:
                static_pose.settle(obj, keep=static_pose.could_write(obj))

    def restore_static(self, obj: bpy.types.Object) -> bool:
        """Put back the static rotation of every bone IKD keeps one of (an edit made since
        the last write is kept first)."""
        if obj.pose is None:
            return False
        static_pose.settle(obj, keep=False, restore=False)
        static_pose.put_back(obj)
        return True

    def persist(self) -> None:
        static_pose.persist()

    def forget_written(self) -> None:
        static_pose.forget()


PREVIEW = engine.engine(BoneAdapter())
_caches = PREVIEW.caches
invalidate = PREVIEW.invalidate
refresh = engine.refresh
refill_step = engine.refill_step
on_frame_change = engine.on_frame_change
__all__ = ["REFILL_CHUNK", "apply", "invalidate", "refresh", "restore_static", "suspended"]


def apply(obj: bpy.types.Object, scene: bpy.types.Scene) -> bool:
    """Pose the dynamic bones of ``obj`` at the scene's current frame. False if nothing to do."""
    return PREVIEW.apply(obj, scene)


def restore_static(obj: bpy.types.Object) -> bool:
    return PREVIEW.adapter.restore_static(obj)


@contextmanager
def suspended() -> Iterator[None]:
    """Blender's own pose while inside (every preview held); call :func:`refresh` after."""
    with engine.held():
        yield


def on_toggle(obj: bpy.types.Object) -> None:
    """Called when ``live_preview`` changes: show the KD pose, or put the keyed pose back."""
    PREVIEW.toggled(obj, bpy.context.scene, obj.ikd.live_preview)
