"""Tier 2: nothing is lost under faults, interrupts and odd sequences (issue 17, items 1, 2 and
5; issue 16.6). Every operator is atomic: an exception, a persistent MemoryError or a
KeyboardInterrupt at any of its write points leaves the whole file (``file_state``) as it was;
an in-place bake survives a bone rename and keeps the static poses; a bake never replaces what
another object plays."""

from __future__ import annotations

import os
import tempfile

import bpy
import numpy as np
import pytest
from faults import faults
from file_state import differences, file_state, slot_keys

from scripts import rig_cases
from scripts.scenes import assign_action, punch_scene

pytestmark = pytest.mark.blender

TAIL_POSE = (0.98, 0.10, 0.10, 0.0)


def tail_rig():
    obj, _ = rig_cases.case_scene("plain", tail=True)
    obj.pose.bones[rig_cases.TAIL[1]].rotation_quaternion = TAIL_POSE
    bpy.context.view_layer.objects.active = obj
    return obj


def run(operator, **kwargs) -> set[str]:
    """The operator's result; an error it raised (Blender turns it into a RuntimeError in
    background mode) counts as cancelled."""
    try:
        return operator(**kwargs)
    except RuntimeError:
        return {"CANCELLED"}


def solve():
    return run(bpy.ops.ikd.solve)


def clear():
    return run(bpy.ops.ikd.clear)


def bake_new():
    return run(bpy.ops.ikd.bake)


def bake_in_place():
    return run(bpy.ops.ikd.bake, target="IN_PLACE")


def select_only(obj, names):
    for pb in obj.pose.bones:
        selected = pb.name in names
        if hasattr(pb, "select"):
            pb.select = selected
        else:
            pb.bone.select = selected


def test_an_in_place_bake_follows_a_renamed_bone(ikd):
    obj = tail_rig()
    action = obj.animation_data.action
    before = slot_keys(action, obj)
    dynamic = {pb.name: pb.ikd.dynamic for pb in obj.pose.bones}
    assert bake_in_place() == {"FINISHED"}
    obj.data.bones["Hand"].name = "Hand.renamed"
    obj.data.bones["Tail.0"].name = "Tail.first"
    assert clear() == {"FINISHED"}
    renamed = {
        (p.replace('["Hand"]', '["Hand.renamed"]'), i): v
        for (p, i), v in before.items()
        if '["Tail.0"]' not in p
    }
    assert slot_keys(action, obj) == renamed
    dynamic["Hand.renamed"] = dynamic.pop("Hand")
    dynamic["Tail.first"] = dynamic.pop("Tail.0")
    assert {pb.name: pb.ikd.dynamic for pb in obj.pose.bones} == dynamic
    assert sorted(a.name for a in bpy.data.actions) == [action.name]


def test_an_in_place_bake_and_clear_keep_the_static_pose_of_unkeyed_bones(ikd):
    obj = tail_rig()
    before = {name: tuple(obj.pose.bones[name].rotation_quaternion) for name in rig_cases.TAIL}
    assert before[rig_cases.TAIL[1]] == pytest.approx(TAIL_POSE)
    assert bake_in_place() == {"FINISHED"}
    bpy.context.scene.frame_set(20)
    assert clear() == {"FINISHED"}
    bpy.context.scene.frame_set(20)
    after = {name: tuple(obj.pose.bones[name].rotation_quaternion) for name in rig_cases.TAIL}
    assert after == before


def test_a_refused_in_place_rebake_keeps_groups_flags_and_modifiers(ikd):
    obj = tail_rig()
    assert bake_in_place() == {"FINISHED"}
    action = obj.animation_data.action
    curves = [fc for fc in slot_curves_list(action, obj) if '"Tail.' in fc.data_path]
    assert curves
    curves[0].lock = True
    curves[1].mute = True
    curves[2].hide = True
    curves[3].modifiers.new("NOISE").strength = 0.25
    for pb in obj.pose.bones:
        if pb.name in ("Forearm", "Hand", *rig_cases.TAIL):
            pb.ikd.dynamic = True
    select_only(obj, [])
    bpy.context.view_layer.update()  # the pose as the edited curves play it
    before = file_state()
    assert run(bpy.ops.ikd.bake, target="IN_PLACE", bones="SELECTED") == {"CANCELLED"}
    assert differences(before, file_state()) == []


def slot_curves_list(action, obj):
    from ikd.operators.curves import channels

    return list(channels.fcurve_collection(action, obj))


def _solved(obj):
    assert solve() == {"FINISHED"}


def _baked_in_place(obj):
    assert bake_in_place() == {"FINISHED"}


def _solved_then_baked(obj):
    assert solve() == {"FINISHED"}
    assert bake_in_place() == {"FINISHED"}


