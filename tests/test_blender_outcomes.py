"""Tier 2: what a solve tells the animator, and that it never writes keys worse than none."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from scripts.scenes import add_empty, punch_scene, world_tail

pytestmark = pytest.mark.blender

CONTACT = 12


def key_data(obj) -> dict:
    """Every key of the armature's action as exact bytes."""
    from ikd.operators.curves import channels

    out = {}
    for fc in channels.fcurve_collection(obj.animation_data.action, obj) or []:
        n = len(fc.keyframe_points)
        buf = np.empty(6 * n, np.float32)
        parts = []
        for attr in ("co", "handle_left", "handle_right"):
            fc.keyframe_points.foreach_get(attr, buf[: 2 * n])
            parts.append(buf[: 2 * n].tobytes())
        out[(fc.data_path, fc.array_index)] = tuple(parts)
    return out


@pytest.fixture
def punch(ikd):
    obj = punch_scene()
    bpy.context.scene.frame_set(CONTACT)
    bpy.context.view_layer.objects.active = obj
    return obj


def constrain(obj, **fields):
    item = obj.ikd.constraints.add()
    item.name = "contact"
    item.bone, item.frame, item.chain_length = "Hand", float(CONTACT), 2
    for name, value in fields.items():
        setattr(item, name, value)
    return item


@pytest.mark.parametrize("field", ["width", "width_after"])
def test_tiny_width_writes_nothing_and_says_why(punch, field):
    obj = punch
    before = key_data(obj)
    actions = {a.name for a in bpy.data.actions}
    constrain(obj, **{"width": 8.0, field: 0.001})
    with pytest.raises(RuntimeError, match="nothing was written"):
        bpy.ops.ikd.solve()
    assert key_data(obj) == before
    assert {a.name for a in bpy.data.actions} == actions
    assert obj.animation_data.action.ikd.original is None


def test_unreachable_message_reaches_item_summary_and_batch_report(punch):
    from ikd.operators.sides.armature import solve_armature

    from scripts import batch

    obj = punch
    shoulder = np.array(obj.matrix_world @ obj.data.bones["UpperArm"].head_local)
    far = add_empty("Far", shoulder + np.array([0.0, 0.67 + 0.30, 0.0]))
    item = constrain(obj, width=8.0, target=far)
    bpy.context.view_layer.objects.active = obj
    outcome = solve_armature(obj, bpy.context)
    assert item.status == "UNREACHABLE"
    assert "beyond the chain's reach" in item.message
    assert item.message in outcome.summary()
    assert outcome.status == "UNREACHABLE"
    reports, ok = batch.process(do_solve=True, do_bake=False)
    assert ok
    (armature,) = reports
    assert armature["constraints"][0]["message"] == item.message
    assert item.message in armature["solve"]["message"]
    assert item.message in armature["solve"]["summary"]


def test_status_follows_the_keys_as_blender_plays_them(punch):
    obj = punch
    keyed = world_tail(obj, "Hand")
    target = add_empty("Target", keyed + np.array([0.01, -0.01, -0.02]))
    item = constrain(obj, width=8.0, target=target)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert item.status == "CONVERGED"
    assert item.error <= obj.ikd.tolerance
    assert item.message == ""
    # A tolerance the re-read error cannot meet turns the same solve UNREACHABLE, with a reason.
    obj.ikd.tolerance = 1e-9
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert item.status == "UNREACHABLE"
    assert item.error > 1e-9
    assert item.message
