"""The CC0 RobotExpressive ``Punch`` clip with a relaxed right arm, constrained so the fist
still hits where the original keys put it."""

from __future__ import annotations

from pathlib import Path

import bpy

from scripts.scenes import assign_action

from .common import Shot, add_constraint, make_dynamic

DATA = Path(__file__).resolve().parents[2] / "tests" / "data"
CONTACT = 14
FIST = "Palm2.R"
RELAXED = ("UpperArm.R", "LowerArm.R")


def clip_action(obj: bpy.types.Object, clip: str) -> bpy.types.Action:
    """The glTF clip's action: one per clip (with slots, 4.4 on) or ``<clip>_<object>``."""
    action = bpy.data.actions.get(clip) or bpy.data.actions.get(f"{clip}_{obj.name}")
    if action is None:
        raise LookupError(f"no action for the clip {clip!r} on {obj.name}")
    return action


def build(small: bool = False) -> Shot:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=str(DATA / "RobotExpressive.glb"))
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    punch = clip_action(obj, "Punch")
    assign_action(obj, punch)
    scene = bpy.context.scene
    start, end = (int(f) for f in punch.frame_range)
    scene.frame_start, scene.frame_end = start, min(end, CONTACT + 6) if small else end
    make_dynamic(obj, RELAXED, frequency=2.0, damping=0.4)
    obj.ikd.auto_window = False
    obj.ikd.window = 14
    add_constraint(obj, "Fist hits the keyed contact", FIST, "LOCATION", CONTACT, 8.0, 3)
    bpy.context.view_layer.objects.active = obj
    return Shot(
        "robot_punch",
        "RobotExpressive Punch, relaxed right arm",
        [obj],
        (obj.name, FIST),
        CONTACT,
        view=(0.7, -1.0, 0.2),
    )
