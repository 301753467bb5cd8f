"""Tier 2: the angle limit and drag set on pose bones reach the simulation; a baked 10-bone
hair rig is the same wherever the armature stands (docs/physics.md, "Deep chains")."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from scripts.scenes import chain_scene

pytestmark = pytest.mark.blender

FRAMES = np.arange(24, 48, dtype=float)


def _baked(obj: bpy.types.Object, shift: float) -> np.ndarray:
    from ikd.operators.reading.kd_pose import kd_frames

    obj.location = (shift, 0.0, 0.0)
    bpy.context.view_layer.update()
    return np.concatenate(kd_frames(obj, FRAMES).values, axis=1)


@pytest.fixture
def hair(ikd):
    obj = chain_scene(2, 10, frames=60, key_every=10, frequency=3.0, damping=0.3)
    obj.ikd.auto_window = True
    return obj


def test_hair_drag_and_cone_make_the_bake_independent_of_where_the_rig_stands(hair) -> None:
    loose = {shift: _baked(hair, shift) for shift in (0.0, 0.001)}
    assert np.abs(loose[0.001] - loose[0.0]).max() > 0.1  # the loose rig amplifies roundoff
    for pb in hair.pose.bones[1:]:
        pb.ikd.drag = 20.0
        pb.ikd.angle_limit = 0.5
    at_origin = _baked(hair, 0.0)
    for shift in (0.001, 60.0):
        assert np.abs(_baked(hair, shift) - at_origin).max() < 1e-6


def test_the_settings_reach_the_rig(hair) -> None:
    from ikd.operators.reading.scene_data import build_rig

    tip = hair.pose.bones["Chain1.9"]
    tip.ikd.angle_limit = 0.4
    tip.ikd.drag = 7.0
    rig = build_rig(hair, None)
    index = rig.names.index("Chain1.9")
    assert rig.angle_limit[index] == pytest.approx(0.4)
    assert rig.drag[index] == pytest.approx(7.0)
    assert rig.drag[index - 1] == 0.0 and rig.angle_limit[index - 1] == 0.0
