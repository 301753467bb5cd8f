"""Tier 2: game cycles. In a loop (the action's Cyclic Animation range, or Cycles modifiers)
the window before the first frame reaches into the end of the cycle, so the first frame and
the frame after the last give the same KD pose; a solve inside the cycle writes keys that
loop, and a bell crossing the loop point is refused."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from file_state import file_state

from scripts import rig_cases
from scripts.scenes import add_empty, world_tail

pytestmark = pytest.mark.blender

LOOPS = ("range", "cycles")


def kd_at(obj, frames) -> np.ndarray:
    from ikd.operators.reading.kd_pose import kd_frames

    result = kd_frames(obj, np.array(frames, float))
    return np.stack(result.values, axis=1)  # [frames, bones, channels]


@pytest.mark.parametrize("loop", LOOPS)
def test_a_loop_is_seamless(ikd, loop):
    obj = rig_cases.loop_scene(loop)
    pose = kd_at(obj, [0, rig_cases.LOOP_FRAMES])
    assert np.max(np.abs(pose[0] - pose[1])) < 1e-9


def test_without_a_loop_the_first_frame_jumps(ikd):
    obj = rig_cases.loop_scene("none")
    pose = kd_at(obj, [0, rig_cases.LOOP_FRAMES])
    assert np.max(np.abs(pose[0] - pose[1])) > 1e-3


def constrain(obj, frame: float, width: float):
    scene = bpy.context.scene
    scene.frame_set(int(frame))
    target = add_empty("Target", world_tail(obj, "Hand") + np.array([0.0, -0.02, 0.01]))
    item = obj.ikd.constraints.add()
    item.name, item.bone, item.kind, item.frame = "Hand", "Hand", "LOCATION", frame
    item.width, item.chain_length, item.target = width, 2, target
    bpy.context.view_layer.objects.active = obj
    return item, target


@pytest.mark.parametrize("loop", LOOPS)
def test_a_solve_inside_the_cycle_meets_its_target_and_stays_seamless(ikd, loop):
    obj = rig_cases.loop_scene(loop)
    item, target = constrain(obj, 12.0, 6.0)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert item.status == "CONVERGED", item.message
    assert rig_cases.viewport_miss(obj, target) <= 1e-4
    pose = kd_at(obj, [0, rig_cases.LOOP_FRAMES])
    assert np.max(np.abs(pose[0] - pose[1])) < 1e-9


@pytest.mark.parametrize("loop", LOOPS)
def test_a_bell_across_the_loop_point_is_refused(ikd, loop):
    obj = rig_cases.loop_scene(loop)
    constrain(obj, 3.0, 6.0)
    before = file_state()
    with pytest.raises(RuntimeError, match="crosses the loop point"):
        bpy.ops.ikd.solve()
    assert file_state() == before