OPERATIONS = {
    "first solve": (None, solve),
    "re-solve": (_solved, solve),
    "new-action bake": (None, bake_new),
    "new-action re-bake": (lambda obj: bake_new(), bake_new),
    "in-place bake": (None, bake_in_place),
    "in-place re-bake": (_baked_in_place, bake_in_place),
    "clear a solve": (_solved, clear),
    "clear an in-place bake": (_solved_then_baked, clear),
}
FAULTS = {
    "exception": (RuntimeError, False),
    "persistent MemoryError": (MemoryError, True),
    "KeyboardInterrupt": (KeyboardInterrupt, False),
}


def _with_fault(operation, fail_at: int, error, persistent: bool) -> str:
    with faults(fail_at, error, persistent) as counter:
        try:
            result = operation()
        except BaseException as exc:  # an interrupt reaches the caller as it is
            if not isinstance(exc, error):
                raise
            result = {"CANCELLED"}
    assert counter.raised, "the fault was injected"
    return "CANCELLED" if result == {"CANCELLED"} else "FINISHED"


@pytest.mark.parametrize("fault", list(FAULTS))
@pytest.mark.parametrize("name", list(OPERATIONS))
def test_a_fault_at_any_write_point_leaves_the_file_as_it_was(ikd, name, fault):
    prepare, operation = OPERATIONS[name]
    error, persistent = FAULTS[fault]
    obj = tail_rig()
    if prepare is not None:
        prepare(obj)
    # Counted on one run, then the file saved before it opened again: the state compared is
    # the reopened one (a save keeps the animator's static pose, not what a bake left).
    points = _count_points(operation)
    before = file_state()
    assert points >= 2, points
    broken = []
    for fail_at in range(1, points + 1):
        outcome = _with_fault(operation, fail_at, error, persistent)
        changed = differences(before, file_state())
        if outcome != "CANCELLED" or changed:
            broken.append((fail_at, outcome, changed))
            break
    assert not broken, f"{name}, {fault} at write {broken[0][0]} of {points}: {broken[0]}"


def _count_points(operation) -> int:
    """The write calls the operation makes: counted on one run, then the file saved before it
    is opened again."""
    saved = os.path.join(tempfile.mkdtemp(prefix="ikd-atomic-"), "before.blend")
    bpy.ops.wm.save_as_mainfile(filepath=saved, copy=True)
    with faults() as counter:
        operation()
    calls = counter.calls
    bpy.ops.wm.open_mainfile(filepath=saved)
    return calls


def test_two_armatures_sharing_an_action_each_bake_their_own(ikd):
    first = punch_scene()
    second = first.copy()
    bpy.context.scene.collection.objects.link(second)
    second.name = "OtherRig"
    source = first.animation_data.action
    assert second.animation_data.action == source
    second.pose.bones["Hand"].ikd.frequency = 2.0
    bpy.context.view_layer.objects.active = first
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    mine = first.animation_data.action
    assert mine.name == f"{source.name}.{first.name}.KD"
    played = slot_keys(mine, first)
    bpy.context.view_layer.objects.active = second
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    theirs = second.animation_data.action
    assert theirs.name == f"{source.name}.{second.name}.KD"
    assert first.animation_data.action == mine and slot_keys(mine, first) == played
    assert theirs != mine


def test_one_armature_bakes_into_the_kd_action_and_others_do_not_replace_it(ikd):
    first = punch_scene()
    source = first.animation_data.action
    bpy.context.view_layer.objects.active = first
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    mine = first.animation_data.action
    assert mine.name == f"{source.name}.KD"
    played = slot_keys(mine, first)
    second = first.copy()
    bpy.context.scene.collection.objects.link(second)
    second.name = "OtherRig"
    assign_action(second, source)
    second.pose.bones["Hand"].ikd.frequency = 2.0
    bpy.context.view_layer.objects.active = second
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    assert second.animation_data.action.name == f"{source.name}.{second.name}.KD"
    assert first.animation_data.action == mine and slot_keys(mine, first) == played
    assert np.all([a.name != f"{source.name}.KD.001" for a in bpy.data.actions])


@pytest.mark.parametrize("fault", list(FAULTS))
def test_a_fault_in_a_re_solve_after_a_rename_leaves_the_file_as_it_was(ikd, fault):
    """The re-solve moves the kept original's curves to the new bone name first: a fault
    after that moves them back, in their place."""
    error, persistent = FAULTS[fault]
    tail_rig()
    assert solve() == {"FINISHED"}
    bpy.context.object.data.bones["UpperArm"].name = "UpperArm.renamed"
    before = file_state()
    assert _with_fault(solve, 1, error, persistent) == "CANCELLED"
    assert not differences(before, file_state())
    assert solve() == {"FINISHED"}
