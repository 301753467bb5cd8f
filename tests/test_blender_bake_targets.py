"""Tier 2: where a bake goes (a new action, replaced in place on a re-bake, or over the source
action's own channels) and what it covers (all or selected dynamic bones; scene, preview or
another range)."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from refusal import action_curves, curve_state, refused

from scripts.scenes import aim_hand, assign_action, punch_scene, world_tail

pytestmark = pytest.mark.blender

CONTACT = 12
HAND = 'pose.bones["Hand"].rotation_quaternion'
FOREARM = 'pose.bones["Forearm"].rotation_quaternion'


@pytest.fixture
def punch(ikd):
    obj = punch_scene()
    bpy.context.view_layer.objects.active = obj
    return obj


def curve(action, obj, path, index=0):
    from ikd.operators.curves import channels

    return channels.find_fcurve(action, obj, path, index)


def key_frames(fcurve) -> list[float]:
    return [k.co[0] for k in fcurve.keyframe_points]


def kd_values(obj, bone: str, frames) -> np.ndarray:
    from ikd.operators.reading.kd_pose import kd_frames

    result = kd_frames(obj, np.asarray(frames, float))
    return result.values[result.bones.index(bone)]


def test_a_rebake_replaces_the_kd_action_where_it_is(punch):
    obj = punch
    source = obj.animation_data.action
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    first = bpy.data.actions["PunchRigAction.KD"]
    # Something plays the bake: another rig and an NLA strip.
    other = obj.copy()
    bpy.context.scene.collection.objects.link(other)
    assign_action(other, first)
    strip = obj.animation_data.nla_tracks.new().strips.new("KD", 0, first)
    obj.pose.bones["Hand"].ikd.frequency = 2.0
    for _ in range(3):
        assert bpy.ops.ikd.bake() == {"FINISHED"}
    names = sorted(a.name for a in bpy.data.actions)
    assert names == ["PunchRigAction", "PunchRigAction.KD"], names
    baked = bpy.data.actions["PunchRigAction.KD"]
    assert baked.use_fake_user and baked.ikd.bake_source == source
    assert other.animation_data.action == baked and strip.action == baked
    # The new bake is of the new settings.
    frames = np.arange(0, 37)
    expected = kd_values(obj, "Hand", frames)[:, 1].astype(np.float32)
    co = np.array([k.co[1] for k in curve(baked, obj, HAND, 1).keyframe_points], np.float32)
    np.testing.assert_array_equal(co, expected)
    if hasattr(baked, "slots"):  # the rig that played the old bake still plays its slot
        assert other.animation_data.action_slot is not None
        assert other.animation_data.action_slot.identifier == "OBPunchRig"


def test_a_bake_name_taken_by_another_actions_bake_is_refused(punch):
    obj = punch
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    other = obj.animation_data.action.copy()
    other.name = "Other"
    assign_action(obj, other)
    refused("is the bake of 'PunchRigAction'", bpy.ops.ikd.bake, action_name="PunchRigAction.KD")


def test_baking_the_bake_that_plays_is_refused(punch):
    obj = punch
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    assert obj.animation_data.action.name == "PunchRigAction.KD"
    refused("play its source 'PunchRigAction'", bpy.ops.ikd.bake)


def test_a_custom_range_bakes_exactly_its_frames(punch):
    obj = punch
    assert bpy.ops.ikd.bake(frame_range="CUSTOM", frame_start=5, frame_end=17) == {"FINISHED"}
    baked = bpy.data.actions["PunchRigAction.KD"]
    assert key_frames(curve(baked, obj, HAND)) == list(range(5, 18))


def test_the_preview_range_is_baked_when_asked(punch):
    scene = bpy.context.scene
    refused("no preview range", bpy.ops.ikd.bake, frame_range="PREVIEW")
    scene.use_preview_range = True
    scene.frame_preview_start, scene.frame_preview_end = 10, 20
    assert bpy.ops.ikd.bake(frame_range="PREVIEW") == {"FINISHED"}
    baked = bpy.data.actions["PunchRigAction.KD"]
    assert key_frames(curve(baked, punch, HAND)) == list(range(10, 21))


def test_a_range_that_ends_before_it_starts_is_refused(punch):
    refused(
        "ends (frame 3) before it starts (frame 9)",
        bpy.ops.ikd.bake,
        frame_range="CUSTOM",
        frame_start=9,
        frame_end=3,
    )


def select_only(obj, names):
    for pb in obj.pose.bones:
        selected = pb.name in names
        if hasattr(pb, "select"):
            pb.select = selected
        else:
            pb.bone.select = selected


def test_selected_bones_only(punch):
    obj = punch
    source = obj.animation_data.action
    select_only(obj, ["Hand"])
    assert bpy.ops.ikd.bake(bones="SELECTED") == {"FINISHED"}
    baked = bpy.data.actions["PunchRigAction.KD"]
    assert key_frames(curve(baked, obj, HAND)) == list(range(0, 37))
    assert curve_state(curve(baked, obj, FOREARM)) == curve_state(curve(source, obj, FOREARM))


def test_selecting_no_bone_or_a_bone_that_is_not_dynamic_is_refused(punch):
    obj = punch
    select_only(obj, [])
    refused("No bone is selected", bpy.ops.ikd.bake, bones="SELECTED")
    obj.pose.bones["Forearm"].ikd.dynamic = False
    select_only(obj, ["Forearm", "Hand"])
    refused("'Forearm'", bpy.ops.ikd.bake, bones="SELECTED", target="IN_PLACE")


def test_in_place_writes_the_kd_motion_over_the_range_and_keeps_the_keys_outside(punch):
    obj = punch
    action = obj.animation_data.action
    before = {path: curve_state(curve(action, obj, path, 1)) for path in (HAND, FOREARM)}
    keyed_frames = key_frames(curve(action, obj, HAND))
    expected = kd_values(obj, "Hand", range(10, 21))
    assert bpy.ops.ikd.bake(
        target="IN_PLACE", frame_range="CUSTOM", frame_start=10, frame_end=20
    ) == {"FINISHED"}
    assert obj.animation_data.action == action
    hand = curve(action, obj, HAND, 1)
    frames = key_frames(hand)
    outside = [f for f in keyed_frames if not 10 <= f <= 20]
    assert frames == sorted(outside + list(range(10, 21)))
    values = {k.co[0]: k.co[1] for k in hand.keyframe_points}
    np.testing.assert_array_equal(
        [values[f] for f in range(10, 21)], expected[:, 1].astype(np.float32)
    )
    original = bpy.data.actions["PunchRigAction.IKD_before_bake"]
    kept = {
        k.co[0]: tuple(k.co) + tuple(k.handle_left) + tuple(k.handle_right)
        for k in curve(original, obj, HAND, 1).keyframe_points
    }
    for key in hand.keyframe_points:
        if key.co[0] in outside:
            assert (
                tuple(key.co) + tuple(key.handle_left) + tuple(key.handle_right) == kept[key.co[0]]
            )
    # The baked bones play their bake: they are no longer dynamic (no double dynamics).
    assert [pb.ikd.dynamic for pb in obj.pose.bones] == [False, False, False]
    # Clear gives everything back.
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert {p: curve_state(curve(action, obj, p, 1)) for p in (HAND, FOREARM)} == before
    assert [pb.ikd.dynamic for pb in obj.pose.bones] == [True, True, True]
    assert sorted(a.name for a in bpy.data.actions) == ["PunchRigAction"]


def test_in_place_on_a_solved_action_clear_gives_the_animators_keys(punch):
    obj = punch
    scene = bpy.context.scene
    _, target = aim_hand(obj, [0.02, -0.01, -0.03], CONTACT)
    action = obj.animation_data.action
    animators = action_curves(action)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert bpy.ops.ikd.bake(target="IN_PLACE") == {"FINISHED"}
    # The in-place bake plays the solved motion: the hand meets the target.
    scene.frame_set(CONTACT)
    assert np.linalg.norm(world_tail(obj, "Hand") - np.array(target.location)) < 2e-4
    refused("holds an in-place bake", bpy.ops.ikd.solve)
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert action_curves(action) == animators
    assert sorted(a.name for a in bpy.data.actions) == ["PunchRigAction"]


def test_an_in_place_rebake_starts_from_the_keys_before_the_first_bake(punch):
    obj = punch
    action = obj.animation_data.action
    assert bpy.ops.ikd.bake(target="IN_PLACE") == {"FINISHED"}
    obj.pose.bones["Hand"].ikd.frequency = 2.0  # a setting changed after the bake
    select_only(obj, ["Hand"])
    assert bpy.ops.ikd.bake(target="IN_PLACE", bones="SELECTED") == {"FINISHED"}
    rebaked = action_curves(action)
    assert [pb.ikd.dynamic for pb in obj.pose.bones] == [True, True, False]
    # The same as one in-place bake, with these settings, of the untouched keys.
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert [pb.ikd.dynamic for pb in obj.pose.bones] == [True, True, True]
    select_only(obj, ["Hand"])
    assert bpy.ops.ikd.bake(target="IN_PLACE", bones="SELECTED") == {"FINISHED"}
    assert action_curves(action) == rebaked
    kept = [a.name for a in bpy.data.actions if a.name.endswith(".IKD_before_bake")]
    assert kept == ["PunchRigAction.IKD_before_bake"]


def test_a_refused_in_place_bake_changes_nothing(punch):
    obj = punch
    assert bpy.ops.ikd.bake(target="IN_PLACE") == {"FINISHED"}
    for pb in obj.pose.bones:
        pb.ikd.dynamic = True  # would be baked again from the kept keys...
    obj.ikd.window = 10_000  # ...with settings beyond the budget
    refused("the budget is", bpy.ops.ikd.bake, target="IN_PLACE")
