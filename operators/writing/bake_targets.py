"""Where a bake goes and what it covers: a new action or the source action itself, all dynamic
bones or the selected ones, the scene range, the preview range or another range.

An in-place bake writes the KD motion over the source's rotation channels of the baked bones,
keeping the action as it was (``bake_record``); keys outside the baked range are never
touched.
"""

from __future__ import annotations

import bpy
import numpy as np
from bpy.props import EnumProperty, IntProperty

from ...ikd_addon.errors import IKDError
from ...ikd_addon.keys.bake_keys import spliced_keys
from ..checks.context import animated_action, require_editable
from ..curves import channels
from ..curves.fcurve_io import read_keys, write_keys
from ..reading.kd_pose import kd_frames
from .bake_record import BEFORE_BAKE_SUFFIX, baked_bone_names, keep_copy, put_back, record
from .layer_bake import bake_layer
from .transaction import atomic

TARGET_ITEMS = (
    (
        "NEW",
        "New Action",
        "Write the dynamic motion into a new action <action>.KD (a re-bake"
        " replaces it); the source action is not changed",
    ),
    (
        "IN_PLACE",
        "In Place",
        "Write the dynamic motion over the source action's channels of the"
        " baked bones, which stop being dynamic; Clear IKD gives the keys back",
    ),
)
BONE_ITEMS = (
    ("ALL", "All Dynamic Bones", "Bake every dynamic bone"),
    ("SELECTED", "Selected Bones", "Bake the selected dynamic bones only"),
)
RANGE_ITEMS = (
    ("SCENE", "Scene", "The scene's frame range"),
    ("PREVIEW", "Preview Range", "The timeline's preview range"),
    ("CUSTOM", "Custom", "The frames given below"),
)


class BakeOptions:
    """The bake operator's choices (a mixin: Blender collects the annotations)."""

    target: EnumProperty(
        name="Bake Into",
        description="Where the baked keys go: a new action or the source action's own channels",
        items=TARGET_ITEMS,
        default="NEW",
    )
    bones: EnumProperty(
        name="Bones",
        description="Which dynamic bones get baked",
        items=BONE_ITEMS,
        default="ALL",
    )
    frame_range: EnumProperty(
        name="Frames",
        description="Which frames get a key (one key a frame)",
        items=RANGE_ITEMS,
        default="SCENE",
    )
    frame_start: IntProperty(name="Start", description="First baked frame (Custom range)")
    frame_end: IntProperty(name="End", description="Last baked frame (Custom range)", default=250)

    def bake_settings(self, obj: bpy.types.Object, scene: bpy.types.Scene) -> dict:
        """Keyword arguments of ``bake_armature`` for these choices."""
        return {
            "target": self.target,
            "bones": selected_bones(obj) if self.bones == "SELECTED" else None,
            "frames": bake_range(scene, self.frame_range, self.frame_start, self.frame_end),
        }


def bake_range(
    scene: bpy.types.Scene, mode: str = "SCENE", start: int = 0, end: int = 0
) -> tuple[int, int]:
    """First and last baked frame."""
    if mode == "PREVIEW":
        if not scene.use_preview_range:
            raise IKDError("The scene has no preview range (switch it on in the Timeline)")
        first, last = scene.frame_preview_start, scene.frame_preview_end
    elif mode == "CUSTOM":
        first, last = start, end
    else:
        first, last = scene.frame_start, scene.frame_end
    if last < first:
        raise IKDError(f"The bake range ends (frame {last}) before it starts (frame {first})")
    return first, last


def _is_selected(pb: bpy.types.PoseBone) -> bool:
    """Selection lives on the pose bone from Blender 5.0 on, on the bone before."""
    return bool(pb.select if hasattr(pb, "select") else pb.bone.select)


def selected_bones(obj: bpy.types.Object) -> list[str]:
    return [pb.name for pb in obj.pose.bones if _is_selected(pb)]


def baked_bones(
    obj: bpy.types.Object, bones: list[str] | None, also_dynamic: list[str] = ()
) -> list[str]:
    """The dynamic bones a bake writes: ``bones`` (checked) or every dynamic bone
    (``also_dynamic``: bones a previous in-place bake made static, dynamic again first)."""
    dynamic = [pb.name for pb in obj.pose.bones if pb.ikd.dynamic or pb.name in also_dynamic]
    if not dynamic:
        raise IKDError(f"'{obj.name}' has no dynamic bone to bake")
    if bones is None:
        return dynamic
    if not bones:
        raise IKDError("No bone is selected: select the dynamic bones to bake")
    missing = [b for b in bones if b not in dynamic]
    if missing:
        raise IKDError(
            f"Bone(s) {', '.join(repr(b) for b in missing)} of '{obj.name}' are not"
            " dynamic: only dynamic bones can be baked"
        )
    return list(bones)


def bake_in_place(
    obj: bpy.types.Object, first: int, last: int, bones: list[str] | None
) -> bpy.types.Action:
    """The KD motion of ``bones`` over frames ``first..last`` written into the source action.

    A previous in-place bake is put back first (its bones are dynamic again); if anything
    stops it, the action, the bookkeeping, the bones' settings and poses are as they were.
    """
    action = require_editable(animated_action(obj))
    names = baked_bones(obj, bones, baked_bone_names(obj, action))  # refused before writing
    previous = action.ikd.before_bake
    with atomic() as txn:
        txn.keep_action(action)
        txn.keep_curves(action, obj)
        txn.keep_pose(obj)
        put_back(obj, action, txn)
        frames = np.arange(first, last + 1, dtype=float)
        result = kd_frames(obj, frames)
        kept = keep_copy(action)
        curves = channels.fcurve_collection(action, obj, create=True)
        written = []
        static = []
        for bone, values in zip(result.bones, result.values, strict=True):
            if bone not in names:
                continue
            pb = obj.pose.bones[bone]
            for ch in channels.rotation_channels(pb):
                fcurve = curves.find(ch.data_path, index=ch.index)
                created = fcurve is None
                if created:
                    static.append((ch.data_path, ch.index, channels.current_value(pb, ch)))
                    fcurve = channels.new_fcurve(curves, ch.data_path, ch.index, bone)
                old = None if created else read_keys(fcurve)
                write_keys(fcurve, spliced_keys(old, frames, values[:, ch.index]))
                written.append((ch.data_path, ch.index, created))
        record(obj, action, names, written, (first, last), static)
        bake_layer(obj, result, set(names), action, spliced=True)
        action.ikd.before_bake = kept
        if previous is not None:
            txn.discard(previous)
            txn.rename_on_release(kept, action.name + BEFORE_BAKE_SUFFIX)
        for name in names:
            obj.pose.bones[name].ikd.dynamic = False
    return action
