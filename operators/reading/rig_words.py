"""The rig's own words for refusals and hints: the bone settings an animator ticks, and on a
Rigify rig the controls to use instead of its deform, original and mechanism bones.

Rigify names its layers by prefix (``DEF-`` the bones the mesh follows, ``ORG-`` the original
metarig bones, ``MCH-`` the mechanism between them) and leaves the controls unprefixed; the
generated armature carries a ``rig_id`` property. A control is found by following what moves
a bone (its constraints' targets, then its parent) until a bone without a prefix that is not a
tweak (a tweak only bends what the main controls pose).
"""

from __future__ import annotations

import bpy

RIGIFY_LAYERS = {"DEF-": "deform bone", "ORG-": "original bone", "MCH-": "mechanism bone"}
INHERIT_ROTATION_OFF = "Inherit Rotation being off (Bone Properties > Relations)"
LOCAL_LOCATION_OFF = "Local Location being off (Bone Properties > Relations)"
_CONTROL_SEARCH = 24  # bones looked at before giving up on finding a control
_ROOTS = {"root", "torso"}  # controls that move everything: never "the" control of a bone


def is_rigify(obj: bpy.types.Object) -> bool:
    return obj.type == "ARMATURE" and "rig_id" in obj.data


def layer_of(name: str) -> str:
    """ "deform bone", "original bone", "mechanism bone", or "" for a control."""
    return next((what for prefix, what in RIGIFY_LAYERS.items() if name.startswith(prefix)), "")


def control_of(obj: bpy.types.Object, name: str) -> str | None:
    """The Rigify control that moves bone ``name`` (itself if it is one; None if not found):
    the bone of the same name without its prefix, else the first control reached through
    constraint targets and parents."""
    pose = obj.pose.bones
    if not layer_of(name):
        return name if name in pose else None
    stripped = name.split("-", 1)[1]
    if stripped in pose:
        return stripped
    queue, seen = [name], {name}
    while queue and len(seen) < _CONTROL_SEARCH:
        pb = pose.get(queue.pop(0))
        if pb is None:
            continue
        nexts = [
            c.subtarget
            for c in pb.constraints
            if getattr(c, "target", None) == obj and getattr(c, "subtarget", "")
        ]
        if pb.parent is not None:
            nexts.append(pb.parent.name)
        for other in nexts:
            if other in seen:
                continue
            if not layer_of(other) and other not in _ROOTS and "tweak" not in other:
                return other
            seen.add(other)
            queue.append(other)
    return None


def rigify_hint(obj: bpy.types.Object, name: str, use: str) -> str:
    """On a Rigify rig, a sentence pointing from a DEF/ORG/MCH bone to its control (``use``:
    what to do with the control, e.g. "make it dynamic"); "" elsewhere or for a control."""
    if not is_rigify(obj):
        return ""
    what = layer_of(name)
    if not what:
        return ""
    control = control_of(obj, name)
    if control is None:
        return f" ('{name}' is a Rigify {what}: animators work on the controls)"
    return f" ('{name}' is a Rigify {what}; its control is '{control}': {use})"


def chain_controls(obj: bpy.types.Object, name: str) -> list[str]:
    """The control ``name`` and the controls below it that copy their rotation from it, one
    after the other (a Rigify tentacle's or tail's FK chain)."""
    pose = obj.pose.bones
    out = [name]
    while True:
        followers = [
            child.name
            for child in pose[out[-1]].children
            if any(c.type == "COPY_ROTATION" and c.subtarget == out[-1] for c in child.constraints)
        ]
        if len(followers) != 1 or followers[0] in out:
            return out
        out.append(followers[0])
