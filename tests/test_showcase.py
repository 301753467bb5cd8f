"""Tier 2: every showcase scene of ``make demo`` builds at a small size, converges, and its
baked motion meets each LOCATION target as Blender plays it."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from scripts.scenes import assign_action, world_tail

pytestmark = [pytest.mark.blender, pytest.mark.realdata]

SCENE_NAMES = ("punch_widths", "hat", "control_panel", "ymca_c", "grasp", "robot_punch")


def test_the_demo_lists_every_scene():
    from scripts.showcase import SCENES

    assert tuple(SCENES) == SCENE_NAMES


@pytest.mark.parametrize("name", SCENE_NAMES)
def test_scene_builds_and_converges(ikd, name):
    from scripts.showcase import SCENES
    from scripts.showcase.common import solve_shot

    shot = SCENES[name](small=True)
    result = solve_shot(shot)
    assert result.constraints == sum(len(o.ikd.constraints) for o in shot.armatures) > 0
    assert result.converged, [
        (c.name, c.status, c.message) for o in shot.armatures for c in o.ikd.constraints
    ]
    # The dynamics matter here: without IKD every scene misses by at least a centimetre
    # (or a degree, or a centimetre per second).
    assert min(result.initial.values()) > 0.01
    scene = bpy.context.scene
    for obj in shot.armatures:
        tolerance = obj.ikd.tolerance
        for item in obj.ikd.constraints:
            assert item.status == "CONVERGED" and item.error <= tolerance * 10.0
            if item.kind != "LOCATION" or item.target is None:
                continue
            source = obj.animation_data.action
            assign_action(obj, bpy.data.actions[result.baked[obj.name]])
            scene.frame_set(int(item.frame))
            miss = np.linalg.norm(
                world_tail(obj, item.bone) - np.array(item.target.matrix_world.translation)
            )
            assign_action(obj, source)
            assert miss <= tolerance * 1.01, f"{item.name}: baked miss {miss:.2e} m"


def test_ymca_rig_comes_from_rigify(ikd):
    """The C is held on a rig Rigify generated: its deform bones follow the FK controls."""
    from scripts.showcase import ymca_c

    shot = ymca_c.build(small=True)
    (rig,) = shot.armatures
    assert "rig_id" in rig.data, "Rigify marks the rigs it generates with a rig_id"
    deform = rig.pose.bones["DEF-upper_arm.L"]
    assert any(c.type == "COPY_TRANSFORMS" for c in deform.constraints)
    scene = bpy.context.scene
    scene.frame_set(0)
    down = np.array(rig.matrix_world @ deform.tail)
    scene.frame_set(ymca_c.HOLD)
    bpy.context.view_layer.update()
    assert np.linalg.norm(np.array(rig.matrix_world @ deform.tail) - down) > 0.05
