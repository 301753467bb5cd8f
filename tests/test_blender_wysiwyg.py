"""Tier 2: what you see is the KD pose. A played bake never becomes the static pose of the
unkeyed bones (switching back to the source, a re-bake, the preview); bakes are continuous
curves and equal the preview between frames within the interpolation of one key a frame."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from whip_rig import FRAMES, TAIL, tips, whip_scene

from scripts import rig_cases
from scripts.scenes import assign_action, world_tail

pytestmark = pytest.mark.blender


def kd(obj, frames):
    from ikd.operators.reading.kd_pose import kd_frames

    return kd_frames(obj, np.asarray(frames, float))


def tail_static(obj) -> dict:
    return {b: tuple(obj.pose.bones[b].rotation_quaternion) for b in rig_cases.TAIL}


@pytest.fixture
def tail_rig(ikd):
    obj = rig_cases.arm_scene(tail=True)
    bpy.context.view_layer.objects.active = obj
    return obj


@pytest.mark.parametrize("played", ["scrubbed", "rendered"])
def test_a_played_bake_does_not_become_the_static_pose(tail_rig, tmp_path, played):
    obj = tail_rig
    scene = bpy.context.scene
    source = obj.animation_data.action
    static = tail_static(obj)
    first = kd(obj, range(0, 37))
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    if played == "scrubbed":
        for frame in (3, 17, 30, 20):
            scene.frame_set(frame)
    else:
        add_camera(scene)
        scene.frame_start, scene.frame_end = 18, 21
        scene.render.filepath = str(tmp_path / "bake_")
        bpy.ops.render.render(animation=True)
        scene.frame_start, scene.frame_end = 0, 36
    assert tail_static(obj) != static, "the bake played into the tail"
    assign_action(obj, source)
    bpy.context.view_layer.update()
    assert tail_static(obj) == static
    again = kd(obj, range(0, 37))
    for a, b in zip(first.values, again.values, strict=True):
        np.testing.assert_array_equal(a, b)
    obj.ikd.live_preview = True
    for frame in (10, 30):
        scene.frame_set(frame)
        shown = world_tail(obj, "Tail.2")
        obj.ikd.live_preview = False
        bake_tip = _bake_tip(obj, frame)
        obj.ikd.live_preview = True
        assert np.linalg.norm(shown - bake_tip) < 1e-5


def add_camera(scene) -> None:
    """A tiny Workbench render of the arm from the side, boxes on the tail bones."""
    import bmesh  # importable once bpy is
    from mathutils import Vector

    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.display.render_aa = "OFF"
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    scene.camera = camera
    camera.location = (1.6, 0.35, 1.4)
    aim = Vector((0.0, 0.35, 1.4)) - camera.location
    camera.rotation_euler = aim.to_track_quat("-Z", "Y").to_euler()
    obj = bpy.data.objects["ArmRig"]
    for bone in rig_cases.TAIL:
        mesh = bpy.data.meshes.new(bone)
        bm = bmesh.new()
        bmesh.ops.create_cube(bm, size=0.04)
        bm.to_mesh(mesh)
        bm.free()
        box = bpy.data.objects.new(bone + "Box", mesh)
        scene.collection.objects.link(box)
        box.parent, box.parent_type, box.parent_bone = obj, "BONE", bone


def _bake_tip(obj, frame: int) -> np.ndarray:
    scene = bpy.context.scene
    source = obj.animation_data.action
    assign_action(obj, bpy.data.actions[source.name + ".KD"])
    scene.frame_set(frame)
    tip = world_tail(obj, "Tail.2")
    assign_action(obj, source)
    bpy.context.view_layer.update()
    return tip


def test_an_edit_of_the_static_pose_after_a_bake_is_the_animators(tail_rig):
    obj = tail_rig
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    pb = obj.pose.bones["Tail.1"]
    pb.rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    assert tuple(pb.rotation_quaternion) == (1.0, 0.0, 0.0, 0.0)
    assert tuple(pb.ikd.static_rotation) == (1.0, 0.0, 0.0, 0.0)


def test_a_bake_left_playing_in_a_saved_file_is_no_static_pose(tail_rig, tmp_path):
    obj = tail_rig
    scene = bpy.context.scene
    static = tail_static(obj)
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    scene.frame_set(20)
    path = str(tmp_path / "bake_playing.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    obj = bpy.data.objects["ArmRig"]
    assign_action(obj, bpy.data.actions["ArmRigAction"])
    bpy.context.view_layer.update()
    assert tail_static(obj) == static


@pytest.mark.parametrize("mode", ["XYZ", "ZXY", "QUATERNION"])
def test_bakes_are_continuous_and_equal_the_preview_between_frames(ikd, mode):
    from ikd.ikd_addon.numerics import rotation_modes as rm

    obj = whip_scene("XYZ" if mode == "QUATERNION" else mode)
    if mode == "QUATERNION":
        for bone in TAIL:
            pb = obj.pose.bones[bone]
            q = pb.rotation_euler.to_quaternion()
            pb.rotation_mode = "QUATERNION"
            pb.rotation_quaternion = q
    frames = np.arange(FRAMES[0], FRAMES[1] + 1.0)
    baked = kd(obj, frames)
    for bone, values in zip(baked.bones, baked.values, strict=True):
        quats = rm.channels_to_quaternion(mode, values)
        turn = 2.0 * np.arccos(np.clip(np.abs(np.sum(quats[1:] * quats[:-1], axis=1)), 0, 1))
        # a step of the triple is the step of the pose (no branch jump), give or take the
        # faster Euler angles away from gimbal lock
        step = np.abs(np.diff(values, axis=0)).max(axis=1)
        assert np.all(step <= 2.0 * turn + 1e-6), bone
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    half = np.arange(FRAMES[0], FRAMES[1]) + 0.5
    obj.ikd.live_preview = True
    shown = tips(obj, half)
    obj.ikd.live_preview = False
    assign_action(obj, bpy.data.actions[obj.animation_data.action.name + ".KD"])
    played = tips(obj, half)
    assert np.max(np.linalg.norm(shown - played, axis=-1)) < 0.005


@pytest.mark.parametrize("edit", ["constraint", "driver", "nla"])
def test_constraint_driver_and_nla_edits_drop_the_preview(tail_rig, edit):
    obj = tail_rig
    scene = bpy.context.scene
    from ikd.operators.preview import bones

    obj.ikd.live_preview = True
    scene.frame_set(14)
    cache = bones.PREVIEW.caches.get(obj.name)
    assert cache is not None
    if edit == "constraint":
        con = obj.pose.bones["UpperArm"].constraints.new("COPY_ROTATION")
        con.target, con.subtarget = obj, "Ctrl"
        bpy.context.view_layer.update()
        con.influence = 0.5
    elif edit == "driver":
        fcurve = obj.pose.bones["UpperArm"].driver_add("location", 2)
        fcurve.driver.type = "SCRIPTED"
        fcurve.driver.expression = "0.05"
    else:
        track = obj.animation_data.nla_tracks.new()
        strip = track.strips.new("Sway", 0, obj.animation_data.action.copy())
        strip.blend_type = "ADD"
        strip.influence = 0.5
    bpy.context.view_layer.update()
    scene.frame_set(15)
    assert bones.PREVIEW.caches.get(obj.name) is not cache, "the edit dropped the cache"
    shown = _tail_tips(obj)
    bones.invalidate(obj.name)  # a preview built afresh from the edited rig
    scene.frame_set(15)
    np.testing.assert_allclose(shown, _tail_tips(obj), atol=1e-6)


def _tail_tips(obj) -> np.ndarray:
    return np.array([tuple(obj.pose.bones[b].tail) for b in rig_cases.TAIL])


def test_a_refusal_and_a_stopped_preview_are_kept_for_the_sidebar(tail_rig):
    from file_state import file_state
    from ikd.operators.checks.context import last_refusal
    from ikd.operators.preview import bones

    obj = tail_rig
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    before = file_state()
    with pytest.raises(RuntimeError):
        bpy.ops.ikd.bake()  # it plays its bake: refused
    assert file_state() == before
    label, why = last_refusal[obj.name]
    assert "plays the bake" in why and label
    assign_action(obj, bpy.data.actions["ArmRigAction"])
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    assert obj.name not in last_refusal
    obj.ikd.substep_hz = 24.0  # far too few substeps for a stiff bone: the preview cannot run
    obj.pose.bones["Forearm"].ikd.frequency = 40.0
    obj.ikd.live_preview = True
    bpy.context.scene.frame_set(5)
    assert "stiff" in bones.PREVIEW.errors[obj.name]


def _shown_is_kd(obj) -> float:
    """The largest angle between a shown dynamic bone and a fresh one-frame evaluation."""
    from ikd.ikd_addon.numerics import rotation_modes as rm
    from ikd.operators.reading.kd_pose import kd_frames

    frame = bpy.context.scene.frame_current_final
    fresh = kd_frames(obj, np.array([frame]), continuous=False)
    worst = 0.0
    for bone, values in zip(fresh.bones, fresh.values, strict=True):
        pb = obj.pose.bones[bone]
        want = rm.channels_to_quaternion(pb.rotation_mode, values[0])
        shown = rm.channels_to_quaternion(
            pb.rotation_mode, np.array(tuple(getattr(pb, rm.data_path(pb.rotation_mode))))
        )
        worst = max(worst, 2.0 * np.arccos(min(1.0, abs(float(np.dot(want, shown))))))
    return worst


def test_a_key_edit_after_a_bake_shows_the_kd_pose_at_once(tail_rig):
    # Found by the WYSIWYG machine: with boxes parented to the tail, an update dropped the
    # preview's cache and nothing built it again before a frame change; after a bake and a
    # key edit the viewport showed the keyed pose (Forearm 0.048 rad off at frame 0).
    from ikd.operators.curves import channels

    obj = tail_rig
    add_camera(bpy.context.scene)
    bpy.context.view_layer.objects.active = obj
    obj.ikd.live_preview = True
    assert _shown_is_kd(obj) < 1e-5
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    fc = channels.find_fcurve(
        obj.animation_data.action, obj, channels.bone_path("Hand", "rotation_quaternion"), 3
    )
    fc.keyframe_points[1].co[1] += 0.3
    fc.update()
    bpy.context.view_layer.update()
    assert _shown_is_kd(obj) < 1e-5


@pytest.mark.parametrize("mode", ["XYZ", "ZXY"])
def test_a_rotation_mode_change_keeps_the_static_pose(tail_rig, mode):
    # Found by the WYSIWYG machine: the kept static rotation was read in the new mode's
    # channels (a quaternion's first three numbers as Euler angles).
    from ikd.ikd_addon.numerics import rotation_modes as rm

    obj = tail_rig
    pb = obj.pose.bones["Tail.0"]
    static = np.array(tuple(pb.rotation_quaternion))
    obj.ikd.live_preview = True
    bpy.context.scene.frame_set(9)
    pb.rotation_mode = mode  # Blender converts what the bone shows: the preview's pose
    bpy.context.view_layer.update()
    assert pb.ikd.static_mode == mode
    kept = rm.channels_to_quaternion(mode, np.array(tuple(pb.ikd.static_rotation)[:3]))
    assert abs(abs(float(np.dot(kept, static / np.linalg.norm(static)))) - 1.0) < 1e-6
    assert _shown_is_kd(obj) < 1e-5
    obj.ikd.live_preview = False
    shown = rm.channels_to_quaternion(mode, np.array(tuple(pb.rotation_euler)))
    assert abs(abs(float(np.dot(shown, static / np.linalg.norm(static)))) - 1.0) < 1e-6


def test_a_static_value_typed_in_shows_the_kd_pose(tail_rig):
    # Found by the WYSIWYG machine: a value set by hand in a previewed bone stayed shown
    # (no frame change, no cache change) when it was the animator's static value again.
    obj = tail_rig
    pb = obj.pose.bones["Tail.1"]
    static = tuple(pb.rotation_quaternion)
    obj.ikd.live_preview = True
    bpy.context.scene.frame_set(9)
    assert tuple(pb.rotation_quaternion) != static
    pb.rotation_quaternion = static
    bpy.context.view_layer.update()
    assert _shown_is_kd(obj) < 1e-5
    assert tuple(pb.ikd.static_rotation) == pytest.approx(static)
