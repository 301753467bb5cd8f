"""Tier 2: every IKD operator is one undo step (Ctrl+Z gives the file back exactly, Ctrl+Shift+Z
the operator's result).

Headless Blender has a global (memfile) undo stack: ``bpy.ops.ed.undo_push`` stores a step,
``bpy.ops.ed.undo`` / ``redo`` move along it, and an operator called with ``undo=True`` (the
third positional argument of ``bpy.ops`` calls, as the UI calls it) pushes its own step.
One undo after the operator landing exactly on the state before it shows that the operator is
a single step.
"""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from refusal import file_state

from scripts.scenes import add_empty, punch_scene, world_tail

pytestmark = pytest.mark.blender

CONTACT = 12


def state() -> dict:
    """The file as the tests compare it: keys, bookkeeping, settings, results, constraints."""
    out = file_state()
    for obj in bpy.data.objects:
        if obj.type == "ARMATURE":
            out[("constraints", obj.name)] = [
                (c.name, c.bone, c.frame, c.kind) for c in obj.ikd.constraints
            ]
    return out


@pytest.fixture
def punch(ikd):
    obj = punch_scene()
    bpy.context.scene.frame_set(CONTACT)
    target = add_empty("Target", world_tail(obj, "Hand") + np.array([0.02, -0.01, -0.03]))
    item = obj.ikd.constraints.add()
    item.name = "contact"
    item.bone, item.frame, item.width, item.chain_length, item.target = (
        "Hand",
        float(CONTACT),
        8.0,
        2,
        target,
    )
    bpy.context.view_layer.objects.active = obj
    obj.data.bones.active = obj.data.bones["Forearm"]
    bpy.ops.ed.undo_push(message="set-up")
    return obj


def one_undo_step(operator, **kwargs) -> None:
    """Run ``operator`` as the UI does (with an undo step); one undo gives the state before it
    back exactly, one redo the state after it."""
    before = state()
    assert operator("EXEC_DEFAULT", True, **kwargs) == {"FINISHED"}
    after = state()
    assert after != before, "the operator must change something for the test to mean anything"
    assert bpy.ops.ed.undo() == {"FINISHED"}
    assert state() == before
    assert bpy.ops.ed.redo() == {"FINISHED"}
    assert state() == after


def active() -> bpy.types.Object:
    """The armature again: undo replaces every data-block, so old references are stale."""
    obj = bpy.data.objects["PunchRig"]
    bpy.context.view_layer.objects.active = obj
    return obj


def test_solve_is_one_undo_step(punch):
    one_undo_step(bpy.ops.ikd.solve)
    assert active().ikd.constraints[0].status == "CONVERGED"


def test_clear_is_one_undo_step(punch):
    assert bpy.ops.ikd.solve("EXEC_DEFAULT", True) == {"FINISHED"}
    active()
    one_undo_step(bpy.ops.ikd.clear)


@pytest.mark.parametrize("target", ["NEW", "IN_PLACE"])
def test_bake_is_one_undo_step(punch, target):
    one_undo_step(bpy.ops.ikd.bake, target=target)


def test_in_place_bake_over_a_solve_undoes_to_the_solve(punch):
    assert bpy.ops.ikd.solve("EXEC_DEFAULT", True) == {"FINISHED"}
    active()
    one_undo_step(bpy.ops.ikd.bake, target="IN_PLACE")


def test_constraint_add_and_remove_are_one_undo_step_each(punch):
    one_undo_step(bpy.ops.ikd.constraint_add)
    obj = active()
    obj.ikd.active_constraint_index = 0
    one_undo_step(bpy.ops.ikd.constraint_remove)


def test_apply_dynamics_is_one_undo_step(punch):
    obj = punch
    obj.pose.bones["Hand"].ikd.frequency = 1.5
    bpy.ops.ed.undo_push(message="looser hand")
    bpy.ops.object.mode_set(mode="POSE")
    bpy.ops.pose.select_all(action="SELECT")
    obj.data.bones.active = obj.data.bones["Hand"]
    one_undo_step(bpy.ops.ikd.apply_dynamics)
    assert [pb.ikd.frequency for pb in active().pose.bones] == [1.5, 1.5, 1.5]
