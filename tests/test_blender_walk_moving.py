"""Tier 2, real data: a walking character (the CMU walk) whose armature object itself moves
and turns. The object's world motion drives the arm's dynamics, and the solve meets the hand
where Blender plays it, whatever the playhead."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np
import pytest

from scripts.scenes import imported_capture, world_tail

pytestmark = [pytest.mark.blender, pytest.mark.realdata]

DATA = Path(__file__).resolve().parent / "data"
HAND, FRAME = "rhand", 283
ARM = ["RightShoulder", "RightElbow", "RightWrist", "rhand"]


def walker(moving: bool) -> bpy.types.Object:
    obj = imported_capture(str(DATA / "cmu_131_01.bvh"))
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 200, 420
    if moving:  # carried along a turning path, as a character on a moving platform
        obj.rotation_mode = "XYZ"
        for frame, angle, x in (
            (200, 0.0, 0.0),
            (260, 0.3, 0.5),
            (320, 0.9, 0.9),
            (380, 0.6, 1.6),
            (420, 0.2, 2.0),
        ):
            obj.rotation_euler = (0.0, 0.0, angle)
            obj.location = (x, 0.2 * x * x, 0.0)
            obj.keyframe_insert("rotation_euler", frame=frame)
            obj.keyframe_insert("location", frame=frame)
    for name in ARM:
        ikd = obj.pose.bones[name].ikd
        ikd.dynamic, ikd.frequency, ikd.damping_ratio, ikd.gravity_factor = True, 2.0, 0.4, 0.0
    obj.ikd.auto_window = False
    obj.ikd.window = 72
    bpy.context.view_layer.objects.active = obj
    return obj


def shown_tail(obj, frame: int, preview: bool) -> np.ndarray:
    obj.ikd.live_preview = preview
    bpy.context.scene.frame_set(frame)
    tail = world_tail(obj, HAND)
    obj.ikd.live_preview = False
    return tail


def test_the_objects_motion_drives_the_dynamics(ikd):
    still = walker(moving=False)
    still_offset = shown_tail(still, FRAME, True) - shown_tail(still, FRAME, False)
    obj = walker(moving=True)
    moving_offset = shown_tail(obj, FRAME, True) - shown_tail(obj, FRAME, False)
    rotation = np.array(obj.matrix_world.to_3x3())
    # The same bone keys on a still object would lag the same way, turned with the object;
    # the platform's own acceleration makes a difference beyond that.
    assert np.linalg.norm(moving_offset - rotation @ still_offset) > 0.005


@pytest.mark.parametrize("playhead", [FRAME, 400])
def test_a_moving_walker_meets_the_hand_where_blender_plays_it(ikd, playhead):
    obj = walker(moving=True)
    keyed = shown_tail(obj, FRAME, False)
    assert np.linalg.norm(shown_tail(obj, FRAME, True) - keyed) > 0.05
    item = obj.ikd.constraints.add()
    item.bone, item.frame, item.width, item.chain_length = HAND, float(FRAME), 36.0, 3
    bpy.context.scene.frame_set(playhead)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert item.status == "CONVERGED", item.message
    shown = shown_tail(obj, FRAME, True)
    assert np.linalg.norm(shown - keyed) <= obj.ikd.tolerance
    # The preview reads Blender's float32 pose over the scene range, the solve over its span.
    assert abs(np.linalg.norm(shown - keyed) - item.error) < 1e-5
