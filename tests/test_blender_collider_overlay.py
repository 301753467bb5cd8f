"""Tier 2: the overlay's colliders at the current frame (IKD issue 21, item 6): the ball and
the chain's capsules are outlined where Blender shows them, a cross marks the contact when the
keyed chain passes through the ball, and the batch draws into an offscreen buffer."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from collider_rig import CHAIN, RADIUS, swing_scene
from test_blender_ui import offscreen_draw, pixel_of, side_view

from scripts.scenes import start_gpu

pytestmark = pytest.mark.blender

CIRCLE = 2 * 32  # segment endpoints of one circle


def _overlay(obj):
    from ikd.operators.preview.collider_overlay import collider_overlay

    return collider_overlay(obj, bpy.context.scene)


def test_the_ball_and_the_capsules_are_outlined_where_they_are(ikd):
    obj = swing_scene()
    scene = bpy.context.scene
    scene.frame_set(24)
    geometry = _overlay(obj)
    ball = bpy.data.objects["Ball"]
    centre = np.array(ball.matrix_world.translation)
    outline = geometry.lines["colliders"]
    assert outline.shape == (3 * CIRCLE, 3)
    np.testing.assert_allclose(np.linalg.norm(outline - centre, axis=1), 0.12, atol=1e-6)
    capsules = geometry.lines["capsules"]
    assert capsules.shape == (len(CHAIN) * (2 * CIRCLE + 8), 3)
    head = np.array(obj.matrix_world @ obj.pose.bones[CHAIN[0]].head)
    first_ring = capsules[:CIRCLE]
    np.testing.assert_allclose(np.linalg.norm(first_ring - head, axis=1), RADIUS, atol=1e-6)
    # The keyed chain at frame 24 runs through the ball 8 cm off its centre: a contact at
    # the point of the chain nearest the centre.
    crosses = geometry.lines["touching"].reshape(-1, 6, 3).mean(axis=1)
    assert len(crosses) >= 1
    nearest = crosses[np.argmin(np.linalg.norm(crosses - centre, axis=1))]
    np.testing.assert_allclose(nearest, [0.0, 0.45, 1.0], atol=1e-4)
    # Moved by hand (no frame change), the ball is drawn where it now is; at frame 1 the
    # chain has swung away from it: no contact.
    ball.location.x += 0.5
    bpy.context.view_layer.update()
    moved = _overlay(obj).lines["colliders"]
    np.testing.assert_allclose(moved.mean(axis=0)[0], centre[0] + 0.5, atol=1e-6)
    ball.location.x -= 0.5
    scene.frame_set(1)
    assert _overlay(obj).lines["touching"].shape == (0, 3)


def test_without_colliders_only_the_capsules_are_drawn(ikd):
    obj = swing_scene(collide=False)
    geometry = _overlay(obj)
    assert geometry.lines["colliders"].shape == (0, 3)
    assert geometry.lines["touching"].shape == (0, 3)
    assert len(geometry.lines["capsules"]) > 0


def test_the_collider_overlay_draws_into_an_offscreen_buffer(ikd):
    from ikd.ui import overlay

    bpy.ops.wm.read_factory_settings(use_empty=True)
    start_gpu(bpy.context.scene)
    obj = swing_scene()
    bpy.context.scene.frame_set(24)
    geometry = _overlay(obj)
    view = side_view(np.concatenate(list(geometry.lines.values())))
    batch = overlay.make_collider_batch(geometry)
    image = offscreen_draw(lambda: overlay.draw_collider_batch(batch), view)
    drawn = image[..., 3] > 0
    rgb = image[..., :3].astype(int)
    assert ((rgb[..., 1] > rgb[..., 0] + 60) & drawn).sum() > 10, "the ball (green)"
    row, col = pixel_of(view, (0.0, 0.45, 1.0))
    around = rgb[max(row - 2, 0) : row + 3, max(col - 2, 0) : col + 3]
    assert ((around[..., 0] > 200) & (around[..., 1] < 100)).any(), "the contact's red cross"
    assert overlay.make_collider_batch(_overlay(swing_scene(collide=False))) is not None


def test_a_collider_on_a_dynamic_bone_is_drawn_where_the_simulation_meets_it(ikd):
    """With the preview on, the ball riding on the dynamic Post chain is drawn where its
    carrier is shown: where the simulation has it, not where the keys put it."""
    from collider_rig import carried_scene, kd_pose

    obj = carried_scene()
    scene = bpy.context.scene
    frame = 22
    scene.frame_set(frame)
    ghost = np.array(bpy.data.objects["Ball"].matrix_world.translation)
    sim, _ = kd_pose(obj, [float(frame)])
    used = sim.plan.contact.colliders
    centre = used.values[int(frame - used.first_frame), 0, 0:3]
    assert np.linalg.norm(centre - ghost) > 0.03  # teeth: 5 cm apart at this frame
    obj.ikd.live_preview = True
    scene.frame_set(frame)
    bpy.context.view_layer.update()
    outline = _overlay(obj).lines["colliders"]
    np.testing.assert_allclose(np.linalg.norm(outline - centre, axis=1), 0.12, atol=1e-5)
