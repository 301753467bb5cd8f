"""The CC0 RobotExpressive ``Punch`` clip with a relaxed right arm, constrained so the fist
still hits where the original keys put it."""

from __future__ import annotations

from pathlib import Path

import bpy

from scripts.scenes import imported_clip

from .common import Shot, add_constraint, make_dynamic

DATA = Path(__file__).resolve().parents[2] / "tests" / "data"
CONTACT = 14
FIST = "Palm2.R"
RELAXED = ("UpperArm.R", "LowerArm.R")


def build(small: bool = False) -> Shot:
    obj, _punch = imported_clip(str(DATA / "RobotExpressive.glb"), "Punch")
    scene = bpy.context.scene
    if small:
        scene.frame_end = min(scene.frame_end, CONTACT + 6)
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
