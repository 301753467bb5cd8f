"""One finger presses three buttons a few frames apart: three LOCATION constraints whose bells
overlap, solved jointly."""

from __future__ import annotations

import bpy
import numpy as np

from scripts.scenes import add_empty, empty_scene

from .common import Shot, add_box, add_constraint, add_sticks, keyed_arm, make_dynamic, tail_at

PRESSES = (12, 18, 24)
ARM = (("UpperArm", 0.30), ("Forearm", 0.27), ("Hand", 0.08), ("Finger", 0.06))
# (frame, {bone: Euler}): reach to each button and back off a little between presses.
KEYS = (
    (
        0,
        {
            "UpperArm": (-0.9, 0.0, 0.5),
            "Forearm": (-1.6, 0.0, 0.0),
            "Hand": (0.3, 0.0, 0.0),
            "Finger": (0.0, 0.0, 0.0),
        },
    ),
    (
        12,
        {
            "UpperArm": (0.0, 0.0, 0.35),
            "Forearm": (-0.7, 0.0, 0.0),
            "Hand": (-0.1, 0.0, 0.0),
            "Finger": (0.0, 0.0, 0.0),
        },
    ),
    (15, {"UpperArm": (-0.1, 0.0, 0.1), "Forearm": (-0.7, 0.0, 0.0)}),
    (18, {"UpperArm": (0.0, 0.0, 0.0), "Forearm": (-0.7, 0.0, 0.0)}),
    (21, {"UpperArm": (-0.2, 0.0, -0.15), "Forearm": (-0.8, 0.0, 0.0)}),
    (24, {"UpperArm": (-0.15, 0.0, -0.35), "Forearm": (-0.7, 0.0, 0.0), "Hand": (-0.1, 0.0, 0.0)}),
    (
        36,
        {
            "UpperArm": (-0.9, 0.0, 0.2),
            "Forearm": (-1.6, 0.0, 0.0),
            "Hand": (0.3, 0.0, 0.0),
            "Finger": (0.0, 0.0, 0.0),
        },
    ),
)
PRESS_DEPTH = np.array([0.0, 0.015, 0.0])  # the target sits just inside each button


def build(small: bool = False) -> Shot:
    scene = empty_scene()
    obj = keyed_arm("PanelArm", ARM, KEYS)
    make_dynamic(obj, [name for name, _ in ARM], frequency=3.0, damping=0.45)
    obj.ikd.auto_window = False
    obj.ikd.window = 10
    scene.frame_start, scene.frame_end = 0, 30 if small else 36
    props = []
    buttons = [tail_at(obj, "Finger", frame) for frame in PRESSES]
    for k, (frame, where) in enumerate(zip(PRESSES, buttons, strict=True)):
        target = add_empty(f"Button{k + 1}Target", where + PRESS_DEPTH)
        target.empty_display_type, target.empty_display_size = "SPHERE", 0.015
        props.append(
            add_box(f"Button{k + 1}", where + np.array([0.0, 0.035, 0.0]), (0.025, 0.02, 0.025))
        )
        add_constraint(obj, f"Press button {k + 1}", "Finger", "LOCATION", frame, 6.0, 3, target)
    centre = np.mean(buttons, axis=0)
    props.append(add_box("Panel", centre + np.array([0.0, 0.065, 0.0]), (0.2, 0.01, 0.14)))
    add_sticks(obj, radius=0.02)
    bpy.context.view_layer.objects.active = obj
    return Shot(
        "control_panel",
        "One finger, three buttons, six frames apart",
        [obj],
        ("PanelArm", "Finger"),
        PRESSES[1],
        view=(1.0, -0.35, 0.3),
        props=props,
    )
