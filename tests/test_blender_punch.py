"""Tier 2: the extension in real Blender (bpy module) on a procedural punch armature."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from file_state import slot_keys

from scripts.scenes import add_empty, punch_scene, world_tail

pytestmark = pytest.mark.blender

CONTACT = 12


def add_constraint(
    obj, target=None, width=8.0, kind="LOCATION", bone="Hand", frame=CONTACT, chain=2
):
    item = obj.ikd.constraints.add()
    item.name = f"{bone} {kind}"
    item.bone, item.kind, item.frame, item.width, item.chain_length = (
        bone,
        kind,
        frame,
        width,
        chain,
    )
    item.target = target
    return item


@pytest.fixture
def punch(ikd):
    obj = punch_scene()
    scene = bpy.context.scene
    scene.frame_set(CONTACT)
    keyed = world_tail(obj, "Hand")
    target = add_empty("Target", keyed + np.array([0.02, -0.01, -0.03]))
    bpy.context.view_layer.objects.active = obj
    return obj, target, keyed


def baked_tail(obj, frame: int) -> np.ndarray:
    """Bake, assign the baked action, and read the hand tail at ``frame`` through Blender."""
    source = obj.animation_data.action
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    baked = bpy.data.actions[source.name + ".KD"]
    obj.animation_data.action = baked
    bpy.context.scene.frame_set(frame)
    tail = world_tail(obj, "Hand")
    obj.animation_data.action = source
    return tail


def test_solve_then_bake_hits_the_target(punch):
    obj, target, _ = punch
    add_constraint(obj, target)
    target_pos = np.array(target.location)
    unsolved = baked_tail(obj, CONTACT)
    assert np.linalg.norm(unsolved - target_pos) > 0.01, "the dynamics must be visible"
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    item = obj.ikd.constraints[0]
    assert item.status == "CONVERGED"
    assert item.error < 1e-4
    assert 1 <= item.iterations <= 10
    solved = baked_tail(obj, CONTACT)
    assert np.linalg.norm(solved - target_pos) < 1e-4


def test_clear_restores_every_key_bit_for_bit(punch):
    obj, target, _ = punch
    action = obj.animation_data.action
    before = slot_keys(action, obj)
    add_constraint(obj, target)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert slot_keys(action, obj) != before
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert slot_keys(action, obj) == before
    assert action.ikd.original is None
    assert not any(a.name.endswith(".IKD_original") for a in bpy.data.actions)


def test_resolving_replaces_the_previous_correction(punch):
    obj, target, _ = punch
    action = obj.animation_data.action
    item = add_constraint(obj, target, width=8.0)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    item.width = 12.0
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    twice = slot_keys(action, obj)
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert slot_keys(action, obj) == twice, "the width-8 correction must not pile up"
    assert np.linalg.norm(baked_tail(obj, CONTACT) - np.array(target.location)) < 1e-4


def test_animator_keys_stay_where_they_were(punch):
    obj, target, _ = punch
    action = obj.animation_data.action
    from ikd.operators.curves import channels

    frames_before = {
        (fc.data_path, fc.array_index): [k.co[0] for k in fc.keyframe_points]
        for fc in channels.fcurve_collection(action, obj)
    }
    add_constraint(obj, target)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    for fc in channels.fcurve_collection(action, obj):
        frames = [k.co[0] for k in fc.keyframe_points]
        old = frames_before.get((fc.data_path, fc.array_index), [])
        assert set(old) <= set(frames), "an animator key was moved or deleted"
        for frame in old:
            if not 4 <= frame <= 20:  # outside the bell every key keeps its value
                original = channels.find_fcurve(
                    action.ikd.original, obj, fc.data_path, fc.array_index
                )
                assert fc.evaluate(frame) == original.evaluate(frame)


def test_live_preview_is_history_free_and_equals_the_bake(punch):
    obj, target, _ = punch
    add_constraint(obj, target)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    scene = bpy.context.scene
    keyed = {}
    scene.frame_set(20)
    for pb in obj.pose.bones:
        keyed[pb.name] = tuple(pb.rotation_quaternion)
    obj.ikd.live_preview = True
    try:
        scene.frame_set(20)  # jump straight there
        jumped = {pb.name: tuple(pb.rotation_quaternion) for pb in obj.pose.bones}
        jumped_tail = world_tail(obj, "Hand")
        for frame in range(1, 21):  # play 1..20
            scene.frame_set(frame)
        played = {pb.name: tuple(pb.rotation_quaternion) for pb in obj.pose.bones}
        for frame in range(36, 19, -1):  # and backwards
            scene.frame_set(frame)
        backwards = {pb.name: tuple(pb.rotation_quaternion) for pb in obj.pose.bones}
        assert jumped == played == backwards
        assert jumped != keyed, "the preview must show the dynamics"
        source = obj.animation_data.action
        assert bpy.ops.ikd.bake() == {"FINISHED"}
        baked = bpy.data.actions[source.name + ".KD"]
        from ikd.operators.curves import channels

        for pb in obj.pose.bones:
            values = tuple(
                channels.find_fcurve(
                    baked, obj, pb.path_from_id("rotation_quaternion"), i
                ).evaluate(20)
                for i in range(4)
            )
            np.testing.assert_allclose(values, jumped[pb.name], atol=1e-7)
    finally:
        obj.ikd.live_preview = False
    scene.frame_set(20)
    assert {pb.name: tuple(pb.rotation_quaternion) for pb in obj.pose.bones} == keyed
    assert np.linalg.norm(world_tail(obj, "Hand") - jumped_tail) > 1e-4


def test_preview_never_writes_into_the_action(punch):
    obj, target, _ = punch
    action = obj.animation_data.action
    before = slot_keys(action, obj)
    obj.ikd.live_preview = True
    for frame in (3, 12, 30):
        bpy.context.scene.frame_set(frame)
    obj.ikd.live_preview = False
    assert slot_keys(action, obj) == before


def test_preview_follows_key_and_setting_edits(punch):
    obj, target, _ = punch
    scene = bpy.context.scene
    obj.ikd.live_preview = True
    try:
        scene.frame_set(CONTACT)
        first = tuple(obj.pose.bones["Hand"].rotation_quaternion)
        obj.pose.bones["Hand"].ikd.frequency = 2.0
        scene.frame_set(CONTACT)
        looser = tuple(obj.pose.bones["Hand"].rotation_quaternion)
        assert looser != first
        add_constraint(obj, target)
        assert bpy.ops.ikd.solve() == {"FINISHED"}
        scene.frame_set(CONTACT)
        solved = tuple(obj.pose.bones["Hand"].rotation_quaternion)
        assert solved != looser
    finally:
        obj.ikd.live_preview = False


def test_constraint_add_uses_active_bone_frame_and_selected_empty(punch):
    obj, target, _ = punch
    scene = bpy.context.scene
    scene.frame_set(10)
    obj.data.bones.active = obj.data.bones["Forearm"]
    target.select_set(True)
    obj.select_set(True)
    assert bpy.ops.ikd.constraint_add() == {"FINISHED"}
    item = obj.ikd.constraints[-1]
    assert (item.bone, item.frame, item.target) == ("Forearm", 10.0, target)
    assert bpy.ops.ikd.constraint_remove() == {"FINISHED"}
    assert len(obj.ikd.constraints) == 0


def operator_type(name: str):
    """The RNA type of the registered operator ``ikd.<name>`` (KeyError when there is none)."""
    return getattr(bpy.ops.ikd, name).get_rna_type()


def test_sidebar_panels_and_list_are_registered(punch):
    for name in (
        "IKD_PT_main",
        "IKD_PT_dynamics",
        "IKD_PT_solver",
        "IKD_PT_constraints",
        "IKD_UL_constraints",
    ):
        cls = getattr(bpy.types, name)
        if name.startswith("IKD_PT"):
            assert cls.bl_category == "IKD" and cls.bl_space_type == "VIEW_3D"
            assert cls.poll(bpy.context)
    for op in ("solve", "clear", "bake", "constraint_add", "constraint_remove", "apply_dynamics"):
        # hasattr(bpy.ops.ikd, op) is True for any name; the RNA type exists only if registered.
        assert operator_type(op).identifier == f"IKD_OT_{op}"
        assert getattr(bpy.types, f"IKD_OT_{op}").bl_idname == f"ikd.{op}"
    with pytest.raises(KeyError, match="IKD_OT_solvee"):
        operator_type("solvee")
    tooltip = punch[0].ikd.bl_rna.properties["window"].description
    assert "3 / (damping" in tooltip


def test_resolve_uses_edits_made_after_the_last_solve(punch):
    """A key edited on a channel IKD did not write is part of the next solve."""
    obj, _, _ = punch
    from ikd.operators.curves import channels

    item = add_constraint(obj, None, width=6.0, kind="POSE", bone="Forearm", chain=0)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    action = obj.animation_data.action
    fc = channels.find_fcurve(action, obj, 'pose.bones["UpperArm"].rotation_quaternion', 1)
    key = next(k for k in fc.keyframe_points if k.co[0] == 12)
    key.co[1] += 0.15
    key.handle_left[1] += 0.15
    key.handle_right[1] += 0.15
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert item.status == "CONVERGED"
    assert fc.keyframe_points[[k.co[0] for k in fc.keyframe_points].index(12)].co[1] == key.co[1]
    # The baked KD forearm meets its keyed rotation at the frame, with the edited upper arm.
    source = action
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    baked = bpy.data.actions[source.name + ".KD"]
    from mathutils import Quaternion

    def forearm(act) -> Quaternion:
        return Quaternion(
            [
                channels.find_fcurve(
                    act, obj, 'pose.bones["Forearm"].rotation_quaternion', i
                ).evaluate(CONTACT)
                for i in range(4)
            ]
        )

    keyed = forearm(source.ikd.original)
    assert keyed.rotation_difference(forearm(baked)).angle < 2e-4


def test_threaded_evaluation_of_an_action_is_bitwise_identical(punch):
    obj, _, _ = punch
    from ikd.operators.reading import kd_setup, scene_data

    trajectory = scene_data.read_trajectory(obj, obj.animation_data.action)
    assert trajectory.thread_safe
    sim = kd_setup.simulator(obj, trajectory)
    times = np.arange(0, 37) / trajectory.fps
    one = sim.evaluate(trajectory, times, workers=1)
    two = sim.evaluate(trajectory, times, workers=2)
    np.testing.assert_array_equal(one.local_rotation, two.local_rotation)
    np.testing.assert_array_equal(one.tail, two.tail)


def test_preview_cache_is_dropped_when_a_file_is_loaded(punch, tmp_path):
    obj, _, _ = punch
    from ikd.operators.preview import bones as preview

    obj.ikd.live_preview = True
    bpy.context.scene.frame_set(5)
    assert preview._caches
    path = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert not preview._caches
    bpy.data.objects["PunchRig"].ikd.live_preview = False


def test_each_chain_gets_its_own_window_from_its_dynamics(punch):
    obj, _, _ = punch
    from ikd.operators.reading.kd_setup import chain_windows

    obj.ikd.auto_window = True
    (chain,) = chain_windows(obj, bpy.context.scene)
    assert chain.top == "UpperArm" and chain.bones == 3
    assert chain.window_frames == int(chain.window_frames) > 0  # whole frames
    assert chain.substep_hz >= 48.0
    obj.pose.bones["Hand"].ikd.frequency = 1.0
    (looser,) = chain_windows(obj, bpy.context.scene)
    assert looser.window_frames > chain.window_frames
    obj.ikd.auto_window = False
    obj.ikd.window = 7
    (fixed,) = chain_windows(obj, bpy.context.scene)
    assert fixed.window_frames == pytest.approx(7.0)
