"""Tier 2: reading and writing keys in every rotation mode, and refusing bad input."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from ikd_addon.numerics.rotation_modes import ROTATION_MODES, data_path
from ikd_addon.numerics.rotations import quat_angle_between
from ikd_addon.solver.bells import Bell
from ikd_addon.solver.correction import BellTerm, Correction
from scripts.scenes import add_armature, aim_hand, empty_scene, punch_scene

pytestmark = pytest.mark.blender

FPS = 24.0


def keyed_two_bone(mode: str) -> bpy.types.Object:
    empty_scene()
    obj = add_armature(
        "Rig", [("Root", None, (0, 0, 0), (0, 0.5, 0)), ("Tip", "Root", (0, 0.5, 0), (0, 0.9, 0))]
    )
    rng = np.random.default_rng(3)
    for pb in obj.pose.bones:
        pb.rotation_mode = mode
        for frame in (0, 10, 20, 30):
            rv = rng.normal(scale=0.6, size=3)
            angle = float(np.linalg.norm(rv))
            axis = rv / angle
            from mathutils import Quaternion

            q = Quaternion(axis, angle)
            if mode == "QUATERNION":
                pb.rotation_quaternion = q
            elif mode == "AXIS_ANGLE":
                pb.rotation_axis_angle = (angle, *axis)
            else:
                pb.rotation_euler = q.to_euler(mode)
            pb.keyframe_insert(data_path(mode), frame=frame)
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 0, 30
    return obj


@pytest.mark.parametrize("mode", ROTATION_MODES)
def test_every_rotation_mode_round_trips(ikd, mode):
    from ikd.ikd_addon.keys.correction_keys import corrected_keys
    from ikd.operators.reading import scene_data
    from ikd.operators.writing import keys

    obj = keyed_two_bone(mode)
    action = obj.animation_data.action
    trajectory = scene_data.read_trajectory(obj, action)
    # Read: the numpy model agrees with Blender's own evaluation of the pose.
    frames = np.arange(0, 31, 1.0)
    direct = scene_data.read_trajectory(obj, action, use_blender=True).sample(frames / FPS)
    model = trajectory.sample(frames / FPS)
    assert np.max(quat_angle_between(model.rotation, direct.rotation)) < 1e-6
    # Correct and write.
    correction = Correction(
        [
            BellTerm(
                Bell(15 / FPS, 6 / FPS), (0, 1), np.array([[0.2, -0.1, 0.15], [-0.05, 0.3, 0.1]])
            )
        ]
    )
    keys.write_correction(action, obj, corrected_keys(trajectory, correction))
    # Re-read through Blender: the corrected values at every frame, the original elsewhere.
    reread = scene_data.read_trajectory(obj, action, use_blender=True).sample(frames / FPS)
    expected = correction.apply(trajectory).sample(frames / FPS)
    assert np.max(quat_angle_between(reread.rotation, expected.rotation)) < 1e-6
    outside = (frames <= 9) | (frames >= 21)
    assert np.max(quat_angle_between(reread.rotation[outside], model.rotation[outside])) < 1e-6
    # And the pose Blender shows is that rotation.
    scene = bpy.context.scene
    scene.frame_set(16)
    shown = np.array(obj.pose.bones["Tip"].matrix_basis.to_quaternion())
    assert quat_angle_between(shown, expected.rotation[16, 1]) < 1e-5


def snapshot(obj) -> dict:
    from ikd.operators.curves import channels

    action = obj.animation_data.action if obj.animation_data else None
    curves = channels.fcurve_collection(action, obj) if action else None
    state = {"actions": sorted(a.name for a in bpy.data.actions)}
    for fc in curves or []:
        state[(fc.data_path, fc.array_index)] = [
            repr(tuple(k.co) + tuple(k.handle_left) + tuple(k.handle_right))
            for k in fc.keyframe_points
        ]
    state["results"] = [(c.status, c.error) for c in obj.ikd.constraints]
    return state


@pytest.fixture
def punch(ikd):
    obj = punch_scene()
    item, target = aim_hand(obj, [0.02, 0.0, -0.02])
    return obj, item, target


def refused(obj, match: str, operator=None) -> None:
    before = snapshot(obj)
    operator = operator or bpy.ops.ikd.solve
    messages = []
    try:
        result = operator()
    except RuntimeError as exc:  # Blender raises operator ERROR reports in background mode
        messages.append(str(exc))
        result = {"CANCELLED"}
    assert result == {"CANCELLED"}
    assert any(match in m for m in messages), messages
    assert snapshot(obj) == before, "a refused operator must not change the file"


def test_no_active_armature(punch):
    obj, _, target = punch
    bpy.context.view_layer.objects.active = target
    with pytest.raises(RuntimeError, match="poll"):
        bpy.ops.ikd.solve()


def test_no_action(punch):
    obj, _, _ = punch
    obj.animation_data.action = None
    refused(obj, "no action")


def test_missing_bone(punch):
    obj, item, _ = punch
    item.bone = "Tentacle"
    refused(obj, "not in")


def test_deleted_target(punch):
    obj, item, target = punch
    bpy.context.scene.collection.objects.unlink(target)
    refused(obj, "deleted")


def test_zero_width_cannot_be_set(punch):
    obj, item, _ = punch
    item.width = 0.0
    assert item.width > 0.0, "the property clamps; the core refuses width <= 0 (test_solver)"
    item.width = -3.0
    assert item.width > 0.0


def test_frame_outside_the_action(punch):
    obj, item, _ = punch
    item.frame = 500.0
    refused(obj, "outside the action")


def test_nan_keys(punch):
    obj, _, _ = punch
    from ikd.operators.curves import channels

    fc = channels.find_fcurve(
        obj.animation_data.action, obj, 'pose.bones["Forearm"].rotation_quaternion', 1
    )
    fc.keyframe_points[2].co[1] = float("nan")
    refused(obj, "NaN")


def test_frequency_too_stiff_for_a_fixed_substep_rate(punch):
    obj, _, _ = punch
    obj.ikd.substep_hz = 240.0
    obj.pose.bones["Forearm"].ikd.frequency = 120.0
    refused(obj, "too stiff")


def test_bake_without_dynamic_bones(punch):
    obj, _, _ = punch
    for pb in obj.pose.bones:
        pb.ikd.dynamic = False
    refused(obj, "no dynamic bone", bpy.ops.ikd.bake)


def test_linked_action_is_refused(punch, tmp_path):
    obj, _, _ = punch
    library = tmp_path / "library.blend"
    action = obj.animation_data.action
    bpy.data.libraries.write(str(library), {action}, fake_user=True)
    with bpy.data.libraries.load(str(library), link=True) as (data_from, data_to):
        data_to.actions = [action.name]
    linked = data_to.actions[0]
    assert linked.library is not None
    obj.animation_data.action = linked
    slot = linked.slots[0] if hasattr(linked, "slots") and len(linked.slots) else None
    if slot is not None:
        obj.animation_data.action_slot = slot
    refused(obj, "linked")
    refused(obj, "linked", bpy.ops.ikd.clear)


def test_failed_write_leaves_keys_untouched(punch, monkeypatch):
    obj, _, _ = punch
    from ikd.operators.writing import keys

    before = snapshot(obj)
    calls = {"n": 0}
    real = keys.write_keys

    def flaky(fcurve, data):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("disk full")
        real(fcurve, data)

    monkeypatch.setattr(keys, "write_keys", flaky)
    with pytest.raises(RuntimeError):
        bpy.ops.ikd.solve()
    monkeypatch.setattr(keys, "write_keys", real)
    after = snapshot(obj)
    after["actions"] = [a for a in after["actions"] if not a.endswith(".IKD_original")]
    before["results"] = after["results"]
    assert after == before


def test_corrected_channel_with_modifiers_is_refused(punch):
    obj, _, _ = punch
    from ikd.operators.curves import channels

    fc = channels.find_fcurve(
        obj.animation_data.action, obj, 'pose.bones["Forearm"].rotation_quaternion', 0
    )
    fc.modifiers.new("NOISE")
    refused(obj, "modifiers")
