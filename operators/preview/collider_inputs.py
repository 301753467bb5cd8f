"""What an armature's colliders are read from, so that the preview drops its cache when one
of them is edited: the collision collection's members, every object their motion reads (the
colliders, their parents and constraint targets, up the chain) with its edit state, and the
actions that move them.

The check runs only when Blender reports an edit (a depsgraph update), never on a frame
change. An animated object's placement (and an animated armature's pose) comes from its keys
(an edit of its action), so only an unanimated object's placement and an unanimated armature's
pose count; what a frame change does to them never does. A collider parented to the armature
itself puts the armature's own action among them: on a dynamic bone, where it is shown follows
the KD pose of its carrier's whole chain, so an edit of any key drops the cache.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np


@dataclass(frozen=True)
class ColliderInputs:
    members: frozenset[str]  # the objects of the collision collection (and those inside it)
    objects: dict[str, tuple]  # every object the colliders' motion reads -> its edit state
    actions: frozenset[str]  # the actions that move them


def _targets(obj: bpy.types.Object) -> list[bpy.types.Object]:
    cons = list(obj.constraints)
    if obj.pose is not None:
        cons += [c for pb in obj.pose.bones for c in pb.constraints]
    return [t for c in cons if (t := getattr(c, "target", None)) is not None]


def _actions(obj: bpy.types.Object) -> set[str]:
    anim = obj.animation_data
    if anim is None:
        return set()
    names = {anim.action.name} if anim.action is not None else set()
    names |= {s.action.name for t in anim.nla_tracks for s in t.strips if s.action is not None}
    return names


def _constraint_state(con: bpy.types.Constraint) -> tuple:
    target = getattr(con, "target", None)
    return (
        con.name,
        con.type,
        con.mute,
        round(con.influence, 9),
        target.name if target is not None else "",
        getattr(con, "subtarget", ""),
    )


def edit_state(obj: bpy.types.Object) -> tuple:
    """What an edit of ``obj`` can change of a collider's motion or shape (not the IKD
    collider settings: any IKD setting drops every cache already)."""
    anim = obj.animation_data
    animated = anim is not None and (anim.action is not None or len(anim.nla_tracks))
    bones, posed = (), None
    if obj.pose is not None:
        if not animated:  # an unanimated armature's pose is where its capsules are
            basis = np.empty(len(obj.pose.bones) * 16, np.float32)
            obj.pose.bones.foreach_get("matrix_basis", basis)
            posed = basis.tobytes()
        bones = tuple(
            (pb.name, tuple(_constraint_state(c) for c in pb.constraints))
            for pb in obj.pose.bones
            if len(pb.constraints)
        )
    return (
        obj.type,
        obj.parent.name if obj.parent is not None else "",
        obj.parent_type,
        obj.parent_bone,
        tuple(v for row in obj.matrix_parent_inverse for v in row),
        None if animated else tuple(v for row in obj.matrix_basis for v in row),
        obj.empty_display_type,
        obj.empty_display_size,
        tuple(_constraint_state(c) for c in obj.constraints),
        bones,
        posed,
        tuple(sorted(_actions(obj))),
        tuple((d.data_path, d.array_index, d.driver.expression) for d in anim.drivers)
        if anim is not None
        else (),
    )


def collider_inputs(armature: bpy.types.Object) -> ColliderInputs | None:
    """What ``armature``'s colliders are read from (None: no collision collection)."""
    collection = armature.ikd.collision_collection
    if collection is None:
        return None
    members = frozenset(o.name for o in collection.all_objects)
    seen: dict[str, bpy.types.Object] = {}
    todo = list(collection.all_objects)
    while todo:
        obj = todo.pop()
        if obj.name in seen:
            continue
        seen[obj.name] = obj
        todo += _targets(obj)
        if obj.parent is not None:
            todo.append(obj.parent)
    actions: set[str] = set()
    for obj in seen.values():
        actions |= _actions(obj)
    return ColliderInputs(
        members,
        {name: edit_state(obj) for name, obj in seen.items() if name != armature.name},
        frozenset(actions),
    )


def edited(inputs: ColliderInputs, armature: bpy.types.Object, update) -> bool:
    """Whether the datablock of a depsgraph ``update`` changes ``armature``'s colliders."""
    block = getattr(update.id, "original", update.id)
    if isinstance(block, bpy.types.Action):
        return block.name in inputs.actions
    if isinstance(block, bpy.types.Collection):
        collection = armature.ikd.collision_collection
        now = frozenset(o.name for o in collection.all_objects) if collection else frozenset()
        return now != inputs.members
    if isinstance(block, bpy.types.Object) and block.name in inputs.objects:
        obj = bpy.data.objects.get(block.name)
        return obj is None or edit_state(obj) != inputs.objects[block.name]
    return False
