"""A tail held up by its static pose, swung by a keyed root and folded by gravity: unkeyed
bones in an Euler mode move more than half a turn from their static pose, so a rotation read
nearest the static pose jumps a branch between frames."""

from __future__ import annotations

import bpy
import numpy as np

from scripts.scenes import add_armature, empty_scene

TAIL = ("Whip.0", "Whip.1", "Whip.2", "Whip.3")
FRAMES = (1, 60)


def whip_scene(
    mode: str = "XYZ", frequency: float = 2.0, damping: float = 0.5, name: str = "Whip"
) -> bpy.types.Object:
    scene = empty_scene()
    spec = [("Root", None, (0.0, 0.0, 1.0), (0.0, 0.2, 1.0))]
    parent, y = "Root", 0.2
    for bone in TAIL:
        spec.append((bone, parent, (0.0, y, 1.0), (0.0, y + 0.15, 1.0)))
        parent, y = bone, y + 0.15
    obj = add_armature(name, spec)
    root = obj.pose.bones["Root"]
    root.rotation_mode = "XYZ"
    for frame, angle in ((1, 0.0), (24, 1.0), (60, 1.0)):
        root.rotation_euler = (0.0, 0.0, angle)
        root.keyframe_insert("rotation_euler", frame=frame, group="Root")
    for k, bone in enumerate(TAIL):
        pb = obj.pose.bones[bone]
        pb.rotation_mode = mode
        pb.rotation_euler = (1.2 if k == 0 else 0.1, 0.0, 0.1)  # held up: gravity folds it
        settings = pb.ikd
        settings.dynamic, settings.frequency, settings.damping_ratio = True, frequency, damping
        settings.gravity_factor = 0.0
    obj.ikd.auto_window = True
    scene.frame_start, scene.frame_end = FRAMES
    scene.frame_set(FRAMES[0])
    bpy.context.view_layer.objects.active = obj
    return obj


def tips(obj: bpy.types.Object, frames) -> np.ndarray:
    """World position of each tail bone's tip at ``frames`` (subframes too) as Blender plays."""
    scene = bpy.context.scene
    out = []
    for frame in frames:
        scene.frame_set(int(np.floor(frame)), subframe=float(frame - np.floor(frame)))
        out.append([np.array(obj.matrix_world @ obj.pose.bones[b].tail) for b in TAIL])
    return np.array(out)
