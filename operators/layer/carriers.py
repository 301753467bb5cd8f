"""The IKD layer in Blender: a Child Of constraint at the end of a dynamic bone's stack whose
target is an IKD-owned empty, parented to the armature and keyed once a frame with the bone's
KD delta in armature space.

Why this stage: past the constraint stack a bone's rotation channels no longer decide its pose
(a Copy Rotation, an IK chain, a driver override them), so the KD motion is added after the
stack as a delta ``D(t) K(t)^-1`` on the pose Blender evaluated (``K``). Child Of composes its
target's world matrix on the left of the bone's (``W^-1 P K`` in armature space, with an
identity inverse): an empty parented to the armature with the delta as its own transform gives
exactly ``delta K``. Why keys on an empty rather than setting the constraint every frame: a
frame change then costs Blender one curve evaluation per channel and nothing in Python, where
any write from a frame handler makes Blender evaluate (and copy) the whole rig a second time
(30 ms a frame on a 754-bone Rigify rig). Renders and farms play the keys with no add-on code.

Nothing of the preview's layer is saved: it is removed before a save and made again from the
cache after it, and removed when the preview is turned off. A bake's layer is kept (it is what
the baked action needs to play) until Clear IKD.
"""

from __future__ import annotations

import contextlib

import bpy
import numpy as np
from bpy.app.handlers import persistent

from .. import app_handlers
from ..curves import channels
from ..curves.fcurve_io import write_samples

PREVIEW = "preview"
BAKE = "bake"
_LOCATION = [("location", k) for k in range(3)]
_ROTATION = [("rotation_quaternion", k) for k in range(4)]


def carrier_name(obj: bpy.types.Object, bone: str, role: str) -> str:
    return f"IKD {role} {obj.name}:{bone}"


def carriers(obj: bpy.types.Object, role: str | None = None) -> list[bpy.types.Object]:
    """The layer's empties of ``obj`` (``role``: only the preview's or the bake's)."""
    return [
        o
        for o in bpy.data.objects
        if o.get("ikd_layer_of") == obj.name and (role is None or o.get("ikd_layer_role") == role)
    ]


def _carrier(obj: bpy.types.Object, bone: str, role: str) -> bpy.types.Object:
    name = carrier_name(obj, bone, role)
    empty = bpy.data.objects.get(name)
    if empty is None:
        empty = bpy.data.objects.new(name, None)
        empty["ikd_layer_of"], empty["ikd_layer_bone"], empty["ikd_layer_role"] = (
            obj.name,
            bone,
            role,
        )
        for collection in obj.users_collection[:1] or [bpy.context.scene.collection]:
            collection.objects.link(empty)
        empty.parent = obj
        empty.matrix_parent_inverse.identity()
        empty.rotation_mode = "QUATERNION"
        empty.hide_viewport = empty.hide_render = empty.hide_select = True
        empty.empty_display_size = 0.01
    return empty


def constraint_name(role: str) -> str:
    return f"IKD {role}"


def _constraint(pb: bpy.types.PoseBone, target: bpy.types.Object, role: str):
    """The bone's IKD Child Of, last in its stack, aimed at ``target``."""
    name = constraint_name(role)
    con = pb.constraints.get(name)
    if con is None or con.type != "CHILD_OF":
        if con is not None:
            pb.constraints.remove(con)
        con = pb.constraints.new("CHILD_OF")
        con.name = name
        con.show_expanded = False
    if con.target != target:
        con.target = target
    if con.set_inverse_pending:
        con.set_inverse_pending = False
    if any(abs(v - (i % 5 == 0)) > 0.0 for i, v in enumerate(np.ravel(con.inverse_matrix))):
        con.inverse_matrix.identity()
    last = len(pb.constraints) - 1
    index = list(pb.constraints).index(con)
    if index != last:
        pb.constraints.move(index, last)
    if con.mute:
        con.mute = False
    if con.influence != 1.0:
        con.influence = 1.0
    return con


def write(
    obj: bpy.types.Object,
    bones: list[str],
    frames: np.ndarray,
    deltas: np.ndarray,
    role: str = PREVIEW,
    action_name: str = "",
) -> None:
    """Key the layer of ``bones`` at ``frames``: ``deltas [F, n, 7]`` (location, then the
    rotation quaternion, armature space); linear keys, one a frame. ``action_name``: the
    armature's action a bake's layer belongs to (it is on while the armature plays it)."""
    for k, bone in enumerate(bones):
        empty = _carrier(obj, bone, role)
        empty["ikd_layer_action"] = action_name
        anim = empty.animation_data or empty.animation_data_create()
        action = anim.action
        name = f"{action_name} IKD {bone}" if action_name else f"IKD {role} {obj.name}:{bone}"
        if action is None or action.name != name:
            action = bpy.data.actions.get(name) or bpy.data.actions.new(name)
            channels.assign_action(empty, action)
        curves = channels.fcurve_collection(action, empty, create=True)
        for column, (path, index) in enumerate(_LOCATION + _ROTATION):
            fcurve = curves.find(path, index=index)
            if fcurve is None:
                fcurve = curves.new(path, index=index)
            write_samples(fcurve, frames, deltas[:, k, column])
            fcurve.update()
        empty.update_tag(refresh={"OBJECT", "TIME"})
        _constraint(obj.pose.bones[bone], empty, role)


