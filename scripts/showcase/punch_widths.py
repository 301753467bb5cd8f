"""The relaxed punch at a wide and a narrow temporal width, side by side (the paper's first
example: the narrow bell gives more of an upper cut and follow-through)."""

from __future__ import annotations

import bpy
import numpy as np

from scripts.scenes import add_empty, punch_scene

from .common import Shot, add_constraint, add_sticks, tail_at

CONTACT = 12
TARGET_OFFSET = np.array([0.0, -0.02, -0.04])
WIDTHS = {"PunchWide": 12.0, "PunchNarrow": 5.0}
SPACING = 0.8  # metres between the two armatures


def build(small: bool = False) -> Shot:
    """Two copies of the relaxed 3-bone punch, each aiming its fist at its own target."""
    armatures = []
    for k, (name, width) in enumerate(WIDTHS.items()):
        obj = punch_scene(frequency=3.0, damping=0.4, window=10, reset=k == 0)
        obj.name = name
        obj.animation_data.action.name = f"{name}Action"
        obj.location.x = k * SPACING
        if small:
            bpy.context.scene.frame_end = 24
        target = add_empty(f"{name}Target", tail_at(obj, "Hand", CONTACT) + TARGET_OFFSET)
        target.empty_display_type, target.empty_display_size = "SPHERE", 0.03
        add_constraint(
            obj,
            f"Fist hits the target ({width:g} frames)",
            "Hand",
            "LOCATION",
            CONTACT,
            width,
            2,
            target,
        )
        add_sticks(obj, radius=0.02)
        armatures.append(obj)
    return Shot(
        "punch_widths",
        "Relaxed punch, wide (left) and narrow (right) bell",
        armatures,
        ("PunchNarrow", "Hand"),
        CONTACT,
        view=(1.0, -0.6, 0.4),
    )
