"""Tier 2 on motion nobody on the team keyed: the CC0 glTF robot's Punch and a CMU walk."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np
import pytest

from scripts.scenes import assign_action, imported_capture, imported_clip, world_tail

pytestmark = [pytest.mark.blender, pytest.mark.realdata]

DATA = Path(__file__).resolve().parent / "data"


def solve_and_check(
    obj, bone: str, frame: int, chain: list[str], frequency: float, window: int, width: float
) -> None:
    """Mark the arm ``chain`` dynamic (the hand ``bone`` follows its keys on it), constrain the
    hand's tail to its keyed position, solve, bake, and check the baked motion through
    Blender's own evaluation."""
    scene = bpy.context.scene
    scene.frame_set(frame)
    keyed = world_tail(obj, bone)
    for name in chain:
        pb = obj.pose.bones[name]
        pb.ikd.dynamic = True
        pb.ikd.frequency = frequency
        pb.ikd.damping_ratio = 0.5
        pb.ikd.gravity_factor = 0.0
    obj.ikd.auto_window = False
    obj.ikd.window = window
    obj.ikd.tolerance = 1e-5
    bpy.context.view_layer.objects.active = obj
    source = obj.animation_data.action
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    assign_action(obj, bpy.data.actions[source.name + ".KD"])
    scene.frame_set(frame)
    miss = np.linalg.norm(world_tail(obj, bone) - keyed)
    assign_action(obj, source)
    scale = obj.matrix_world.to_scale()[0]
    assert miss > 1e-3 * scale, "the dynamics must move the hand visibly"
    item = obj.ikd.constraints.add()
    item.bone, item.frame, item.width, item.chain_length = bone, float(frame), width, 3
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert item.status == "CONVERGED"
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    assign_action(obj, bpy.data.actions[source.name + ".KD"])
    scene.frame_set(frame)
    assert np.linalg.norm(world_tail(obj, bone) - keyed) < 1e-4


def test_gltf_robot_punch(ikd):
    obj, _punch = imported_clip(str(DATA / "RobotExpressive.glb"), "Punch")
    solve_and_check(
        obj, "Palm2.R", 10, ["UpperArm.R", "LowerArm.R"], frequency=4.0, window=5, width=6.0
    )


def test_cmu_walk(ikd):
    obj = imported_capture(str(DATA / "cmu_131_01.bvh"))
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 200, 420
    solve_and_check(
        obj, "rhand", 320, ["RightShoulder", "RightElbow"], frequency=3.0, window=40, width=24.0
    )
