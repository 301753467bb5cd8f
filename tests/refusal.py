"""Helpers for tests of refused operators: the state of the whole file, and a refusal check
that the message says what it must and nothing changed."""

from __future__ import annotations

import bpy
import numpy as np


def curve_state(fcurve) -> tuple:
    """Every key of a curve as exact bytes, and its extrapolation."""
    points = fcurve.keyframe_points
    n = len(points)
    data = []
    for attr in ("co", "handle_left", "handle_right"):
        buf = np.empty(2 * n, np.float32)
        points.foreach_get(attr, buf)
        data.append(buf.tobytes())
    for attr in ("interpolation", "handle_left_type", "handle_right_type", "easing"):
        buf = np.empty(n, np.int32)
        points.foreach_get(attr, buf)
        data.append(buf.tobytes())
    return tuple(data), fcurve.extrapolation


def action_curves(action: bpy.types.Action) -> dict:
    """Every F-curve of every slot (or of the action, before slots)."""
    out = {}
    if not hasattr(action, "layers"):
        for fc in action.fcurves:
            out[("", fc.data_path, fc.array_index)] = curve_state(fc)
        return out
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                slot = bag.slot.identifier if bag.slot else ""
                for fc in bag.fcurves:
                    out[(slot, fc.data_path, fc.array_index)] = curve_state(fc)
    return out


def file_state() -> dict:
    """What a refused operator must not change: every action's keys and IKD bookkeeping, what
    each armature plays, its bones' dynamics settings and its constraints' results."""
    state: dict = {}
    for action in bpy.data.actions:
        ikd = action.ikd
        state[("action", action.name)] = (
            action_curves(action),
            action.use_fake_user,
            ikd.written,
            ikd.baked,
            *(getattr(p, "name", None) for p in (ikd.original, ikd.before_bake, ikd.bake_source)),
        )
    for obj in bpy.data.objects:
        if obj.type != "ARMATURE":
            continue
        anim = obj.animation_data
        state[("plays", obj.name)] = anim.action.name if anim and anim.action else None
        state[("bones", obj.name)] = [
            (pb.name, pb.ikd.dynamic, pb.ikd.frequency, pb.ikd.damping_ratio, pb.ikd.gravity_factor)
            for pb in obj.pose.bones
        ]
        state[("results", obj.name)] = [
            (c.status, c.error, c.iterations, c.message) for c in obj.ikd.constraints
        ]
    return state


def refused(match: str | tuple[str, ...], operator, **kwargs) -> str:
    """Run ``operator``, expect it cancelled with a message holding ``match`` (every part),
    and the file unchanged. Returns the message."""
    parts = (match,) if isinstance(match, str) else match
    before = file_state()
    try:
        result = operator(**kwargs)
        message = ""
    except RuntimeError as exc:  # an operator's ERROR report, in background mode
        result, message = {"CANCELLED"}, str(exc)
    assert result == {"CANCELLED"}, result
    for part in parts:
        assert part in message, (part, message)
    assert file_state() == before, "a refused operator must not change the file"
    return message
