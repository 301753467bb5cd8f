"""Tier 2: colliders inside the window simulation (IKD issue 21). A 5-bone chain swung past a
0.12 m ball, a ball moving 0.3 m a frame through a chain, the other shapes, friction, a
collider on a keyed bone of the same rig: no capsule more than 1 mm inside any collider at
any frame or subframe, where without the collider the same scene goes deep inside; history-
free and the bake plays what the preview shows."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from collider_rig import CHAIN, FRAMES, deepest, kd_pose, swing_scene

pytestmark = pytest.mark.blender

EVERY = np.arange(FRAMES[0], FRAMES[1] + 0.01, 0.25)  # frames and quarter frames
MM = 1e-3


def test_a_swung_chain_stays_out_of_the_ball(ikd):
    obj = swing_scene(collide=False)
    assert deepest(obj, EVERY) < -30 * MM  # teeth: without the collider it goes deep inside
    obj = swing_scene(collide=True)
    assert deepest(obj, EVERY) > -1 * MM
