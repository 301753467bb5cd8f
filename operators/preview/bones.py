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
    parents: tuple = ()  # the parent of each watched bone when the cache was made
    groups: list[_Channels] | None = None  # the bones per rotation property, made on first show


@dataclass
class _Channels:
    """The dynamic bones that share one rotation property, as rows of the pose's bulk arrays."""

    prop: str
    width: int
    rows: np.ndarray  # pose-bone indices
    bones: np.ndarray  # indices into the cached channels
    unkeyed: np.ndarray  # [len(rows), width]: no key sets the channel (its value is static)


def _channel_groups(obj: bpy.types.Object, frames: Frames) -> list[_Channels]:
    context: BoneContext = frames.context
    index = {pb.name: i for i, pb in enumerate(obj.pose.bones)}
    by_prop: dict[str, list[int]] = {}
    for k, prop in enumerate(context.props):
        by_prop.setdefault(prop, []).append(k)
    return [
        _Channels(
            prop,
            len(context.keyed[ks[0]]),
            np.array([index[frames.channels[k]] for k in ks]),
            np.array(ks),
            ~np.array([context.keyed[k] for k in ks], dtype=bool),
        )
        for prop, ks in by_prop.items()
    ]


class BoneAdapter:
    kind = "bones"
    other_actions_matter = False  # keyed settings live in the armature's own action

    def __init__(self) -> None:
        # object -> rotation property -> every pose bone's values as the preview last left
        # them, to tell an animator's edit of an unkeyed channel (it becomes the new static
        # value) from the preview's own.
        self.written: dict[str, dict[str, np.ndarray]] = {}
        self.kept: set[str] = set()  # objects whose dynamic bones have their static pose kept
        # Objects whose armature data changed since their parents were read: bones can only be
        # parented anew through the armature, so the parents are read again only then.
        self.restructured: set[str] = set()

    def previewed(self, scene: bpy.types.Scene) -> list[bpy.types.Object]:
        return [o for o in scene.objects if o.type == "ARMATURE" and o.ikd.live_preview]

    def owners(self) -> list[bpy.types.Object]:
        return [o for o in bpy.data.objects if o.type == "ARMATURE"]

    def action_name(self, obj: bpy.types.Object) -> str:
        anim = obj.animation_data
        return anim.action.name if anim is not None and anim.action is not None else ""

    def inputs(self, obj: bpy.types.Object, scene: bpy.types.Scene, cache: Cache) -> tuple:
        """Gravity, frame rate, the rest pose, the rotation modes (bulk reads), and the parents
        of the bones the dynamics read, read again only after the armature changed."""
        bones = obj.data.bones
        rest = np.empty(len(bones) * 16, np.float32)
        bones.foreach_get("matrix_local", rest)
        modes = np.empty(len(obj.pose.bones), np.int32)
        obj.pose.bones.foreach_get("rotation_mode", modes)
        context: BoneContext = cache.frames.context
        parents = context.parents
        if obj.name in self.restructured:
            self.restructured.discard(obj.name)
            parents = _parents(obj, context.watched)
        return (
            tuple(scene.gravity),
            scene.use_gravity,
            scene.render.fps,
            scene.render.fps_base,
            rest.tobytes(),
            modes.tobytes(),
            parents,
        )

    def build(self, obj: bpy.types.Object, frames: np.ndarray) -> Cache:
        self.kept.discard(obj.name)  # the dynamic bones may have changed: keep them anew
        trajectory = kd_trajectory(obj, frames)
        sim = simulator(obj, trajectory)
        result = kd_frames(obj, frames, trajectory, sim)
        # Frames an edit reaches are known from the keys alone when only keys move the
        # bones (what else Blender plays is read over the whole range: rebuilt whole).
        incremental = trajectory.offsets is None and trajectory.cycle is None
        watched = _with_ancestors(obj, result.bones)
        context = BoneContext(
            [data_path(mode) for mode in result.modes],
            result.keyed,
            sim,
            incremental,
            watched,
            _parents(obj, watched),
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
            result = kd_frames(obj, frames, trajectory, context.sim)
        else:  # the placement of a moving object is read with the frames: all anew
            result = kd_frames(obj, frames)
        return Frames(result.bones, result.values, context)

    def key_snapshot(self, obj: bpy.types.Object) -> object:
        return refill.key_snapshot(obj)

    def edited_frames(self, cache: Cache, after: object) -> np.ndarray | None:
        return refill.edited_frames(
            cache.keys, after, cache.window_frames, cache.frame_start, cache.frame_end
        )

    def write(self, obj: bpy.types.Object, frames: Frames, row: list[np.ndarray]) -> bool:
        """One bulk read and one bulk write per rotation property, whatever the bone count."""
        context: BoneContext = frames.context
        if context.groups is None:
            context.groups = _channel_groups(obj, frames)
        pose = obj.pose.bones
        if obj.name not in self.kept:
            self._keep_static(obj, frames)
        last = self.written.setdefault(obj.name, {})
        now = {}
        edited = False
        for group in context.groups:
            values = np.empty(len(pose) * group.width, np.float32)
            pose.foreach_get(group.prop, values)
            now[group.prop] = values = values.reshape(len(pose), group.width)
            before = last.get(group.prop)
            if before is not None and before.shape == values.shape:
                moved = (values[group.rows] != before[group.rows]) & group.unkeyed
                if moved.any():  # the animator set an unkeyed channel: a new static value
                    self._new_static(pose, group, values, moved)
                    before[group.rows] = values[group.rows]
                    edited = True
        if edited:  # the static pose is an input: recompute, then show
            return True
        for group in context.groups:
            values = now[group.prop]
            values[group.rows] = np.stack([row[k] for k in group.bones])
            pose.foreach_set(group.prop, values.ravel())
            last[group.prop] = values
        # A bulk write runs no property update: tag the pose, as a channel assignment would,
        # so that Blender evaluates it again after the frame-change handlers.
        obj.update_tag(refresh={"DATA"})
        return False

    def _keep_static(self, obj: bpy.types.Object, frames: Frames) -> None:
        """Keep each dynamic bone's static rotation before the preview first writes it."""
        context: BoneContext = frames.context
        pose = obj.pose.bones
        for name, prop in zip(frames.channels, context.props, strict=True):
            pb = pose[name]
            settings = pb.ikd
            if not settings.static_kept:
                current = tuple(getattr(pb, prop))
                settings.static_rotation = (*current, 0.0)[:4] if len(current) == 3 else current
                settings.static_kept = True
        self.kept.add(obj.name)

    def _new_static(self, pose, group: _Channels, values: np.ndarray, moved: np.ndarray) -> None:
        for r in np.flatnonzero(moved.any(axis=1)):
            settings = pose[int(group.rows[r])].ikd
            static = list(settings.static_rotation)
            for i in np.flatnonzero(moved[r]):
                static[i] = float(values[group.rows[r], i])
            settings.static_rotation = static

    def restore_static(self, obj: bpy.types.Object) -> bool:
        """Put back the static rotation of every bone the preview wrote. True if any."""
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
            restored = True
        self.written.pop(obj.name, None)
        self.kept.discard(obj.name)
        return restored

    def forget_written(self) -> None:
        self.written.clear()
        self.kept.clear()

    def data_updated(self, update: bpy.types.DepsgraphUpdate) -> None:
        if isinstance(update.id, bpy.types.Armature):
            data = getattr(update.id, "original", update.id)
            self.restructured.update(
                o.name for o in bpy.data.objects if o.type == "ARMATURE" and o.data == data
            )


def _parents(obj: bpy.types.Object, names: list[str]) -> tuple[str, ...]:
    bones = obj.data.bones
    return tuple(_parent_name(bones.get(name)) for name in names)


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
# The bone preview's handles, for the operators, the tests and the bench.
_caches = PREVIEW.caches
apply, invalidate, on_toggle = PREVIEW.apply, PREVIEW.invalidate, PREVIEW.toggled
restore_static = PREVIEW.adapter.restore_static
refresh, refill_step, on_frame_change = engine.refresh, engine.refill_step, engine.on_frame_change
__all__ = ["REFILL_CHUNK", "apply", "invalidate", "refresh", "restore_static"]
