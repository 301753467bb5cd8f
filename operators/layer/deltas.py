"""Which dynamic bones go through the IKD layer, and their deltas over frames.

A dynamic chain goes through the layer, whole, when one of its bones is moved by more than its
own channels (a constraint, an IK chain, a driver, inherit rotation or local location off, its
scale): past its constraint stack only a stage after the stack can show the KD motion. The
deltas are computed parents first (``ikd_addon.motion.layer_deltas``): a bone that hangs
rigidly from the layer bone above it takes that bone's motion as computed; any other bone is
read from Blender with the levels above it already shown.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ...ikd_addon.errors import IKDError
from ...ikd_addon.motion.layer_deltas import (
    delta_channels,
    delta_onto,
    layer_levels,
    nearest_member_above,
    rigid_inverse,
)
from ..preview.engine import visiting_frames
from ..reading import rig_words
from ..reading.scene_data import ordered_bones, rig_rest
from . import carriers

# Reasons of ``PlayReport.moved`` that still carry a child rigidly with its parent.
_RIGID_REASONS = ("the scale of its parent",)


@dataclass
class LayerFrames:
    """The layer's bones and their deltas ``[F, n, 7]`` (location, rotation quaternion), and
    the values of their unkeyed rotation channels the deltas were computed from (their static
    pose is an input: the preview rebuilds when the animator moves one)."""

    bones: list[str]
    frames: np.ndarray
    deltas: np.ndarray
    static: tuple = ()

    def static_moved(self, obj: bpy.types.Object) -> bool:
        return static_pose(obj, self.bones, self.static) != self.static


def static_pose(obj: bpy.types.Object, bones: list[str], like: tuple) -> tuple:
    """Per bone of ``like`` (bone, property, unkeyed channel indices, values): the values of
    those channels now."""
    pose = obj.pose.bones
    out = []
    for bone, prop, unkeyed, _ in like:
        pb = pose.get(bone)
        value = tuple(getattr(pb, prop)) if pb is not None and hasattr(pb, prop) else ()
        out.append((bone, prop, unkeyed, tuple(value[i] for i in unkeyed if i < len(value))))
    return tuple(out)


def static_of(obj: bpy.types.Object, bones: list[str], keyed: list[list[bool]], props) -> tuple:
    """The snapshot ``LayerFrames.static`` of ``bones`` (``keyed``: per bone, which rotation
    channels a key sets; ``props``: each bone's rotation property)."""
    like = tuple(
        (bone, prop, tuple(i for i, k in enumerate(mask) if not k), ())
        for bone, prop, mask in zip(bones, props, keyed, strict=True)
        if not all(mask)
    )
    return static_pose(obj, bones, like)


def _chain_tops(obj: bpy.types.Object) -> dict[str, str]:
    """Each dynamic bone's top-most dynamic ancestor (its chain)."""
    pose = obj.pose.bones
    top: dict[str, str] = {}
    for bone in ordered_bones(obj):
        if pose[bone.name].ikd.dynamic:
            parent = bone.parent
            while parent is not None and parent.name not in top:
                parent = parent.parent
            top[bone.name] = top[parent.name] if parent is not None else bone.name
    return top


def _own_reasons(report, name: str) -> list[str]:
    return [r for r in report.moved.get(name, []) if not r.startswith(_RIGID_REASONS)]


def layer_bones(
    obj: bpy.types.Object, report, dynamic: set[str] | None = None, every_chain: bool = False
) -> list[str]:
    """The dynamic bones (of ``dynamic``; None: all) shown through the layer, parents first:
    every chain holding a bone moved by more than its channels, or shown scaled (with
    ``every_chain``: every chain)."""
    top = _chain_tops(obj)
    if dynamic is not None:
        top = {b: t for b, t in top.items() if b in dynamic}
    needing = {
        t for b, t in top.items() if every_chain or _own_reasons(report, b) or b in report.scaled
    }
    return [b.name for b in ordered_bones(obj) if top.get(b.name) in needing]


def preview_layers_every_chain(obj: bpy.types.Object) -> bool:
    """The preview shows every chain of a rig with bone constraints through the layer: a
    channel written from a frame handler makes Blender evaluate the whole rig again, every
    constraint of it (15 ms a frame on the 754-bone Rigify rig), the layer's keys nothing."""
    own = (carriers.constraint_name(carriers.PREVIEW), carriers.constraint_name(carriers.BAKE))
    return any(c.name not in own for pb in obj.pose.bones for c in pb.constraints)


def check_not_in_ik(obj: bpy.types.Object, members: list[str]) -> None:
    """Refuse a layer bone that an IK chain poses: Blender's IK solver sets the chain's pose
    after every constraint of its bones, so no stage of the stack can add to it."""
    inside = set(members)
    for pb in obj.pose.bones:
        for con in pb.constraints:
            if con.type not in ("IK", "SPLINE_IK") or con.mute or not getattr(con, "enabled", 1):
                continue
            bone, depth = pb.bone, 0
            while bone is not None and (con.chain_count == 0 or depth < con.chain_count):
                if bone.name in inside:
                    target = getattr(con, "subtarget", "") or ""
                    control = rig_words.control_of(obj, target) if target else None
                    instead = f"the IK control '{control}'" if control else "the IK target"
                    raise IKDError(
                        f"Dynamic bone '{bone.name}' is posed by the IK constraint"
                        f" '{con.name}' of '{pb.name}', which Blender solves after every"
                        " other constraint of its chain, so the dynamics cannot be added to"
                        f" it: make {instead} dynamic instead (the chain follows it), or"
                        " key the limb in FK and make its FK controls dynamic"
                    )
                bone, depth = bone.parent, depth + 1


def _rigid(obj: bpy.types.Object, report, members: list[str]) -> list[bool]:
    """Per member: it hangs rigidly from the member above it (nothing but keys moves it or
    the bones between them), so its evaluated pose is that member's motion on its own."""
    inside = set(members)
    out = []
    for name in members:
        bone = obj.data.bones[name]
        rigid = not _own_reasons(report, name)
        parent = bone.parent
        while rigid and parent is not None and parent.name not in inside:
            rigid = not _own_reasons(report, parent.name)
            parent = parent.parent
        out.append(rigid and parent is not None)
    return out


def _sample(obj: bpy.types.Object, frames: np.ndarray, shown: list[str], role: str) -> np.ndarray:
    """Blender's armature-space pose matrices ``[F, B, 4, 4]`` (parents first) at ``frames``
    with the layer of ``shown`` on and the rest of it off."""
    scene = bpy.context.scene
    order = {b.name: i for i, b in enumerate(ordered_bones(obj))}
    pose_order = np.array([order[pb.name] for pb in obj.pose.bones])
    count = len(pose_order)
    mats = np.empty((len(frames), count, 4, 4))
    buf = np.empty(count * 16, np.float32)
    with visiting_frames(scene):
        carriers.set_active(obj, False, carriers.BAKE)
        carriers.set_active(obj, False, role)
        carriers.set_active(obj, True, role, shown)
        for k, f in enumerate(frames):
            scene.frame_set(int(f))
            obj.pose.bones.foreach_get("matrix", buf)
            mats[k, pose_order] = buf.reshape(count, 4, 4).transpose(0, 2, 1)
        carriers.set_active(obj, False, role)
        carriers.sync_bakes()
    return mats


def compute(
    obj: bpy.types.Object,
    frames: np.ndarray,
    members: list[str],
    kd_rotation: np.ndarray,
    report,
    role: str = carriers.PREVIEW,
) -> LayerFrames:
    """The layer of ``members`` (parents first) at whole ``frames``: each turns into its KD
    rotation ``kd_rotation [F, n, 4]`` (armature space) about its head as Blender shows it.
    The layer is keyed as it goes (a level reads the levels above it shown) and left off."""
    names = [b.name for b in ordered_bones(obj)]
    index = {n: i for i, n in enumerate(names)}
    parents, _, _ = rig_rest(obj)
    rig_members = np.array([index[n] for n in members], int)
    levels = layer_levels(parents, rig_members)
    above = nearest_member_above(parents, rig_members)
    rigid = _rigid(obj, report, members)
    played = _sample(obj, frames, [], role)
    count = len(frames)
    deltas = np.zeros((count, len(members), 4, 4))
    motion = np.zeros_like(deltas)
    out = np.zeros((count, len(members), 7))
    for level in range(int(levels.max()) + 1 if len(members) else 0):
        here = np.flatnonzero(levels == level)
        done = np.flatnonzero(levels < level)
        evaluated = played
        if level > 0 and not all(rigid[k] for k in here):
            carriers.write(obj, [members[k] for k in done], frames, out[:, done], role)
            evaluated = _sample(obj, frames, [members[k] for k in done], role)
        for k in here:
            b = rig_members[k]
            carried = level > 0 and rigid[k]
            pose = motion[:, above[k]] @ played[:, b] if carried else evaluated[:, b]
            deltas[:, k] = delta_onto(kd_rotation[:, k], pose)
            motion[:, k] = deltas[:, k] @ pose @ rigid_inverse(played[:, b])
            out[:, k] = delta_channels(deltas[:, k])
    if len(members):
        carriers.write(obj, members, frames, out, role)
        carriers.set_active(obj, False, role)
    return LayerFrames(list(members), np.asarray(frames, float), out)
