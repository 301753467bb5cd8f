"""Tier 2: the solve meets what Blender plays (constraints, drivers, NLA, inherit options),
or refuses clearly and leaves the file as it was (scale, a moving object, Edit Mode)."""

from __future__ import annotations

import bpy
import pytest
from file_state import file_state

from scripts import rig_cases

pytestmark = pytest.mark.blender

SOLVED = ("copy_rotation", "inherit_rotation_off", "ik_half", "driver", "nla", "object_rotation")


@pytest.mark.parametrize("case", SOLVED)
def test_the_solve_meets_the_pose_blender_shows(ikd, case):
    obj, target = rig_cases.case_scene(case)
    miss_before = rig_cases.viewport_miss(obj, target)
    assert miss_before > 0.01, "the dynamics must be visible"
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    item = obj.ikd.constraints[0]
    assert item.status == "CONVERGED", item.message
    shown = rig_cases.viewport_miss(obj, target)
    assert shown <= 1e-4
    assert abs(shown - item.error) < 2e-6, "the reported error is the one Blender shows"


def test_a_bone_its_keys_do_not_drive_is_not_corrected(ikd):
    """Copy Rotation sets the upper arm: its keys stay as the animator made them."""
    obj, _ = rig_cases.case_scene("copy_rotation")
    from ikd.operators.curves import channels

    action = obj.animation_data.action
    path = channels.bone_path("UpperArm", "rotation_quaternion")
    before = [tuple(p.co) for p in channels.find_fcurve(action, obj, path, 0).keyframe_points]
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    after = [tuple(p.co) for p in channels.find_fcurve(action, obj, path, 0).keyframe_points]
    assert after == before
    assert path not in {p for p, _, _ in ikd.operators.writing.keys.written_channels(action, obj)}


def test_a_constraint_with_no_directly_keyed_bone_left_is_refused(ikd):
    obj, _ = rig_cases.case_scene("copy_rotation")
    for bone in ("Forearm", "Hand"):
        con = obj.pose.bones[bone].constraints.new("COPY_ROTATION")
        con.target, con.subtarget = obj, "Ctrl"
        obj.pose.bones[bone].ikd.dynamic = False
    obj.pose.bones["Shoulder"].ikd.dynamic = True  # something to simulate
    before = file_state()
    with pytest.raises(
        RuntimeError,
        match="no bone whose keys drive it directly.*'Hand'"
        " follows its Copy Rotation constraint",
    ):
        bpy.ops.ikd.solve()
    assert file_state() == before


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("object_scale", "changes its scale"),
        ("bone_scale", "Dynamic bone 'Forearm' is shown scaled"),
    ],
)
def test_what_ikd_cannot_simulate_is_refused_and_nothing_changes(ikd, case, message):
    obj, _ = rig_cases.case_scene(case)
    before = file_state()
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.ikd.solve()
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.ikd.bake()
    assert file_state() == before


def test_a_dynamic_bone_moved_by_a_driver_is_refused(ikd):
    obj, _ = rig_cases.case_scene("nla")
    fc = obj.pose.bones["Forearm"].driver_add("rotation_quaternion", 1)
    fc.driver.expression = "0.1"
    bpy.context.scene.frame_set(3)  # the driver evaluated before the state is taken
    before = file_state()
    with pytest.raises(RuntimeError, match="Dynamic bone 'Forearm' is also moved by a driver"):
        bpy.ops.ikd.solve()
    assert file_state() == before


@pytest.mark.parametrize("case", ["ik_half", "object_rotation"])
def test_the_result_does_not_depend_on_the_playhead(ikd, case):
    results = []
    for frame in (12, 30, 0):
        obj, _ = rig_cases.case_scene(case)
        bpy.context.scene.frame_set(frame)
        assert bpy.ops.ikd.solve() == {"FINISHED"}
        results.append((obj.ikd.constraints[0].error, file_state()["actions"]))
    assert results[0] == results[1] == results[2]


def test_edit_mode_is_refused_and_nothing_changes(ikd):
    obj, _ = rig_cases.case_scene("driver")
    bpy.ops.object.mode_set(mode="EDIT")
    obj.data.edit_bones["Forearm"].tail.z += 0.1
    before_keys = file_state()["actions"]
    for op in (bpy.ops.ikd.solve, bpy.ops.ikd.bake):
        with pytest.raises(RuntimeError, match="Edit Mode"):
            op()
    assert file_state()["actions"] == before_keys
    bpy.ops.object.mode_set(mode="OBJECT")
