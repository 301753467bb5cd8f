"""Tier 2: a dynamic bone without keys of its own (a passive bone) is baked on every Blender
version: its rotation curves are created in the baked action."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from scripts.scenes import punch_scene

pytestmark = pytest.mark.blender


def test_a_passive_bone_is_baked_into_new_curves(ikd):
    from ikd.operators.curves import channels

    rig = punch_scene()
    action = rig.animation_data.action
    curves = channels.fcurve_collection(action, rig)
    for fc in [fc for fc in curves if '"Hand"' in fc.data_path]:
        curves.remove(fc)
    bpy.context.view_layer.objects.active = rig
    assert bpy.ops.ikd.bake() == {"FINISHED"}
    baked = bpy.data.actions[action.name + ".KD"]
    hand = [
        channels.find_fcurve(baked, rig, 'pose.bones["Hand"].rotation_quaternion', i)
        for i in range(4)
    ]
    assert all(fc is not None for fc in hand)
    values = np.array([[fc.evaluate(f) for fc in hand] for f in range(0, 37, 6)])
    assert np.max(np.abs(values - values[0])) > 1e-3, "the passive hand swings"
    assert (
        channels.find_fcurve(action, rig, 'pose.bones["Hand"].rotation_quaternion', 0) is None
    ), "the source action is untouched"
