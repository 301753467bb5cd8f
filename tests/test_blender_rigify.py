"""Tier 2: a Rigify rig generated from the human metarig (Rigify ships with Blender). The
left arm's FK controls are keyed to punch; the forearm and hand controls are dynamic, and
Rigify's own constraints carry them to the deform bones. The solve meets a target with the
hand as Blender shows it, and the deform hand follows."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from scripts.demo_rigs import punch_arm
from scripts.scenes import add_empty, empty_scene

pytestmark = pytest.mark.blender

ARM = ("upper_arm_fk.L", "forearm_fk.L", "hand_fk.L")
KEY_FRAMES = (0, 2, 12, 14, 24, 36)
CONTACT = 12


@pytest.fixture(scope="module")
def rigify_file(ikd, tmp_path_factory):
    """The generated rig, keyed, saved once (generating takes a while)."""
    import addon_utils

    empty_scene()
    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    bpy.ops.pose.rigify_generate()
    rig = bpy.context.active_object
    rig.pose.bones["upper_arm_parent.L"]["IK_FK"] = 1.0  # the arm follows its FK controls
    poses = punch_arm().trajectory.sample(np.array(KEY_FRAMES, float) / 24.0).rotation
    for k, frame in enumerate(KEY_FRAMES):
        for b, name in enumerate(ARM):
            pb = rig.pose.bones[name]
            pb.rotation_mode = "QUATERNION"
            pb.rotation_quaternion = poses[k, b]
            pb.keyframe_insert("rotation_quaternion", frame=frame, group=name)
    for name in ARM[1:]:
        settings = rig.pose.bones[name].ikd
        settings.dynamic, settings.frequency, settings.damping_ratio = True, 4.0, 0.5
        settings.gravity_factor = 0.0
    rig.ikd.auto_window = False
    rig.ikd.window = 6
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 0, 36
    path = str(tmp_path_factory.mktemp("rigify") / "rigify_punch.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


def tip(rig, bone: str) -> np.ndarray:
    bpy.context.view_layer.update()
    return np.array(rig.matrix_world @ rig.pose.bones[bone].tail)


def test_rigify_arm_meets_its_target_as_blender_shows_it(rigify_file):
    bpy.ops.wm.open_mainfile(filepath=rigify_file)
    rig = bpy.data.objects["rig"]
    bpy.context.view_layer.objects.active = rig
    scene = bpy.context.scene
    scene.frame_set(4)
    deform_early = tip(rig, "DEF-hand.L")
    scene.frame_set(CONTACT)
    played = tip(rig, "hand_fk.L")
    assert (
        np.linalg.norm(tip(rig, "DEF-hand.L") - deform_early) > 0.05
    ), "Rigify's constraints carry the keyed FK controls to the deform bones"
    elbow = np.array(rig.matrix_world @ rig.pose.bones["forearm_fk.L"].head)
    target = add_empty("Target", played + 0.02 * (elbow - played) / np.linalg.norm(elbow - played))
    item = rig.ikd.constraints.add()
    item.name, item.bone, item.kind, item.frame = "Hand", "hand_fk.L", "LOCATION", CONTACT
    item.width, item.chain_length, item.target = 8.0, 2, target
    rig.ikd.live_preview = True
    scene.frame_set(CONTACT)
    assert np.linalg.norm(tip(rig, "hand_fk.L") - np.array(target.location)) > 0.005
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert item.status == "CONVERGED", item.message
    scene.frame_set(CONTACT)
    shown = tip(rig, "hand_fk.L")
    assert np.linalg.norm(shown - np.array(target.location)) <= 1e-4
    # The deform hand follows the dynamic control through Rigify's constraints.
    deform = np.array(rig.matrix_world @ rig.pose.bones["DEF-hand.L"].head)
    control = np.array(rig.matrix_world @ rig.pose.bones["hand_fk.L"].head)
    assert np.linalg.norm(deform - control) < 1e-4
    rig.ikd.live_preview = False