def set_active(
    obj: bpy.types.Object, active: bool, role: str = PREVIEW, bones: list[str] | None = None
) -> None:
    """Mute or unmute the layer's constraints (``bones``: only theirs; Blender's own pose
    while muted)."""
    pose = obj.pose.bones
    name = constraint_name(role)
    if bones is None:
        bones = [pb.name for pb in pose if name in pb.constraints]
    for bone in bones:
        pb = pose.get(bone)
        con = pb.constraints.get(name) if pb is not None else None
        if con is not None and con.mute == active:
            con.mute = not active


def is_active(obj: bpy.types.Object, bones: list[str], role: str = PREVIEW) -> bool:
    """Every one of ``bones`` has its unmuted IKD constraint."""
    pose = obj.pose.bones
    name = constraint_name(role)
    for bone in bones:
        pb = pose.get(bone)
        con = pb.constraints.get(name) if pb is not None else None
        if con is None or con.mute or con.target is None:
            return False
    return True


def remove(obj: bpy.types.Object, role: str | None = PREVIEW) -> int:
    """Remove the layer of ``obj`` (``role`` None: preview and bake); how many bones it had."""
    gone = carriers(obj, role)
    for empty in gone:
        remove_carrier(obj, empty)
    return len(gone)


def remove_carrier(obj: bpy.types.Object, empty: bpy.types.Object) -> None:
    """One bone's layer: its constraint, its empty and the empty's keys."""
    pb = obj.pose.bones.get(empty["ikd_layer_bone"])
    name = constraint_name(empty["ikd_layer_role"])
    con = pb.constraints.get(name) if pb is not None else None
    if con is not None and con.target == empty:
        pb.constraints.remove(con)
    action = empty.animation_data.action if empty.animation_data else None
    bpy.data.objects.remove(empty)
    if action is not None and action.users == 0:
        bpy.data.actions.remove(action)


def remove_everywhere(role: str = PREVIEW) -> None:
    for obj in [o for o in bpy.data.objects if o.type == "ARMATURE"]:
        remove(obj, role)


def show(obj: bpy.types.Object, bones: list[str], frames: np.ndarray, deltas: np.ndarray) -> bool:
    """Make sure the preview's layer of ``bones`` is on: unmuted where it is there, keyed
    again from ``deltas`` where it is gone (after a save). True if anything changed."""
    if is_active(obj, bones):
        return False
    if all(bpy.data.objects.get(carrier_name(obj, b, PREVIEW)) is not None for b in bones):
        set_active(obj, True, PREVIEW, bones)
    else:
        write(obj, bones, frames, deltas)
    return True


def sync_bakes() -> None:
    """A bake's layer is on exactly while its armature plays the action it was baked for."""
    for name in list(_baked):
        empty = bpy.data.objects.get(name)
        if empty is None or empty.get("ikd_layer_role") != BAKE:
            _baked.discard(name)
            continue
        obj = bpy.data.objects.get(empty["ikd_layer_of"])
        pb = obj.pose.bones.get(empty["ikd_layer_bone"]) if obj is not None else None
        con = pb.constraints.get(constraint_name(BAKE)) if pb is not None else None
        if con is None:
            continue
        anim = obj.animation_data
        playing = anim.action.name if anim is not None and anim.action is not None else ""
        on = playing == empty.get("ikd_layer_action", "")
        if con.mute == on:
            con.mute = not on


@persistent
def on_depsgraph_update(scene: bpy.types.Scene, depsgraph) -> None:
    """An action assigned or unassigned (an Object update) may switch a bake's layer."""
    if _baked and any(isinstance(u.id, bpy.types.Object) for u in depsgraph.updates):
        sync_bakes()


@persistent
def on_frame_change_pre(*_args: object) -> None:
    """Before Blender evaluates a frame (a render, a playback after an action switch)."""
    if _baked:
        sync_bakes()


_baked: set[str] = set()  # the bake layers' empties (the handlers skip all work without)


def baked_now() -> None:
    _baked.update(o.name for o in bpy.data.objects if o.get("ikd_layer_role") == BAKE)
    sync_bakes()


@persistent
def on_save_pre(*_args: object) -> None:
    """Nothing of the preview's layer goes into a file (it is made again from the cache)."""
    remove_everywhere(PREVIEW)


@persistent
def on_load_post(*_args: object) -> None:
    """A file saved without the add-on's save handler (an autosave) may hold a preview
    layer whose keys nothing keeps up to date: gone, the preview makes its own."""
    remove_everywhere(PREVIEW)
    _baked.clear()
    baked_now()


_HANDLERS = (
    ("save_pre", on_save_pre),
    ("load_post", on_load_post),
    ("depsgraph_update_post", on_depsgraph_update),
    ("frame_change_pre", on_frame_change_pre),
)


def register() -> None:
    app_handlers.add(_HANDLERS)


def unregister() -> None:
    app_handlers.remove(_HANDLERS)
    with contextlib.suppress(AttributeError, RuntimeError):  # data gone while Blender quits
        remove_everywhere(PREVIEW)
