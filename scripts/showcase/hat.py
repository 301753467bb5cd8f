"""A passive deformable hat: a chain of unkeyed dynamic bones on a nodding, turning head. The
hat's tip is held where a rigid hat would put it at one frame, through the head's keys."""

from __future__ import annotations

import bpy
import numpy as np

from scripts.scenes import add_armature, empty_scene

from .common import Shot, add_constraint, add_sticks, key_pose, make_dynamic

CONTACT = 20
HAT_BONES = ("Hat0", "Hat1", "Hat2", "Hat3")
# (frame, neck, head) Euler keys: a nod, a turn, a nod back.
KEYS = (
    (0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    (8, (0.15, 0.0, 0.2), (0.45, 0.0, 0.3)),
    (16, (0.05, 0.0, -0.35), (-0.25, 0.0, -0.5)),
    (26, (0.1, 0.0, 0.1), (0.35, 0.0, 0.2)),
    (36, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
)


def build(small: bool = False) -> Shot:
    scene = empty_scene()
    spec = [
        ("Neck", None, (0.0, 0.0, 1.45), (0.0, 0.0, 1.6)),
        ("Head", "Neck", (0.0, 0.0, 1.6), (0.0, 0.0, 1.8)),
    ]
    # A floppy cone that curls backwards, so its tip is well inside the chain's reach.
    head, parent = np.array([0.0, 0.0, 1.8]), "Head"
    for k, name in enumerate(HAT_BONES):
        length, tilt = 0.09 - 0.015 * k, 0.15 * (k + 1)
        tail = head + length * np.array([0.0, np.sin(tilt), np.cos(tilt)])
        spec.append((name, parent, tuple(head), tuple(tail)))
        head, parent = tail, name
    obj = add_armature("HatRig", spec)
    for frame, neck, head in KEYS:
        key_pose(obj, frame, {"Neck": neck, "Head": head})
    for name in HAT_BONES:
        obj.pose.bones[name].rotation_mode = "XYZ"
    make_dynamic(obj, HAT_BONES, frequency=3.5, damping=0.4)
    obj.ikd.auto_window = False
    obj.ikd.window = 16
    scene.frame_start, scene.frame_end = 0, 30 if small else 36
    # No target: the keyed (rigid hat) position of the tip at the frame.
    add_constraint(
        obj, "Hat tip where a rigid hat would be", HAT_BONES[-1], "LOCATION", CONTACT, 16.0, 2
    )
    add_sticks(obj, ["Neck", "Head"], radius=0.04)
    add_sticks(obj, HAT_BONES, radius=0.03)
    bpy.context.view_layer.objects.active = obj
    return Shot(
        "hat",
        "Passive hat on a nodding head",
        [obj],
        ("HatRig", HAT_BONES[-1]),
        CONTACT,
        view=(1.0, -0.4, 0.1),
    )
