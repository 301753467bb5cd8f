"""``ikd.bake``: the KD motion written into a new action (the source left alone) or in place.

A re-bake replaces ``<action>.KD`` where it is: whatever played the old bake (the armature, an
NLA strip) plays the new one, and no old copies pile up. A bake never replaces another
object's: where another object plays the same action (or baked ``<action>.KD`` already), the
bake is named per object, ``<action>.<object>.KD``. Each bake names the object it was baked
from (the custom property ``ikd_baked_from``).
"""

from __future__ import annotations

import bpy
import numpy as np

from ...ikd_addon.errors import IKDError
from ..checks.context import animated_action
from ..curves import channels
from ..curves.fcurve_io import write_samples
from ..layer import carriers
from ..reading.kd_pose import KDFrames, kd_frames
from .bake_targets import bake_in_place, baked_bones
from .layer_bake import bake_layer
from .transaction import atomic


def _copies_kept(action: bpy.types.Action) -> bool:
    """True for the copies IKD keeps of other actions (original keys, keys before a bake)."""
    return any(a.ikd.original == action or a.ikd.before_bake == action for a in bpy.data.actions)


BAKED_FROM = "ikd_baked_from"


def _baked_from_another(existing: bpy.types.Action | None, obj: bpy.types.Object) -> str:
    """The other object whose bake ``existing`` is ("" if none)."""
    if existing is None:
        return ""
    owner = existing.get(BAKED_FROM)
    return owner if isinstance(owner, str) and owner != obj.name else ""


def _plays_source(other: bpy.types.Object, source: bpy.types.Action, obj: bpy.types.Object) -> bool:
    """``other`` plays ``source``, or a bake of it that is not ``obj``'s."""
    anim = other.animation_data
    playing = anim.action if anim is not None else None
    if playing is None:
        return False
    return playing == source or (
        playing.ikd.bake_source == source and bool(_baked_from_another(playing, obj))
    )


def bake_name(obj: bpy.types.Object, source: bpy.types.Action) -> str:
    """``<action>.KD``, or ``<action>.<object>.KD`` where another object shares the action
    (plays it, or its own bake of it) or ``<action>.KD`` is another object's bake."""
    shared = any(
        other is not obj and _plays_source(other, source, obj) for other in bpy.data.objects
    )
    common = f"{source.name}.KD"
    if shared or _baked_from_another(bpy.data.actions.get(common), obj):
        return f"{source.name}.{obj.name}.KD"
    return common


def _replaceable(
    existing: bpy.types.Action | None,
    source: bpy.types.Action,
    name: str,
    obj: bpy.types.Object,
) -> None:
    """Refuse a bake name taken by something a re-bake must not replace."""
    if existing is None:
        return
    other = _baked_from_another(existing, obj)
    if other:
        raise IKDError(f"Action '{name}' is the bake of '{other}': bake under another name")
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
    name = name or bake_name(obj, source)
    existing = bpy.data.actions.get(name)
    _replaceable(existing, source, name, obj)
    times = np.arange(first, last + 1, dtype=float)
    with atomic() as txn:  # reading the KD pose keeps the static pose: undone on failure too
        txn.keep_pose(obj)
        result = kd_frames(obj, times)
        baked = _bake_copy(obj, source, result, names, times)
    if existing is not None:
        existing.user_remap(baked)  # the armature, NLA strips... now play the new bake
        bpy.data.actions.remove(existing)
    baked.name = name
    bake_layer(obj, result, names, baked)
    if assign:
        channels.assign_action(obj, baked)
    carriers.sync_bakes()
    return baked


def _bake_copy(
    obj: bpy.types.Object,
    source: bpy.types.Action,
    result: KDFrames,
    names: set[str],
    times: np.ndarray,
) -> bpy.types.Action:
    """A copy of ``source`` with the baked channels written (removed again if anything stops
    the writes, an interrupt too)."""
    baked = source.copy()
    try:
        for field in ("original", "before_bake"):
            setattr(baked.ikd, field, None)
        baked.ikd.written = "[]"
        baked.ikd.baked = ""
        baked.ikd.bake_source = source
        baked[BAKED_FROM] = obj.name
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
    except BaseException:  # an interrupt too: no half-made copy is left behind
        bpy.data.actions.remove(baked)
        raise
    return baked
