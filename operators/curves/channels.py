"""Finding an armature's F-curves across Blender versions.

From Blender 4.4 on, F-curves live in a channelbag per action slot; ``Action.fcurves`` is kept in
4.4 and 4.5 only as a legacy view of the first slot (writing through it creates a slot nobody
plays) and is gone in 5.0. 4.2 and 4.3 only have ``action.fcurves``. So wherever actions have
slots, the extension reads and writes the channelbag of the slot the armature plays; everything
else in the extension goes through here.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy

from ...ikd_addon.numerics import rotation_modes


def _slot_for(action: bpy.types.Action, obj: bpy.types.Object):
    """The slot ``obj`` uses in ``action`` (matched by identifier for copies of the action)."""
    anim = obj.animation_data
    slot = getattr(anim, "action_slot", None) if anim else None
    slots = getattr(action, "slots", None)
    if slots is None:
        return None
    if slot is not None:
        for candidate in slots:
            if candidate.identifier == slot.identifier:
                return candidate
    return slots[0] if len(slots) else None


def _ensure_channelbag(action: bpy.types.Action, slot):
    """The channelbag for ``slot``, made if missing (``anim_utils`` has a helper from 5.0 on;
    4.4 and 4.5 take the same steps here: first layer, first keyframe strip, its channelbag)."""
    from bpy_extras import anim_utils

    ensure = getattr(anim_utils, "action_ensure_channelbag_for_slot", None)
    if ensure is not None:
        return ensure(action, slot)
    layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
    return strip.channelbag(slot, ensure=True)


def fcurve_collection(action: bpy.types.Action, obj: bpy.types.Object, create: bool = False):
    """The F-curve collection of ``obj``'s slot in ``action`` (or None if there is none)."""
    if not hasattr(action, "slots"):
        return action.fcurves
    from bpy_extras import anim_utils

    slot = _slot_for(action, obj)
    if slot is None:
        if not create:
            return None
        slot = action.slots.new(id_type="OBJECT", name=obj.name)
        anim = obj.animation_data
        if anim is not None and anim.action == action and anim.action_slot is None:
            anim.action_slot = slot  # so that obj plays the curves written into it
    if create:
        bag = _ensure_channelbag(action, slot)
    else:
        bag = anim_utils.action_get_channelbag_for_slot(action, slot)
    return bag.fcurves if bag is not None else None


def assign_action(owner: bpy.types.ID, action: bpy.types.Action) -> None:
    """Play ``action`` on ``owner`` (an object, a shape-key datablock) in the slot it played
    before: a baked copy carries the same slot identifiers as its source."""
    anim = owner.animation_data or owner.animation_data_create()
    slot = getattr(anim, "action_slot", None)
    identifier = slot.identifier if slot is not None else None
    anim.action = action
    if identifier is not None and hasattr(action, "slots"):
        for candidate in action.slots:
            if candidate.identifier == identifier:
                anim.action_slot = candidate
                break


def new_fcurve(curves, data_path: str, index: int, group: str = ""):
    """A new F-curve in ``curves``, in the group ``group`` where the collection takes one
    (channelbags of 5.0 on call the argument ``group_name``, ``Action.fcurves`` of 4.2 and 4.3
    ``action_group``; the channelbags of 4.4 and 4.5 take none)."""
    parameters = curves.bl_rna.functions["new"].parameters
    for name in ("group_name", "action_group"):
        if name in parameters:
            return curves.new(data_path, index=index, **{name: group})
    return curves.new(data_path, index=index)


def find_fcurve(action: bpy.types.Action, obj: bpy.types.Object, data_path: str, index: int):
    curves = fcurve_collection(action, obj)
    if curves is None:
        return None
    return curves.find(data_path, index=index)


def bone_path(bone: str, prop: str) -> str:
    return f'pose.bones["{bpy.utils.escape_identifier(bone)}"].{prop}'


@dataclass(frozen=True)
class Channel:
    """One animatable scalar of a pose bone."""

    bone: str
    prop: str
    index: int

    @property
    def data_path(self) -> str:
        return bone_path(self.bone, self.prop)


def rotation_channels(pose_bone: bpy.types.PoseBone) -> list[Channel]:
    mode = pose_bone.rotation_mode
    prop = rotation_modes.data_path(mode)
    return [Channel(pose_bone.name, prop, i) for i in range(rotation_modes.channel_count(mode))]


def location_channels(pose_bone: bpy.types.PoseBone) -> list[Channel]:
    return [Channel(pose_bone.name, "location", i) for i in range(3)]


def current_value(pose_bone: bpy.types.PoseBone, channel: Channel) -> float:
    """The channel's static value: what the bone holds where no key sets it (what the live
    preview or a played bake left in a dynamic bone is not: IKD keeps the animator's value,
    see ``reading.static_pose``)."""
    settings = getattr(pose_bone, "ikd", None)
    if (
        settings is not None
        and settings.static_kept
        and settings.dynamic
        and channel.prop.startswith("rotation")
    ):
        return float(settings.static_rotation[channel.index])
    return float(getattr(pose_bone, channel.prop)[channel.index])
