"""``ikd.bake``: the KD motion written into a new action (the source left alone) or in place.

A re-bake replaces ``<action>.KD`` where it is: whatever played the old bake (the armature, an
NLA strip) plays the new one, and no old copies pile up.
"""

from __future__ import annotations

import bpy
import numpy as np

from ...ikd_addon.errors import IKDError
from ..checks.context import animated_action
from ..curves import channels
from ..curves.fcurve_io import write_samples
from ..layer import carriers
from ..reading.kd_pose import kd_frames
from .bake_targets import bake_in_place, baked_bones
from .layer_bake import bake_layer


def _copies_kept(action: bpy.types.Action) -> bool:
    """True for the copies IKD keeps of other actions (original keys, keys before a bake)."""
    return any(a.ikd.original == action or a.ikd.before_bake == action for a in bpy.data.actions)


def _replaceable(existing: bpy.types.Action | None, source: bpy.types.Action, name: str) -> None:
    """Refuse a bake name taken by something a re-bake must not replace."""
    if existing is None:
        return
    if existing is source:
        raise IKDError("The baked action cannot replace its own source")
    if existing.library is not None:
        raise IKDError(f"Action '{name}' is linked from a library: bake under another name")
    if existing.ikd.bake_source is not None and existing.ikd.bake_source != source:
        raise IKDError(
            f"Action '{name}' is the bake of '{existing.ikd.bake_source.name}':"
            " bake under another name"
        )
    if _copies_kept(existing):
        raise IKDError(f"Action '{name}' holds keys IKD keeps: bake under another name")


def bake_armature(
    obj: bpy.types.Object,
    scene: bpy.types.Scene,
    name: str = "",
    assign: bool = False,
    *,
    target: str = "NEW",
    bones: list[str] | None = None,
    frames: tuple[int, int] | None = None,
) -> bpy.types.Action:
    """Bake the dynamic bones (``bones``: only these) on every frame of ``frames`` (first and
    last; the scene range by default) into a copy of the action (``target`` 'NEW') or into the
    action itself ('IN_PLACE'). Returns the action written."""
    source = animated_action(obj)
    first, last = frames if frames is not None else (scene.frame_start, scene.frame_end)
    if last < first:
        raise IKDError(f"The bake range ends (frame {last}) before it starts (frame {first})")
    if source.ikd.bake_source is not None:
        raise IKDError(
            f"'{obj.name}' plays the bake '{source.name}': play its source"
            f" '{source.ikd.bake_source.name}' to bake again"
        )
    if target == "IN_PLACE":
        return bake_in_place(obj, first, last, bones)
    names = set(baked_bones(obj, bones))
    name = name or f"{source.name}.KD"
    existing = bpy.data.actions.get(name)
    _replaceable(existing, source, name)
    times = np.arange(first, last + 1, dtype=float)
    result = kd_frames(obj, times)
    baked = source.copy()
    try:
        for field in ("original", "before_bake"):
            setattr(baked.ikd, field, None)
        baked.ikd.written = "[]"
        baked.ikd.baked = ""
        baked.ikd.bake_source = source
        baked.use_fake_user = True  # kept when the file is saved, even while not assigned
        curves = channels.fcurve_collection(baked, obj, create=True)
        for bone, values in zip(result.bones, result.values, strict=True):
            if bone not in names:
                continue
            for ch in channels.rotation_channels(obj.pose.bones[bone]):
                fcurve = curves.find(ch.data_path, index=ch.index)
                if fcurve is None:
                    fcurve = channels.new_fcurve(curves, ch.data_path, ch.index, bone)
                write_samples(fcurve, times, values[:, ch.index])
    except Exception:
        bpy.data.actions.remove(baked)
        raise
    if existing is not None:
        existing.user_remap(baked)  # the armature, NLA strips... now play the new bake
        bpy.data.actions.remove(existing)
    baked.name = name
    bake_layer(obj, result, names, baked)
    if assign:
        channels.assign_action(obj, baked)
    carriers.sync_bakes()
    return baked
