"""Tier 2: dynamic shape keys in real Blender on a procedural face (a smile keyed on, a head
turn that puffs the cheeks, a dynamic jaw bone), read back through Blender's evaluation."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from file_state import slot_keys

from scripts.face_scenes import (
    JAW_BONE_FRAME,
    SMILE_FRAME,
    add_pose_constraint,
    add_shape_constraint,
    face_scene,
    shape_values,
)

pytestmark = pytest.mark.blender

NAMES = ("Smile", "JawOpen", "CheekPuff")


@pytest.fixture
def face(ikd):
    obj, rig = face_scene()
    bpy.context.view_layer.objects.active = obj
    return obj, rig


def key_action(obj) -> bpy.types.Action:
    return obj.data.shape_keys.animation_data.action


def play(obj, action, frames) -> np.ndarray:
    """The shape key values Blender shows at ``frames`` with ``action`` assigned (the
    source action and the unkeyed values are put back afterwards)."""
    from scripts.scenes import assign_action

    key = obj.data.shape_keys
    source = key.animation_data.action
    static = {b.name: b.value for b in key.key_blocks}
    assign_action(key, action)
    try:
        return shape_values(obj, NAMES, frames)
    finally:
        assign_action(key, source)
        for name, value in static.items():
            key.key_blocks[name].value = value


def baked(obj, frames) -> np.ndarray:
    source = key_action(obj)
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    return play(obj, bpy.data.actions[source.name + ".KD"], frames)


def refused(**kwargs) -> str:
    try:
        result = bpy.ops.ikd.solve(**kwargs)
    except RuntimeError as exc:  # Blender raises operator ERROR reports in background mode
        return str(exc)
    raise AssertionError(f"the solve was not refused: {result}")


def test_the_expression_lags_its_keys(face):
    obj, _ = face
    frames = np.arange(0, 61)
    keyed = shape_values(obj, NAMES, frames)
    kd = baked(obj, frames)
    rising = (frames >= 11) & (frames <= 14)
    assert np.all(kd[rising, 0] < keyed[rising, 0] - 0.05), "the smile lags its keys"
    assert kd[18:30, 0].max() > 1.05, "and overshoots once they stop"
    np.testing.assert_allclose(kd[:20, 1], 0.2, atol=1e-6)  # the held jaw value stays put
    assert abs(kd[SMILE_FRAME, 0] - 1.0) > 0.05, "KD misses the key pose before the solve"


def test_a_shape_constraint_restores_the_keyed_value_in_the_baked_action(face):
    obj, _ = face
    add_shape_constraint(obj, "Smile", SMILE_FRAME, width=6.0)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    item = obj.ikd.constraints[0]
    assert item.status == "CONVERGED", item.message
    assert item.error < 1e-4
    kd = baked(obj, [SMILE_FRAME])
    assert abs(kd[0, 0] - 1.0) < 1e-4, "Blender plays the baked smile at its keyed value"


def test_a_target_value_and_two_keys_at_once(face):
    obj, _ = face
    add_shape_constraint(obj, "Smile", SMILE_FRAME, width=6.0)
    add_shape_constraint(obj, "JawOpen", 32, width=5.0, target=0.8)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert [c.status for c in obj.ikd.constraints] == ["CONVERGED", "CONVERGED"]
    kd = baked(obj, [SMILE_FRAME, 32])
    assert abs(kd[0, 0] - 1.0) < 1e-4
    assert abs(kd[1, 1] - 0.8) < 1e-4


def test_clear_restores_the_keys_bit_for_bit(face):
    obj, _ = face
    key = obj.data.shape_keys
    action = key_action(obj)
    before = slot_keys(action, key)
    add_shape_constraint(obj, "Smile", SMILE_FRAME, width=6.0)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert slot_keys(action, key) != before, "the solve writes corrected keys"
    assert action.ikd.original is not None
    obj.ikd.constraints[0].width = 9.0  # a re-solve starts from the animator's keys
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert obj.ikd.constraints[0].status == "CONVERGED"
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert slot_keys(action, key) == before
    assert action.ikd.original is None
    assert not any(a.name.endswith(".IKD_original") for a in bpy.data.actions)


def test_a_re_solve_replaces_the_correction(face):
    obj, _ = face
    key = obj.data.shape_keys
    item = add_shape_constraint(obj, "Smile", SMILE_FRAME, width=6.0)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    item.width = 9.0
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    resolved = slot_keys(key_action(obj), key)
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert slot_keys(key_action(obj), key) == resolved


def test_the_head_turn_puffs_the_cheeks(face):
    obj, _ = face
    frames = np.arange(0, 61)
    kd = baked(obj, frames)
    assert np.all(np.abs(kd[:22, 2]) < 1e-9), "no push before the head turns"
    assert np.abs(kd[22:50, 2]).max() > 0.05, "the turn's acceleration puffs the cheeks"
    obj.ikd.shape_keys["CheekPuff"].inertia_gain = 0.0
    still = baked(obj, frames)
    assert np.all(np.abs(still[:, 2]) < 1e-9)


def test_live_preview_is_history_free_equals_the_bake_and_leaves_nothing(face, tmp_path):
    obj, _ = face
    scene = bpy.context.scene
    key = obj.data.shape_keys
    action = key_action(obj)
    before = slot_keys(action, key)
    frames = [30, 5, 60, 18, 29, 30]
    expected = baked(obj, frames)
    obj.ikd.live_preview = True
    try:
        shown = shape_values(obj, NAMES, frames)
        played = shape_values(obj, NAMES, range(0, 31))[-1]
        np.testing.assert_array_equal(shown[0], played)  # jumped to 30 = played to 30
        np.testing.assert_array_equal(shown[0], shown[-1])
        np.testing.assert_allclose(shown, expected, atol=1e-6)  # the bake's float32 keys
        assert abs(shown[0, 2]) > 1e-3, "the preview shows the cheek puff"
        path = tmp_path / "face_preview.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
        assert key.key_blocks["CheekPuff"].value == shown[-1, 2], "shown again after saving"
    finally:
        obj.ikd.live_preview = False
    assert slot_keys(action, key) == before, "the preview never writes into the action"
    assert key.key_blocks["CheekPuff"].value == 0.0, "the unkeyed value is back"
    scene.frame_set(18)
    assert key.key_blocks["Smile"].value == 1.0, "the keyed values are back"
    bpy.ops.wm.open_mainfile(filepath=str(path))
    saved = bpy.data.objects["Face"].data.shape_keys.key_blocks["CheekPuff"].value
    assert saved == 0.0, "the saved file holds the animator's value, not the preview's"


def test_bad_input_is_refused_and_changes_nothing(face):
    obj, rig = face
    key = obj.data.shape_keys
    action = key_action(obj)
    before = slot_keys(action, key)
    item = add_shape_constraint(obj, "Frown", SMILE_FRAME)
    assert "not in 'Face'" in refused()
    item.shape_key = "Basis"
    assert "not dynamic" in refused()
    item.shape_key = "Smile"
    item.frame = 500.0
    assert "outside the action" in refused()
    item.frame = SMILE_FRAME
    item.kind = "LOCATION"
    assert "Shape Key constraints only" in refused()
    item.kind = "SHAPE"
    obj.ikd.shape_keys["CheekPuff"].inertia_bone = "Nose"
    assert "'Nose' is not in 'HeadRig'" in refused()
    obj.ikd.shape_keys["CheekPuff"].inertia_bone = "Jaw"
    assert "dynamic bone 'Jaw'" in refused()
    obj.ikd.shape_keys["CheekPuff"].inertia_bone = "Face"
    from ikd.operators.curves import channels

    smile = channels.find_fcurve(action, key, 'key_blocks["Smile"].value', 0)
    good = smile.keyframe_points[1].co[1]
    smile.keyframe_points[1].co[1] = float("nan")
    assert "NaN" in refused()
    smile.keyframe_points[1].co[1] = good
    before = slot_keys(action, key)
    assert action.ikd.original is None
    bpy.context.view_layer.objects.active = None
    with pytest.raises(RuntimeError, match="poll"):
        bpy.ops.ikd.solve()
    bpy.context.view_layer.objects.active = obj
    assert slot_keys(action, key) == before
    assert not any(a.name.endswith(".IKD_original") for a in bpy.data.actions)


def test_a_face_bone_works_through_the_bone_path(face):
    obj, rig = face
    bpy.context.view_layer.objects.active = rig
    scene = bpy.context.scene
    scene.frame_set(JAW_BONE_FRAME)
    keyed = np.array(rig.pose.bones["Jaw"].rotation_quaternion)
    add_pose_constraint(rig, "Jaw", JAW_BONE_FRAME, width=6.0)
    source = rig.animation_data.action
    assert bpy.ops.ikd.bake(action_name="Jaw.unsolved") == {"FINISHED"}
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    item = rig.ikd.constraints[0]
    assert item.status == "CONVERGED", item.message
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    from scripts.scenes import assign_action

    def jaw_at(action) -> np.ndarray:
        assign_action(rig, action)
        scene.frame_set(JAW_BONE_FRAME)
        return np.array(rig.pose.bones["Jaw"].rotation_quaternion)

    unsolved = jaw_at(bpy.data.actions["Jaw.unsolved"])
    solved = jaw_at(bpy.data.actions[source.name + ".KD"])
    assign_action(rig, source)
    assert rotation_angle(unsolved, keyed) > 0.02, "the dynamic jaw lags its key pose"
    assert rotation_angle(solved, keyed) < 2e-4, "solved, Blender plays the jaw at its key pose"


def rotation_angle(a: np.ndarray, b: np.ndarray) -> float:
    """The angle (radians) between two rotations given as quaternions."""
    from mathutils import Quaternion

    rel = Quaternion(b).conjugated() @ Quaternion(a)
    return 2.0 * float(np.arctan2(np.linalg.norm(rel[1:]), abs(rel[0])))


def test_the_preview_follows_setting_and_key_edits(face):
    from ikd.operators.curves import channels

    obj, _ = face
    scene = bpy.context.scene
    key = obj.data.shape_keys
    obj.ikd.live_preview = True
    try:
        scene.frame_set(14)
        first = key.key_blocks["Smile"].value
        obj.ikd.shape_keys["Smile"].frequency = 5.0
        scene.frame_set(14)
        stiffer = key.key_blocks["Smile"].value
        assert stiffer != first
        smile = channels.find_fcurve(key_action(obj), key, 'key_blocks["Smile"].value', 0)
        smile.keyframe_points[1].co[1] = 0.7
        smile.keyframe_points[1].handle_left[1] = 0.7
        smile.keyframe_points[1].handle_right[1] = 0.7
        bpy.context.view_layer.update()
        scene.frame_set(14)
        edited = key.key_blocks["Smile"].value
        assert edited != stiffer, "a key edit is shown at once"
        add_shape_constraint(obj, "Smile", SMILE_FRAME, width=6.0)
        assert bpy.ops.ikd.solve() == {"FINISHED"}
        scene.frame_set(SMILE_FRAME)
        assert abs(key.key_blocks["Smile"].value - 0.7) < 1e-4, "and the solved values"
    finally:
        obj.ikd.live_preview = False


def test_a_shape_key_without_keys_gets_a_correction_that_clear_removes(face):
    obj, _ = face
    key = obj.data.shape_keys
    action = key_action(obj)
    before = slot_keys(action, key)
    obj.ikd.shape_keys["CheekPuff"].inertia_gain = 0.0
    add_shape_constraint(obj, "CheekPuff", 30, width=6.0, target=0.5)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert obj.ikd.constraints[0].status == "CONVERGED"
    assert ('key_blocks["CheekPuff"].value', 0) in slot_keys(action, key)
    assert abs(baked(obj, [30])[0, 2] - 0.5) < 1e-4
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert slot_keys(action, key) == before


def test_keyed_shape_key_settings_tense_the_smile(face):
    from ikd.operators.curves import channels

    obj, _ = face
    frames = np.arange(0, 61)
    loose = baked(obj, frames)
    item = obj.ikd.shape_keys["Smile"]
    for frame, frequency in ((0, 2.0), (10, 2.0), (14, 8.0)):
        item.frequency = frequency
        obj.keyframe_insert("ikd.shape_keys[0].frequency", frame=frame)
    tensed = baked(obj, frames)
    np.testing.assert_allclose(tensed[:8, 0], loose[:8, 0], atol=1e-6)
    keyed = shape_values(obj, NAMES, frames)
    late = slice(30, 40)  # held at 1.0: the tense smile settles, the loose one still rings
    assert (
        np.abs(tensed[late, 0] - keyed[late, 0]).max()
        < 0.2 * np.abs(loose[late, 0] - keyed[late, 0]).max()
    )
    fc = channels.find_fcurve(obj.animation_data.action, obj, "ikd.shape_keys[0].frequency", 0)
    fc.keyframe_points[1].co[1] = -1.0
    names = {a.name for a in bpy.data.actions}
    with pytest.raises(RuntimeError, match="'Smile': the keyed frequency must stay above 0"):
        bpy.ops.ikd.bake()
    assert {a.name for a in bpy.data.actions} == names
