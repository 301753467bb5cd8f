"""The whole state of the file an operator may touch, to compare exactly: every action (its
slots, every curve of every slot in order with all it holds: keys with every key property and
their selection, group, flags, extrapolation, modifiers), IKD's bookkeeping on each action, what
every object plays, every pose value and every bone's IKD settings (the static pose kept by the
preview included).

A failed or refused operator must leave :func:`file_state` as it was."""

from __future__ import annotations

import bpy
import numpy as np

_KEY_FLOATS = (("co", 2), ("handle_left", 2), ("handle_right", 2))
_KEY_SCALARS = ("back", "amplitude", "period")
_KEY_ENUMS = ("interpolation", "easing", "handle_left_type", "handle_right_type", "type")
_KEY_FLAGS = ("select_control_point", "select_left_handle", "select_right_handle")
_CURVE_FLAGS = ("lock", "mute", "hide", "select", "is_valid", "color_mode", "auto_smoothing")


def _bags(action: bpy.types.Action):
    """(slot identifier, F-curves, groups) of every slot's curves (one set before slots)."""
    if not hasattr(action, "layers"):
        yield "", action.fcurves, action.groups
        return
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                yield (bag.slot.identifier if bag.slot else ""), bag.fcurves, bag.groups


def _curves(action: bpy.types.Action):
    for _, curves, _ in _bags(action):
        yield from curves


def _keys(fc) -> tuple:
    """The keys of a curve exactly as stored (what ``fcurve_io`` reads and writes)."""
    n = len(fc.keyframe_points)
    parts = [fc.extrapolation]
    for attr, width in (*_KEY_FLOATS, *((name, 1) for name in _KEY_SCALARS)):
        buf = np.empty(n * width, np.float32)
        fc.keyframe_points.foreach_get(attr, buf)
        parts.append(buf.tobytes())
    for attr in _KEY_ENUMS:
        buf = np.empty(n, np.int32)
        fc.keyframe_points.foreach_get(attr, buf)
        parts.append(buf.tobytes())
    return tuple(parts)


def _key_selection(fc) -> bytes:
    n = len(fc.keyframe_points)
    out = b""
    for attr in _KEY_FLAGS:
        buf = np.empty(n, np.int32)
        fc.keyframe_points.foreach_get(attr, buf)
        out += buf.tobytes()
    return out


def rna_values(struct) -> tuple:
    """Every plain property of an RNA struct (a modifier), collections of structs included."""
    out = []
    for prop in struct.bl_rna.properties:
        name = prop.identifier
        if name == "rna_type" or prop.type == "POINTER":
            continue
        value = getattr(struct, name)
        if prop.type == "COLLECTION":
            value = tuple(rna_values(item) for item in value)
        elif hasattr(value, "__len__") and not isinstance(value, str):
            value = tuple(value)
        out.append((name, value))
    return tuple(out)


def curve_state(fc) -> tuple:
    """All a curve holds: its channel, keys, key selection, group, flags and modifiers."""
    return (
        fc.data_path,
        fc.array_index,
        fc.group.name if fc.group else None,
        _keys(fc),
        _key_selection(fc),
        tuple(getattr(fc, flag) for flag in _CURVE_FLAGS),
        tuple(fc.color),
        tuple(rna_values(m) for m in fc.modifiers),
    )


def slot_keys(action: bpy.types.Action, owner: bpy.types.ID) -> dict:
    """Every key of the curves of ``owner``'s slot in ``action``, by channel, exactly."""
    from ikd.operators.curves import channels

    return {
        (fc.data_path, fc.array_index): _keys(fc)
        for fc in channels.fcurve_collection(action, owner) or []
    }


def slot_curves(action: bpy.types.Action, owner: bpy.types.ID) -> dict:
    """All of every curve of ``owner``'s slot in ``action``, by channel."""
    from ikd.operators.curves import channels

    return {
        (fc.data_path, fc.array_index): curve_state(fc)
        for fc in channels.fcurve_collection(action, owner) or []
    }


def action_keys(action: bpy.types.Action) -> dict:
    return {(fc.data_path, fc.array_index, k): _keys(fc) for k, fc in enumerate(_curves(action))}


def action_state(action: bpy.types.Action) -> tuple:
    ikd = action.ikd
    slots = tuple(s.identifier for s in getattr(action, "slots", ()))
    bags = tuple(
        (
            slot,
            tuple((g.name, g.lock, g.mute, g.show_expanded) for g in groups),
            tuple(curve_state(fc) for fc in curves),
        )
        for slot, curves, groups in _bags(action)
    )
    return (
        slots,
        bags,
        action.use_fake_user,
        action.library is not None,
        ikd.written,
        ikd.baked,
        *(getattr(p, "name", None) for p in (ikd.original, ikd.before_bake, ikd.bake_source)),
    )


def pose_values(obj: bpy.types.Object) -> dict:
    return {
        pb.name: (
            tuple(pb.location),
            tuple(pb.rotation_quaternion),
            tuple(pb.rotation_euler),
            tuple(pb.rotation_axis_angle),
            tuple(pb.scale),
        )
        for pb in obj.pose.bones
    }


def bone_state(obj: bpy.types.Object) -> dict:
    """Every pose value and IKD setting of every bone (the kept static pose included)."""
    values = pose_values(obj)
    return {
        pb.name: (
            pb.rotation_mode,
            *values[pb.name],
            pb.ikd.dynamic,
            pb.ikd.static_kept,
            tuple(pb.ikd.static_rotation),
            pb.ikd.frequency,
            pb.ikd.damping_ratio,
            pb.ikd.gravity_factor,
        )
        for pb in obj.pose.bones
    }


def _plays(obj: bpy.types.Object) -> tuple:
    anim = obj.animation_data
    if anim is None:
        return ()
    slot = getattr(anim, "action_slot", None)
    strips = tuple(
        (track.name, strip.name, strip.action.name if strip.action else None)
        for track in anim.nla_tracks
        for strip in track.strips
    )
    return (
        anim.action.name if anim.action else None,
        slot.identifier if slot is not None else None,
        strips,
    )


def file_state() -> dict:
    """Everything above, for every action and every armature."""
    actions = {a.name: action_state(a) for a in bpy.data.actions}
    objects = {
        o.name: (
            _plays(o),
            bone_state(o) if o.type == "ARMATURE" else None,
            tuple(b.name for b in o.data.bones) if o.type == "ARMATURE" else None,
        )
        for o in bpy.data.objects
    }
    return {"actions": actions, "objects": objects}


def differences(before: dict, after: dict) -> list[str]:
    """What changed between two :func:`file_state` results, in words (for assert messages)."""
    out = []
    for kind in ("actions", "objects"):
        old, new = before[kind], after[kind]
        for name in sorted(set(old) | set(new)):
            if name not in new:
                out.append(f"{kind[:-1]} '{name}' is gone")
            elif name not in old:
                out.append(f"{kind[:-1]} '{name}' was left behind")
            elif old[name] != new[name]:
                out.append(f"{kind[:-1]} '{name}' changed")
    return out
