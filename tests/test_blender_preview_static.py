"""Tier 2: looking never changes the animator's data. The live preview writes the pose of
dynamic bones; the static pose of unkeyed ones (a tail) stays the animator's through on/off,
frame changes, a save and reload, and disabling the extension, and the preview equals the
bake."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from file_state import pose_values

from scripts import rig_cases
from scripts.scenes import world_tail

pytestmark = pytest.mark.blender


@pytest.fixture
def tail_rig(ikd):
    obj = rig_cases.arm_scene(tail=True)
    bpy.context.view_layer.objects.active = obj
    return obj


def static_tail(obj) -> dict:
    return {b: tuple(obj.pose.bones[b].rotation_quaternion) for b in rig_cases.TAIL}


def baked_rotations(obj, frame: int) -> dict:
    from ikd.operators.curves import channels

    source = obj.animation_data.action
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    baked = bpy.data.actions[source.name + ".KD"]
    return {
        pb.name: np.array(
            [
                channels.find_fcurve(
                    baked, obj, channels.bone_path(pb.name, "rotation_quaternion"), i
                ).evaluate(frame)
                for i in range(4)
            ]
        )
        for pb in obj.pose.bones
        if pb.ikd.dynamic
    }


def test_preview_on_and_off_leaves_the_static_pose(tail_rig):
    obj = tail_rig
    scene = bpy.context.scene
    before = static_tail(obj)
    scene.frame_set(10)
    tip_before = world_tail(obj, "Tail.2")
    obj.ikd.live_preview = True
    for frame in (5, 17, 3, 30, 10):
        scene.frame_set(frame)
    assert static_tail(obj) != before, "the preview shows the tail's dynamic pose"
    obj.ikd.live_preview = False
    assert static_tail(obj) == before
    assert np.array_equal(world_tail(obj, "Tail.2"), tip_before)


def test_preview_off_keeps_the_rotation_mode_of_euler_bones(tail_rig):
    obj = tail_rig
    scene = bpy.context.scene
    for k, bone in enumerate(rig_cases.TAIL):
        pb = obj.pose.bones[bone]
        pb.rotation_mode = "ZXY"
        pb.rotation_euler = (0.1 * (k + 1), -0.2, 0.3)

    def held() -> dict:
        return {
            b: (obj.pose.bones[b].rotation_mode, tuple(obj.pose.bones[b].rotation_euler))
            for b in rig_cases.TAIL
        }

    before = held()
    obj.ikd.live_preview = True
    for frame in (5, 17, 10):
        scene.frame_set(frame)
    assert held() != before, "the preview shows the tail's dynamic pose"
    obj.ikd.live_preview = False
    assert held() == before


def test_the_preview_equals_the_bake_even_after_a_cycle(tail_rig):
    obj = tail_rig
    scene = bpy.context.scene
    baked = baked_rotations(obj, 14)
    for _ in range(2):
        obj.ikd.live_preview = True
        scene.frame_set(14)
        shown = {b: np.array(obj.pose.bones[b].rotation_quaternion) for b in baked}
        obj.ikd.live_preview = False
        for bone, value in baked.items():
            assert np.max(np.abs(shown[bone] - value)) < 1e-6, bone
    assert baked_rotations(obj, 14).keys() == baked.keys()
    again = baked_rotations(obj, 14)
    for bone in baked:
        np.testing.assert_array_equal(again[bone], baked[bone])


def test_an_edit_of_the_static_pose_under_the_preview_is_kept(tail_rig):
    obj = tail_rig
    scene = bpy.context.scene
    obj.ikd.live_preview = True
    scene.frame_set(8)
    obj.pose.bones["Tail.1"].rotation_quaternion = (1.0, 0.0, 0.0, 0.0)  # the animator's pose
    scene.frame_set(9)
    obj.ikd.live_preview = False
    assert tuple(obj.pose.bones["Tail.1"].rotation_quaternion) == (1.0, 0.0, 0.0, 0.0)


def test_saving_under_the_preview_writes_the_static_pose(tail_rig, tmp_path):
    obj = tail_rig
    scene = bpy.context.scene
    before = pose_values(obj)
    obj.ikd.live_preview = True
    scene.frame_set(12)
    shown = static_tail(obj)
    path = str(tmp_path / "preview.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    assert static_tail(obj) == shown, "the preview is shown again after the save"
    bpy.ops.wm.open_mainfile(filepath=path)
    obj = bpy.data.objects["ArmRig"]
    for bone in rig_cases.TAIL:
        settings = obj.pose.bones[bone].ikd  # the record stays: it is the animator's pose
        assert tuple(settings.static_rotation) == before[bone][1]
        assert tuple(obj.pose.bones[bone].rotation_quaternion) == before[bone][1]


def test_disabling_the_extension_puts_the_static_pose_back(tail_rig):
    from scripts.batch import ensure_extension

    obj = tail_rig
    before = static_tail(obj)
    obj.ikd.live_preview = True
    bpy.context.scene.frame_set(12)
    import ikd

    ikd.unregister()
    try:
        assert static_tail(obj) == before
    finally:
        ikd.register()
        ensure_extension()


@pytest.mark.parametrize("change", ["gravity", "fps", "move", "rest", "static"])
def test_the_preview_never_shows_a_stale_frame(tail_rig, change):
    obj = tail_rig
    scene = bpy.context.scene
    obj.ikd.live_preview = True
    scene.frame_set(14)
    if change == "gravity":
        scene.gravity = (0.0, 3.0, -9.81)
    elif change == "fps":
        scene.render.fps = 30
    elif change == "move":
        obj.rotation_euler.z += 0.7
    elif change == "rest":
        bpy.ops.object.mode_set(mode="EDIT")
        obj.data.edit_bones["Tail.2"].tail.z -= 0.05
        bpy.ops.object.mode_set(mode="OBJECT")
    else:
        obj.pose.bones["Tail.0"].rotation_quaternion = (0.9, 0.0, 0.0, 0.43)
    bpy.context.view_layer.update()
    scene.frame_set(15)
    scene.frame_set(14)
    shown = {b: np.array(obj.pose.bones[b].rotation_quaternion) for b in rig_cases.TAIL}
    obj.ikd.live_preview = False
    baked = baked_rotations(obj, 14)
    for bone in rig_cases.TAIL:
        assert np.max(np.abs(shown[bone] - baked[bone])) < 1e-6, bone
