"""The live preview of an armature's dynamic bones: the engine's adapter for pose bones.

What the engine caches are the rotation channels of the dynamic bones, computed exactly as
``ikd.bake`` computes them (``reading.kd_pose``). The cache is dropped when keys (only the
frames an edit reaches), IKD settings, the object's placement (moved by hand), gravity, the
frame rate, the frame range, the rest pose, a rotation mode, the parenting, a constraint (its
kind, switch, influence or target), a driver, the NLA or the static pose of an unkeyed
dynamic bone change, or a collider is edited (``collider_inputs``); a solve's own frame
changes neither show nor rebuild it.

Where no key sets a rotation channel (a tail, hair) the value the preview writes would be the
bone's static pose, so IKD keeps the animator's static rotation (``reading.static_pose``)
before the first write and puts it back whenever the engine asks (see ``engine``).
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ...ikd_addon.dynamics.simulation import KDSimulator
from ...ikd_addon.numerics.rotation_modes import data_path
from ..layer import carriers
from ..layer.deltas import LayerFrames, preview_layers_every_chain
from ..reading import static_pose
from ..reading.kd_pose import kd_frames, kd_trajectory
from ..reading.kd_setup import simulator
from ..reading.scene_data import read_trajectory
from . import engine, refill
from .collider_inputs import ColliderInputs, collider_inputs
from .collider_inputs import edited as collider_edited
from .engine import Cache, Frames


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
    layer: LayerFrames | None = None  # the bones shown through the IKD layer, their deltas
    colliders: ColliderInputs | None = None  # what the colliders were read from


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

    def __init__(self) -> None:
        # object -> rotation property -> every pose bone's values as the preview last left
        # them: a frame change whose unkeyed channels still hold them needs no look at the
        # static pose (``reading.static_pose`` has the rule).
        self.written: dict[str, dict[str, np.ndarray]] = {}
        # Objects whose armature data changed since their parents were read: bones can only be
        # parented anew through the armature, so the parents are read again only then.
        self.restructured: set[str] = set()
        # object -> every pose bone's rotation mode when the preview last wrote it
        self.modes: dict[str, bytes] = {}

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
            _modes(obj),
            parents,
        )

    def edit_inputs(self, obj: bpy.types.Object) -> tuple:
        """The constraints, the drivers and the NLA: read when Blender reports an edit of
        the object, not on every frame change (that must stay cheap)."""
        return constraint_state(obj), animation_state(obj)

    def build(self, obj: bpy.types.Object, frames: np.ndarray) -> Cache:
        trajectory = kd_trajectory(obj, frames)
        sim = simulator(obj, trajectory)
        every_chain = preview_layers_every_chain(obj)
        result = kd_frames(obj, frames, trajectory, sim, continuous=False, every_chain=every_chain)
        # Frames an edit reaches are known from the keys alone when only keys move the
        # bones (what else Blender plays is read over the whole range, and the layer is keyed
        # over it: rebuilt whole).
        incremental = (
            trajectory.offsets is None and trajectory.cycle is None and result.layer is None
        )
        watched = _with_ancestors(obj, result.bones + result.layer_bones)
        context = BoneContext(
            [data_path(mode) for mode in result.modes],
            result.keyed,
            sim,
            incremental,
            watched,
            _parents(obj, watched),
            layer=result.layer,
            colliders=collider_inputs(obj),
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
            result = kd_frames(
                obj, frames, trajectory, context.sim, continuous=False, with_layer=False
            )
        else:  # the placement of a moving object is read with the frames: all anew
            every_chain = context.layer is not None and preview_layers_every_chain(obj)
            result = kd_frames(
                obj, frames, continuous=False, with_layer=False, every_chain=every_chain
            )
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
        if context.layer is not None:  # keyed once for every cached frame: nothing a frame
            layer = context.layer
            if layer.static_moved(obj):  # the animator posed an unkeyed bone: an input
                return True
            carriers.show(obj, layer.bones, layer.frames, layer.deltas)
        if context.groups is None:
            context.groups = _channel_groups(obj, frames)
        pose = obj.pose.bones
        last = self.written.get(obj.name)
        now = {}
        touched = last is None
        for group in context.groups:
            values = np.empty(len(pose) * group.width, np.float32)
            pose.foreach_get(group.prop, values)
            now[group.prop] = values = values.reshape(len(pose), group.width)
            before = None if last is None else last.get(group.prop)
            if (
                before is None
                or before.shape != values.shape
                or ((values[group.rows] != before[group.rows]) & group.unkeyed).any()
            ):
                touched = True
        # Not what the preview last wrote: the whole rule (an animator's edit of an unkeyed
        # bone is a new static pose, an input: rebuild).
        if touched and static_pose.settle(obj, keep=True, restore=False):
            self.written.pop(obj.name, None)
            return True
        last = self.written.setdefault(obj.name, {})
        for group in context.groups:
            values = now[group.prop]
            values[group.rows] = np.stack([row[k] for k in group.bones])
            pose.foreach_set(group.prop, values.ravel())
            last[group.prop] = values
            static_pose.note_shown_rows(
                obj.name, [frames.channels[k] for k in group.bones], values[group.rows]
            )
        self.modes[obj.name] = _modes(obj)
        # A bulk write runs no property update: tag the pose, as a channel assignment would,
        # so that Blender evaluates it again after the frame-change handlers.
        obj.update_tag(refresh={"DATA"})
        return False

    def moved(self, obj: bpy.types.Object) -> bool:
        last = self.written.get(obj.name)
        pose = obj.pose.bones if obj.pose is not None else None
        if not last or pose is None:
            return False
        if self.modes.get(obj.name) != _modes(obj):
            return True
        for prop, before in last.items():
            if before.size != len(pose) * before.shape[-1]:
                return True
            values = np.empty(before.size, np.float32)
            pose.foreach_get(prop, values)
            if (values != before.ravel()).any():
                return True
        return False

    def settle(
        self, scene: bpy.types.Scene, objects: list[bpy.types.Object], frame_change: bool
    ) -> None:
        """Objects not previewed: what a played bake left goes back (the preview settles
        its own objects as it writes them). On a frame change only where a bake plays: an
        armature IKD writes nothing into costs nothing there."""
        for obj in objects:
            if obj.type != "ARMATURE" or obj.ikd.live_preview:
                continue
            playing = static_pose.bake_plays(obj)
            if playing or not frame_change:
                static_pose.settle(obj, keep=playing)

    def restore_static(self, obj: bpy.types.Object) -> bool:
        """Put back the static rotation of every bone IKD keeps one of (an edit made since
        the last write is kept first)."""
        if obj.pose is None:
            return False
        carriers.set_active(obj, False)
        static_pose.settle(obj, keep=False, restore=False)
        static_pose.put_back(obj)
        self.written.pop(obj.name, None)
        return True

    def persist(self) -> None:
        static_pose.persist()

    def forget_written(self) -> None:
        static_pose.forget()
        self.written.clear()
        self.modes.clear()

    def dependents(self, update: bpy.types.DepsgraphUpdate, caches: dict[str, Cache]) -> list[str]:
        """The armatures whose colliders the update edits (their keys, placement, shape,
        parent, constraints, the collection's members): rebuilt whole."""
        found = []
        for name, cache in caches.items():
            inputs = cache.frames.context.colliders
            obj = bpy.data.objects.get(name)
            if inputs is not None and obj is not None and collider_edited(inputs, obj, update):
                found.append(name)
        return found

    def data_updated(self, update: bpy.types.DepsgraphUpdate) -> None:
        if isinstance(update.id, bpy.types.Armature):
            data = getattr(update.id, "original", update.id)
            self.restructured.update(
                o.name for o in bpy.data.objects if o.type == "ARMATURE" and o.data == data
            )


def _modes(obj: bpy.types.Object) -> bytes:
    modes = np.empty(len(obj.pose.bones), np.int32)
    obj.pose.bones.foreach_get("rotation_mode", modes)
    return modes.tobytes()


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
apply, invalidate = PREVIEW.apply, PREVIEW.invalidate
restore_static = PREVIEW.adapter.restore_static
refresh, refill_step, on_frame_change = engine.refresh, engine.refill_step, engine.on_frame_change
__all__ = ["apply", "invalidate", "refresh", "restore_static"]


def on_toggle(obj: bpy.types.Object) -> None:
    """Called when ``live_preview`` changes: show the KD pose, or put the keyed pose back
    (and take the preview's IKD layer away)."""
    PREVIEW.toggled(obj)
    if not obj.ikd.live_preview:
        carriers.remove(obj)
