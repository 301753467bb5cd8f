"""Tier 2: key bookkeeping follows the data. Renamed bones, two armatures on one action (own
slots, or one shared slot), and edits made after a solve: Clear always gives back exactly
the keys the animator made, edits included."""

from __future__ import annotations

import bpy
import pytest
from file_state import action_keys, file_state, slot_keys

from scripts import rig_cases
from scripts.scenes import add_empty, assign_action

pytestmark = pytest.mark.blender

HAS_SLOTS = "slots" in bpy.types.Action.bl_rna.properties


def armature_keys(obj) -> dict:
    """The keys of the armature's own slot, by channel."""
    return slot_keys(obj.animation_data.action, obj)


def renamed(keys: dict, old: str, new: str) -> dict:
    return {(p.replace(f'["{old}"]', f'["{new}"]'), i): v for (p, i), v in keys.items()}


@pytest.fixture
def arm(ikd):
    obj, target = rig_cases.case_scene("driver")
    return obj


@pytest.mark.parametrize("resolve", [False, True])
def test_a_renamed_corrected_bone_gets_its_keys_back(arm, resolve):
    obj = arm
    before = armature_keys(obj)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    obj.data.bones["Forearm"].name = "Elbow"
    if resolve:
        assert bpy.ops.ikd.solve() == {"FINISHED"}
        assert obj.ikd.constraints[0].status == "CONVERGED"
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert armature_keys(obj) == renamed(before, "Forearm", "Elbow")
    assert obj.animation_data.action.ikd.original is None


def test_a_corrected_bone_gone_without_trace_is_refused(arm):
    obj = arm
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    bpy.ops.object.mode_set(mode="EDIT")
    bone = obj.data.edit_bones["Forearm"]
    bone.name = "Elbow"
    bone.tail.z += 0.05  # renamed and moved: nothing stands where it stood
    bpy.ops.object.mode_set(mode="OBJECT")
    before = file_state()
    with pytest.raises(RuntimeError, match="Bone 'Forearm', whose keys IKD corrected"):
        bpy.ops.ikd.clear()
    assert file_state() == before


def test_resolving_keeps_the_animators_edits_and_clear_gives_them_back(arm):
    from ikd.operators.curves import channels

    obj = arm
    action = obj.animation_data.action
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    path = channels.bone_path("Forearm", "rotation_quaternion")
    fc = channels.find_fcurve(action, obj, path, 1)
    last = fc.keyframe_points[len(fc.keyframe_points) - 1]
    assert last.co[0] == 36  # far outside the bell
    for attr in ("co", "handle_left", "handle_right"):
        getattr(last, attr)[1] += 0.2
    value = last.co[1]
    edited = armature_keys(obj)
    obj.ikd.constraints[0].width = 10.0
    bpy.ops.ikd.solve()
    fc = channels.find_fcurve(action, obj, path, 1)
    assert fc.keyframe_points[len(fc.keyframe_points) - 1].co[1] == value
    assert obj.ikd.constraints[0].status == "CONVERGED"
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    after = armature_keys(obj)
    assert after[(path, 1)] == edited[(path, 1)], "the edited channel is the animator's now"
    untouched = [k for k in edited if k[0].startswith('pose.bones["UpperArm"]')]
    assert untouched and all(after[k] == edited[k] for k in untouched)


def second_armature(obj, own_slot: bool):
    """A copy of ``obj`` on the same action: in a slot of its own, or in ``obj``'s slot."""
    from ikd.operators.curves import channels

    other = obj.copy()
    other.data = obj.data.copy()
    other.name = "ArmRig.B"
    other.location.x += 1.0
    bpy.context.scene.collection.objects.link(other)
    action = obj.animation_data.action
    other.animation_data.action = action
    if own_slot:
        slot = action.slots.new(id_type="OBJECT", name=other.name)
        other.animation_data.action_slot = slot
        source = channels.fcurve_collection(action, obj)
        target = channels.fcurve_collection(action, other, create=True)
        from ikd.operators.curves.fcurve_io import read_keys, write_keys

        for fc in source:
            write_keys(target.new(fc.data_path, index=fc.array_index), read_keys(fc))
    else:
        assign_action(other, action)
    # B stands 1 m aside: its target stands aside with it, so both solves are alike.
    for item in other.ikd.constraints:
        target = obj.ikd.constraints[0].target
        item.target = add_empty(target.name + ".B", target.location + other.location - obj.location)
    return other


@pytest.mark.skipif(not HAS_SLOTS, reason="action slots exist from Blender 4.4 on")
def test_two_armatures_in_their_own_slots_clear_independently(arm):
    a = arm
    b = second_armature(a, own_slot=True)
    a_before, b_before = armature_keys(a), armature_keys(b)
    for obj in (a, b):
        bpy.context.view_layer.objects.active = obj
        assert bpy.ops.ikd.solve() == {"FINISHED"}
        assert obj.ikd.constraints[0].status == "CONVERGED", obj.ikd.constraints[0].message
    b_solved = armature_keys(b)
    bpy.context.view_layer.objects.active = a
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert armature_keys(a) == a_before
    assert armature_keys(b) == b_solved, "B keeps its correction"
    assert a.animation_data.action.ikd.original is not None, "B's originals are still kept"
    bpy.context.view_layer.objects.active = b
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert armature_keys(b) == b_before
    assert a.animation_data.action.ikd.original is None


def test_two_armatures_on_one_slot_are_refused(arm):
    a = arm
    b = second_armature(a, own_slot=False)
    before = file_state()
    keys = action_keys(a.animation_data.action)
    for obj in (a, b):
        bpy.context.view_layer.objects.active = obj
        with pytest.raises(RuntimeError, match="plays the same action"):
            bpy.ops.ikd.solve()
    assert file_state() == before
    assert action_keys(a.animation_data.action) == keys
