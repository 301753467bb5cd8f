"""Tier 2, real data: relaxed arms (2 Hz, damping ratio 0.4, no gravity) on motion nobody on
the team keyed, where the dynamics miss the keyed hand by far more than 20 cm."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np
import pytest

from scripts.scenes import assign_action, imported_capture, imported_clip, world_tail

pytestmark = [pytest.mark.blender, pytest.mark.realdata]

DATA = Path(__file__).resolve().parent / "data"


def relaxed_solve(
    obj, hand: str, frame: int, dynamic: list[str], window: int, width: float
) -> None:
    """Loosen the arm, check the uncorrected miss through a bake, solve for the keyed hand
    position, and check the solved bake through Blender's own evaluation."""
    scene = bpy.context.scene
    scene.frame_set(frame)
    keyed = world_tail(obj, hand)
    for name in dynamic:
        ikd = obj.pose.bones[name].ikd
        ikd.dynamic, ikd.frequency, ikd.damping_ratio, ikd.gravity_factor = True, 2.0, 0.4, 0.0
    obj.ikd.auto_window = False
    obj.ikd.window = window
    bpy.context.view_layer.objects.active = obj
    source = obj.animation_data.action

    def baked_miss() -> float:
        assert bpy.ops.ikd.bake() == {"FINISHED"}
        assign_action(obj, bpy.data.actions[source.name + ".KD"])
        scene.frame_set(frame)
        miss = float(np.linalg.norm(world_tail(obj, hand) - keyed))
        assign_action(obj, source)
        return miss

    assert baked_miss() > 0.20
    item = obj.ikd.constraints.add()
    item.bone, item.frame, item.width, item.chain_length = hand, float(frame), width, 3
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert item.status == "CONVERGED", item.message
    assert item.iterations <= 10
    assert item.error <= obj.ikd.tolerance
    assert baked_miss() <= obj.ikd.tolerance * 1.01


def test_robot_punch_relaxed_arm(ikd):
    obj, _punch = imported_clip(str(DATA / "RobotExpressive.glb"), "Punch")
    relaxed_solve(obj, "Palm2.R", 14, ["UpperArm.R", "LowerArm.R"], window=14, width=8.0)


def test_cmu_walk_relaxed_arm(ikd):
    obj = imported_capture(str(DATA / "cmu_131_01.bvh"))
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 200, 420
    relaxed_solve(
        obj,
        "rhand",
        283,
        ["RightShoulder", "RightElbow", "RightWrist", "rhand"],
        window=72,
        width=36.0,
    )
