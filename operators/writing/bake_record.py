"""The bookkeeping of an in-place bake: which channels and bones it baked, and the action as it
was before (``<action>.IKD_before_bake``, fake user, ``Action.ikd.before_bake``).

The baked bones stop being dynamic, so the preview, a render or another bake do not add the
dynamics a second time. Clear, or the next in-place bake, puts the channels back from the kept
copy and makes the bones dynamic again.
"""

from __future__ import annotations

import json

import bpy

from ..curves import channels
from ..curves.fcurve_io import read_keys, write_keys

BEFORE_BAKE_SUFFIX = ".IKD_before_bake"


def _record(action: bpy.types.Action) -> dict:
    return json.loads(action.ikd.baked or "{}")


def has_bake(action: bpy.types.Action) -> bool:
    """True while ``action`` holds an in-place bake."""
    return bool(_record(action))


def unbake(obj: bpy.types.Object, action: bpy.types.Action, drop_copy: bool = True) -> int:
    """Put back the channels of an in-place bake and make its bones dynamic again. Returns the
    channels restored."""
    record = _record(action)
    if not record:
        return 0
    kept = action.ikd.before_bake
    curves = channels.fcurve_collection(action, obj, create=True)
    for path, index, created in record["channels"]:
        fcurve = curves.find(path, index=index)
        source = channels.find_fcurve(kept, obj, path, index) if kept is not None else None
        if created:
            if fcurve is not None:
                curves.remove(fcurve)
        elif source is not None:
            fcurve = fcurve or channels.new_fcurve(curves, path, index, path.split('"')[1])
            write_keys(fcurve, read_keys(source))
    for name in record["bones"]:
        if name in obj.pose.bones:
            obj.pose.bones[name].ikd.dynamic = True
    action.ikd.baked = ""
    if drop_copy:
        action.ikd.before_bake = None
        if kept is not None:
            bpy.data.actions.remove(kept)
    return len(record["channels"])


def keep_copy(action: bpy.types.Action) -> bpy.types.Action:
    kept = action.copy()
    kept.name = action.name + BEFORE_BAKE_SUFFIX
    kept.use_fake_user = True
    for name, value in (("original", None), ("before_bake", None), ("bake_source", None)):
        setattr(kept.ikd, name, value)
    kept.ikd.written = "[]"
    kept.ikd.baked = ""
    return kept
