"""What a refused operator must leave exactly as it was: every key of every action (all slots),
IKD's bookkeeping on the actions, and every pose value of every armature."""

from __future__ import annotations

import bpy
import numpy as np


def _curves(action: bpy.types.Action):
    if not hasattr(action, "layers"):
        yield from action.fcurves
        return
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                yield from bag.fcurves


def _keys(fc) -> tuple:
    n = len(fc.keyframe_points)
    parts = [fc.extrapolation]
    for attr, width in (("co", 2), ("handle_left", 2), ("handle_right", 2)):
        buf = np.empty(n * width, np.float32)
        fc.keyframe_points.foreach_get(attr, buf)
        parts.append(buf.tobytes())
    for attr in ("interpolation", "handle_left_type", "handle_right_type", "easing"):
        buf = np.empty(n, np.int32)
        fc.keyframe_points.foreach_get(attr, buf)
        parts.append(buf.tobytes())
    return tuple(parts)


def slot_keys(action: bpy.types.Action, owner: bpy.types.ID) -> dict:
    """Every key of the curves of ``owner``'s slot in ``action``, by channel, exactly."""
    from ikd.operators.curves import channels

    return {
        (fc.data_path, fc.array_index): _keys(fc)
        for fc in channels.fcurve_collection(action, owner) or []
    }


def action_keys(action: bpy.types.Action) -> dict:
    return {(fc.data_path, fc.array_index, k): _keys(fc) for k, fc in enumerate(_curves(action))}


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


def file_state() -> dict:
    actions = {
        a.name: (
            action_keys(a),
            a.ikd.written,
            a.ikd.original.name if a.ikd.original else None,
            a.use_fake_user,
        )
        for a in bpy.data.actions
    }
    poses = {o.name: pose_values(o) for o in bpy.data.objects if o.type == "ARMATURE"}
    return {"actions": actions, "poses": poses}
