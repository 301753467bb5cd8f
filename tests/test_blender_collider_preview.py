"""Tier 2: the live preview follows the colliders (IKD issue 21). An edit of a collider under
the preview (its keys, its placement, its display size, its parent, its constraints, the
collision collection's members) drops what depends on it: the shown pose equals a fresh
evaluation of the frame, and a frame change with nothing edited keeps the cache."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from collider_rig import CHAIN, carried_scene, swing_scene

from scripts.scenes import add_armature, add_empty

pytestmark = pytest.mark.blender

FRAME = 30


def shown(obj) -> np.ndarray:
    return np.array([tuple(obj.pose.bones[b].rotation_quaternion) for b in CHAIN])


def fresh(obj) -> np.ndarray:
    """A one-frame evaluation from scratch (it samples what Blender plays: shown again after)."""
    from ikd.operators.preview import bones as preview
    from ikd.operators.reading.kd_pose import kd_frames

    result = kd_frames(obj, np.array([float(FRAME)]))
    preview.refresh()
    return np.array([result.values[result.bones.index(b)][0] for b in CHAIN])


@pytest.fixture
def previewed(ikd):
    obj = swing_scene()
    ball = bpy.data.objects["Ball"]
    for frame, x in ((1, 0.0), (48, 0.05)):
        ball.location = (x, 0.45, 1.08)
        ball.keyframe_insert("location", frame=frame)
    obj.ikd.live_preview = True
    bpy.context.scene.frame_set(FRAME)
    before = shown(obj)
    np.testing.assert_allclose(before, fresh(obj), atol=1e-6)
    return obj, ball, before


def check(obj, before) -> None:
    """Shown at once (no frame change), equal to a fresh evaluation, and changed (teeth)."""
    bpy.context.view_layer.update()
    after = shown(obj)
    np.testing.assert_allclose(after, fresh(obj), atol=1e-6)
    assert np.abs(after - before).max() > 1e-3
    bpy.context.scene.frame_set(FRAME)
    np.testing.assert_allclose(shown(obj), after, atol=1e-6)


def test_a_collider_key_edit_shows_at_once(previewed):
    obj, ball, before = previewed
    from ikd.operators.curves import channels

    fc = channels.find_fcurve(ball.animation_data.action, ball, "location", 1)
    for point in fc.keyframe_points:  # y: the ball comes 8 cm closer to the chain
        for attr in ("co", "handle_left", "handle_right"):
            getattr(point, attr)[1] -= 0.08
    check(obj, before)


def test_a_collider_moved_or_resized_by_hand(previewed):
    obj, ball, before = previewed
    ball.animation_data_clear()
    bpy.context.view_layer.update()
    bpy.context.scene.frame_set(FRAME)
    before = shown(obj)
    ball.location.y -= 0.08
    check(obj, before)
    before = shown(obj)
    ball.empty_display_size = 0.2
    check(obj, before)


def test_a_collider_parented_or_constrained(previewed):
    obj, ball, before = previewed
    holder = add_empty("Holder", (0.0, -0.08, 0.0))
    ball.parent = holder
    check(obj, before)
    before = shown(obj)
    con = ball.constraints.new("COPY_LOCATION")
    con.target = holder
    con.use_offset = True
    check(obj, before)


def test_the_collection_members(previewed):
    obj, ball, before = previewed
    other = add_empty("Other", (0.0, 0.3, 1.0))
    other.empty_display_type = "SPHERE"
    other.empty_display_size = 0.1
    bpy.data.collections["Colliders"].objects.link(other)
    check(obj, before)
    before = shown(obj)
    bpy.data.collections["Colliders"].objects.unlink(other)
    check(obj, before)


def test_a_frame_change_keeps_the_cache(previewed):
    from ikd.operators.preview import bones as preview

    obj, ball, _ = previewed
    cache = preview._caches[obj.name]
    for frame in (10, 40, FRAME):
        bpy.context.scene.frame_set(frame)
        bpy.context.view_layer.update()
    assert preview._caches[obj.name] is cache


def test_an_unkeyed_body_posed_by_hand(previewed):
    obj, ball, before = previewed
    body = add_armature("Body", [("Spine", None, (0.0, 0.45, 0.8), (0.0, 0.45, 1.3))])
    body.data.bones["Spine"].head_radius = body.data.bones["Spine"].tail_radius = 0.05
    bpy.context.view_layer.objects.active = obj
    bpy.context.scene.frame_set(FRAME)  # adding an armature changed IKD settings: shown anew
    before = shown(obj)
    bpy.data.collections["Colliders"].objects.unlink(ball)
    bpy.data.collections["Colliders"].objects.link(body)
    check(obj, before)
    before = shown(obj)
    body.pose.bones["Spine"].location = (0.0, 0.0, 0.08)  # bone-space z: toward the chain
    check(obj, before)


def test_a_key_edit_of_the_carrier_chain_moves_its_collider_for_the_other(ikd):
    """(d) The ball rides on the dynamic Post chain: an edit of the Mast's keys moves where
    it is shown, so the hair's frames that meet it are computed again (equal to a fresh
    evaluation, and changed)."""
    from ikd.operators.curves import channels

    obj = carried_scene()
    obj.ikd.live_preview = True
    scene = bpy.context.scene
    scene.frame_set(FRAME)
    scene.frame_set(24)
    before = shown(obj)
    np.testing.assert_allclose(before, fresh_at(obj, 24), atol=1e-6)
    action = obj.animation_data.action
    fc = channels.find_fcurve(action, obj, 'pose.bones["Mast"].rotation_euler', 0)
    for point in fc.keyframe_points:  # the Mast turns 0.1 rad less: the ball comes lower
        for attr in ("co", "handle_left", "handle_right"):
            getattr(point, attr)[1] -= 0.1 if getattr(point, attr)[1] > 0.0 else 0.0
    fc.update()
    bpy.context.view_layer.update()
    after = shown(obj)
    np.testing.assert_allclose(after, fresh_at(obj, 24), atol=1e-6)
    assert np.abs(after - before).max() > 1e-3
    scene.frame_set(FRAME)
    np.testing.assert_allclose(shown(obj), fresh_at(obj, FRAME), atol=1e-6)


def fresh_at(obj, frame: int) -> np.ndarray:
    from ikd.operators.preview import bones as preview
    from ikd.operators.reading.kd_pose import kd_frames

    result = kd_frames(obj, np.array([float(frame)]))
    preview.refresh()
    return np.array([result.values[result.bones.index(b)][0] for b in CHAIN])
