"""Tier 2: the solve meets what Blender plays (constraints, drivers, NLA, inherit options),
or refuses clearly and leaves the file as it was (scale, a moving object, Edit Mode)."""

from __future__ import annotations

import bpy
import numpy as np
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


def test_an_armature_whose_scale_changes_is_refused_and_nothing_changes(ikd):
    obj, _ = rig_cases.case_scene("object_scale")
    before = file_state()
    for operator in (bpy.ops.ikd.solve, bpy.ops.ikd.bake):
        with pytest.raises(RuntimeError, match="changes its scale"):
            operator()
    assert file_state() == before


def test_a_dynamic_bone_under_a_scaled_parent_swings_and_solves_at_its_scale(ikd):
    """The preview and the bake swing it at the length Blender shows; the solve, whose
    model swings at the rest length, is aimed on the tip Blender shows until it meets it."""
    obj, target = rig_cases.case_scene("bone_scale")
    before = file_state()
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    item = obj.ikd.constraints[0]
    shown = rig_cases.viewport_miss(obj, target)
    assert abs(shown - item.error) < 2e-6, "the reported error is the one Blender shows"
    assert item.status == "CONVERGED" and shown <= obj.ikd.tolerance, item.message
    assert "at its scale" in item.message
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert file_state()["actions"] == before["actions"]
    scene = bpy.context.scene
    scene.frame_set(8)  # the upper arm at 1.2
    keyed = rig_cases.world_tail(obj, "Hand")
    obj.ikd.live_preview = True
    scene.frame_set(8)
    shown = obj.pose.bones["Forearm"]
    assert abs(obj.data.bones["Forearm"].length * 1.2 - (shown.tail - shown.head).length) < 1e-4
    assert np.linalg.norm(rig_cases.world_tail(obj, "Hand") - keyed) > 0.01
    obj.ikd.live_preview = False


def test_a_dynamic_bone_moved_by_a_driver_swings_on_top_of_it(ikd):
    obj, _ = rig_cases.case_scene("nla")
    fc = obj.pose.bones["Forearm"].driver_add("rotation_quaternion", 1)
    fc.driver.expression = "0.1"
    scene = bpy.context.scene
    scene.frame_set(20)
    driven = np.array(obj.pose.bones["Forearm"].matrix)
    obj.ikd.live_preview = True
    scene.frame_set(20)
    swung = np.array(obj.pose.bones["Forearm"].matrix)
    assert np.abs(swung - driven).max() > 1e-3, "the KD motion is added to the driven pose"
    assert tuple(obj.pose.bones["Forearm"].rotation_quaternion)[1] == pytest.approx(0.1)
    obj.ikd.live_preview = False
    scene.frame_set(20)
    np.testing.assert_allclose(np.array(obj.pose.bones["Forearm"].matrix), driven, atol=1e-6)
    assert not [o for o in bpy.data.objects if o.get("ikd_layer_of")], "the layer is gone"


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


@pytest.mark.parametrize("setting", ["use_inherit_rotation", "use_local_location"])
def test_a_dynamic_bone_with_an_inherit_option_off_solves_as_the_viewport_shows_it(ikd, setting):
    """The forearm turns with the world, not its parent (or moves along the armature's
    axes): shown through the IKD layer, solved, cleared."""
    obj, target = rig_cases.case_scene("plain")
    setattr(obj.data.bones["Forearm"], setting, False)
    before = file_state()
    assert rig_cases.viewport_miss(obj, target) > 0.01
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    item = obj.ikd.constraints[0]
    shown = rig_cases.viewport_miss(obj, target)
    assert abs(shown - item.error) < 2e-6, "the reported error is the one Blender shows"
    assert (item.status == "CONVERGED") == (shown <= obj.ikd.tolerance)
    # Inherit rotation off: a correction of the upper arm no longer turns the forearm, which
    # the solve's model learns only from what Blender plays (its refine rounds).
    assert shown <= (1e-3 if setting == "use_inherit_rotation" else 1e-4)
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert file_state()["actions"] == before["actions"]
    assert not [o for o in bpy.data.objects if o.get("ikd_layer_of")]


def test_a_squashed_and_stretched_dynamic_bone_swings_and_solves_at_its_keyed_scale(ikd):
    obj, target = rig_cases.case_scene("plain")
    forearm = obj.pose.bones["Forearm"]
    for frame, stretch in ((0, 1.0), (8, 1.25), (16, 0.85), (36, 1.0)):
        forearm.scale = (1.0 / stretch**0.5, stretch, 1.0 / stretch**0.5)
        forearm.keyframe_insert("scale", frame=frame, group="Forearm")
    before = file_state()
    scene = bpy.context.scene
    scene.frame_set(8)
    keyed = rig_cases.world_tail(obj, "Hand")
    obj.ikd.live_preview = True
    scene.frame_set(8)
    swung = rig_cases.world_tail(obj, "Hand")
    assert np.linalg.norm(swung - keyed) > 0.01
    assert (forearm.tail - forearm.head).length == pytest.approx(
        1.25 * obj.data.bones["Forearm"].length, rel=1e-4
    )
    assert [o for o in bpy.data.objects if o.get("ikd_layer_of")], "shown through the layer"
    obj.ikd.live_preview = False
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    item = obj.ikd.constraints[0]
    shown = rig_cases.viewport_miss(obj, target)
    assert abs(shown - item.error) < 2e-6
    assert item.status == "CONVERGED" and shown <= obj.ikd.tolerance, item.message
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert file_state()["actions"] == before["actions"]
    assert not [o for o in bpy.data.objects if o.get("ikd_layer_of")]


def _add_constraint(obj: bpy.types.Object, kind: str) -> None:
    pb = obj.pose.bones["Forearm"]
    con = pb.constraints.new(kind)
    if kind == "ARMATURE":
        target = con.targets.new()
        target.target, target.subtarget = obj, "Ctrl"
        return
    con.target, con.subtarget = obj, "Ctrl"
    if kind == "COPY_ROTATION":
        con.influence = 0.5
    if kind == "CHILD_OF":
        con.set_inverse_pending = True


@pytest.mark.parametrize(
    "kind", ["COPY_ROTATION", "COPY_TRANSFORMS", "DAMPED_TRACK", "CHILD_OF", "ARMATURE"]
)
def test_a_dynamic_bone_a_constraint_poses_swings_on_top_and_the_bake_plays_it(ikd, kind):
    obj, _ = rig_cases.case_scene("plain")
    _add_constraint(obj, kind)
    scene = bpy.context.scene
    scene.frame_set(20)
    constrained = rig_cases.world_tail(obj, "Hand")
    obj.ikd.live_preview = True
    scene.frame_set(20)
    previewed = rig_cases.world_tail(obj, "Hand")
    assert np.linalg.norm(previewed - constrained) > 0.005, "the KD motion shows"
    obj.ikd.live_preview = False
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    scene.frame_set(20)
    np.testing.assert_allclose(rig_cases.world_tail(obj, "Hand"), previewed, atol=1e-5)
