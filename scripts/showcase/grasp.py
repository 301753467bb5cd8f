"""A hand reaches a cup and arrives at rest: a LOCATION and a zero VELOCITY constraint at the
grasp frame."""

from __future__ import annotations

import bpy
import numpy as np

from scripts.scenes import add_empty, empty_scene

from .common import Shot, add_box, add_constraint, add_sticks, keyed_arm, make_dynamic, tail_at

GRASP = 16
ARM = (("UpperArm", 0.30), ("Forearm", 0.27), ("Hand", 0.09))
KEYS = (
    (0, {"UpperArm": (-1.2, 0.0, 0.3), "Forearm": (-1.4, 0.0, 0.0), "Hand": (0.4, 0.0, 0.0)}),
    (
        GRASP,
        {"UpperArm": (-0.55, 0.0, -0.1), "Forearm": (-0.5, 0.0, 0.0), "Hand": (-0.45, 0.0, 0.0)},
    ),
    (30, {"UpperArm": (-0.55, 0.0, -0.1), "Forearm": (-0.5, 0.0, 0.0), "Hand": (-0.45, 0.0, 0.0)}),
)


def build(small: bool = False) -> Shot:
    scene = empty_scene()
    obj = keyed_arm("GraspArm", ARM, KEYS)
    make_dynamic(obj, [name for name, _ in ARM], frequency=3.0, damping=0.35)
    obj.ikd.auto_window = False
    obj.ikd.window = 12
    scene.frame_start, scene.frame_end = 0, 24 if small else 30
    grip = tail_at(obj, "Hand", GRASP)
    target = add_empty("CupHandle", grip)
    target.empty_display_type, target.empty_display_size = "SPHERE", 0.02
    cup = add_box("Cup", grip + np.array([0.0, 0.05, -0.02]), (0.04, 0.04, 0.055))
    add_box("Table", grip + np.array([0.0, 0.05, -0.085]), (0.3, 0.3, 0.01))
    add_constraint(obj, "Hand at the cup", "Hand", "LOCATION", GRASP, 10.0, 2, target)
    add_constraint(obj, "Hand at rest", "Hand", "VELOCITY", GRASP, 10.0, 2)
    add_sticks(obj, radius=0.02)
    bpy.context.view_layer.objects.active = obj
    return Shot(
        "grasp",
        "A hand reaches a cup and arrives at rest",
        [obj],
        ("GraspArm", "Hand"),
        GRASP,
        view=(1.0, 0.0, 0.2),
        props=[cup],
    )
