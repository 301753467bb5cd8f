"""``ikd.bake``: the KD motion written into a new action, the source left alone."""

from __future__ import annotations

import bpy
import numpy as np

from ..ikd_addon import rotation_modes
from ..ikd_addon.errors import IKDError
from . import channels
from .checks import animated_action
from .fcurve_io import write_samples
from .kd_pose import kd_frames


def bake_armature(obj: bpy.types.Object, scene: bpy.types.Scene, name: str = "",
                  assign: bool = False) -> bpy.types.Action:
    """A copy of the action with the dynamic bones keyed on every frame of the scene range."""
    source = animated_action(obj)
    if not any(pb.ikd.dynamic for pb in obj.pose.bones):
        raise IKDError(f"'{obj.name}' has no dynamic bone to bake")
    frames = np.arange(scene.frame_start, scene.frame_end + 1, dtype=float)
    result = kd_frames(obj, frames)
    name = name or f"{source.name}.KD"
    existing = bpy.data.actions.get(name)
    if existing is source:
        raise IKDError("The baked action cannot replace its own source")
    baked = source.copy()
    baked.ikd.original = None
    baked.ikd.written = "[]"
    if existing is not None:
        existing.name = name + ".old"
        if existing.users == 0:
            bpy.data.actions.remove(existing)
    baked.name = name
    baked.use_fake_user = True  # kept when the file is saved, even while not assigned
    curves = channels.fcurve_collection(baked, obj, create=True)
    for bone, mode, values in zip(result.bones, result.modes, result.values, strict=True):
        pb = obj.pose.bones[bone]
        for ch in channels.rotation_channels(pb):
            fcurve = curves.find(ch.data_path, index=ch.index)
            if fcurve is None:
                fcurve = channels.new_fcurve(curves, ch.data_path, ch.index, bone)
            write_samples(fcurve, frames, values[:, ch.index])
        assert rotation_modes.channel_count(mode) == values.shape[1]
    if assign:
        obj.animation_data.action = baked
    return baked
