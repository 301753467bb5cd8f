"""Tier 2: limits every operator checks before it changes anything: a deleted target is named,
absurd or non-finite keys are refused, window settings beyond the memory and time budget are
refused with the figures, and long bakes run in batches that fit the memory budget."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from refusal import file_state, refused

from scripts.scenes import aim_hand, punch_scene

pytestmark = pytest.mark.blender

CONTACT = 12


@pytest.fixture
def punch(ikd):
    obj = punch_scene()
    item, target = aim_hand(obj, [0.02, 0.0, -0.02], CONTACT, name="contact")
    return obj, item, target


def test_a_deleted_target_is_an_error_that_names_it(punch):
    obj, item, target = punch
    bpy.data.objects.remove(target)
    assert item.target is None  # Blender clears the pointer: it reads like "no target"
    refused(("contact", "'Target'", "deleted"), bpy.ops.ikd.solve)


def test_a_target_deleted_through_the_delete_operator_is_named_too(punch):
    obj, item, target = punch
    bpy.ops.object.select_all(action="DESELECT")
    target.select_set(True)
    bpy.context.view_layer.objects.active = target
    assert bpy.ops.object.delete() == {"FINISHED"}
    obj = bpy.data.objects["PunchRig"]
    bpy.context.view_layer.objects.active = obj
    refused("'Target' was deleted", bpy.ops.ikd.solve)


def test_a_target_cleared_on_purpose_means_the_keyed_tip(punch):
    obj, item, target = punch
    item.target = None
    assert item.target_name == ""
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert item.status == "CONVERGED"
    # A new target is named again.
    item.target = target
    assert item.target_name == "Target"


@pytest.mark.parametrize(
    ("channel", "value"),
    [
        ('pose.bones["Forearm"].rotation_quaternion', 3.4e38),
        ('pose.bones["UpperArm"].rotation_quaternion', -2.0e6),
    ],
)
@pytest.mark.parametrize("operator", ["solve", "bake"])
def test_absurd_keys_are_refused(punch, channel, value, operator):
    obj, _, _ = punch
    from ikd.operators.curves import channels

    fcurve = channels.find_fcurve(obj.animation_data.action, obj, channel, 1)
    key = fcurve.keyframe_points[2]
    key.co[1] = value
    key.handle_left[1] = key.handle_right[1] = value
    bone = channel.split('"')[1]
    refused((f"'{bone}'", "frame 12", "beyond +-1e+06"), getattr(bpy.ops.ikd, operator))


def test_absurd_location_keys_are_refused(punch):
    obj, _, _ = punch
    pb = obj.pose.bones["UpperArm"]
    pb.location = (0.0, 0.0, 0.0)
    pb.keyframe_insert("location", frame=0)
    pb.location = (5.0e6, 0.0, 0.0)
    pb.keyframe_insert("location", frame=30)
    refused(("'UpperArm' location[0]", "frame 30"), bpy.ops.ikd.bake)


def test_an_infinite_handle_is_refused(punch):
    """Blender stores an infinite handle as the largest float, 3.4e38."""
    obj, _, _ = punch
    from ikd.operators.curves import channels

    fcurve = channels.find_fcurve(
        obj.animation_data.action, obj, 'pose.bones["Hand"].rotation_quaternion', 0
    )
    fcurve.keyframe_points[1].handle_right[1] = float("inf")
    refused(("Key 2 of 'Hand'", "has a handle at 3.40282e+38"), bpy.ops.ikd.solve)


def test_large_but_plausible_keys_are_accepted(punch):
    """A root travelling 900 m is a long shot, not a typing slip."""
    obj, _, _ = punch
    pb = obj.pose.bones["UpperArm"]
    pb.ikd.dynamic = False
    for frame, x in ((0, 0.0), (36, 900.0)):
        pb.location = (x, 0.0, 0.0)
        pb.keyframe_insert("location", frame=frame)
    assert bpy.ops.ikd.bake() == {"FINISHED"}


@pytest.mark.parametrize("operator", ["solve", "bake"])
def test_a_ten_thousand_frame_window_is_refused_with_its_cost(punch, operator):
    obj, _, _ = punch
    obj.ikd.window = 10_000
    message = refused(
        ("a window of 10000 frames", "GB", "the budget is 2.0 GB and 60 s", "shorten the Window"),
        getattr(bpy.ops.ikd, operator),
    )
    assert ("Solving 1 constraint" if operator == "solve" else "Computing 37 frames") in message


def test_a_megahertz_substep_rate_is_refused(punch):
    obj, _, _ = punch
    obj.ikd.substep_hz = 1e6
    refused(("substeps per second", "lower the Substeps"), bpy.ops.ikd.bake)


def test_the_preview_refuses_a_ten_thousand_frame_window_and_shows_the_keys(punch):
    obj, _, _ = punch
    from ikd.operators.preview import bones as preview

    scene = bpy.context.scene
    scene.frame_set(20)
    keyed = [tuple(pb.rotation_quaternion) for pb in obj.pose.bones]
    obj.ikd.window = 10_000
    before = file_state()
    obj.ikd.live_preview = True
    try:
        for frame in (20, 5):
            scene.frame_set(frame)
        scene.frame_set(20)
        assert [tuple(pb.rotation_quaternion) for pb in obj.pose.bones] == keyed
        assert not preview._caches
    finally:
        obj.ikd.live_preview = False
    assert file_state() == before


def test_a_bake_in_memory_sized_batches_equals_one_batch(punch):
    """A long shot is baked in batches when it would not fit the memory budget at once;
    every window is independent, so the keys are bitwise the same."""
    obj, _, _ = punch
    from ikd.ikd_addon.dynamics import budget as costs
    from ikd.operators.checks import limits
    from ikd.operators.curves import channels
    from ikd.operators.reading.kd_pose import kd_frames
    from ikd.operators.reading.kd_setup import simulator
    from ikd.operators.reading.scene_data import read_trajectory

    frames = np.arange(0.0, 37.0)
    whole = kd_frames(obj, frames)
    plan = simulator(obj, read_trajectory(obj, obj.animation_data.action)).plan
    small = costs.Budget(memory=costs.batch_estimate(plan, 8, 7 / 24.0).memory)
    with limits.budget(small):
        assert len(limits.frame_batches(obj, plan, frames, 24.0)) > 1
        batched = kd_frames(obj, frames)
        assert bpy.ops.ikd.bake() == {"FINISHED"}
    for one, other in zip(whole.values, batched.values, strict=True):
        np.testing.assert_array_equal(one, other)
    baked = bpy.data.actions["PunchRigAction.KD"]
    fcurve = channels.find_fcurve(baked, obj, 'pose.bones["Hand"].rotation_quaternion', 2)
    co = np.empty(2 * len(fcurve.keyframe_points), np.float32)
    fcurve.keyframe_points.foreach_get("co", co)
    hand = whole.bones.index("Hand")
    np.testing.assert_array_equal(co[1::2], whole.values[hand][:, 2].astype(np.float32))


def test_a_frame_that_alone_exceeds_the_memory_budget_is_refused(punch):
    from ikd.ikd_addon.dynamics.budget import Budget
    from ikd.operators.checks import limits

    with limits.budget(Budget(memory=1e4)):
        refused(("Computing 37 frames", "the budget is 0 MB"), bpy.ops.ikd.bake)
