"""Tier 2: a preview that keeps up with editing. A key edit marks only the frames it can
reach (from the key before the edit to the key after it, plus the window); the visible frame
is computed first, the rest by timer batches sized from their measured cost, and no frame ever
shows stale."""

from __future__ import annotations

import bpy
import numpy as np
import pytest

from scripts.scenes import chain_scene

pytestmark = pytest.mark.blender

KEY_EVERY = 10
EDITED_KEY = 5  # the key at frame 50


@pytest.fixture
def edited(ikd):
    obj = chain_scene(2, 3, frames=120, key_every=KEY_EVERY)
    bpy.context.view_layer.objects.active = obj
    scene = bpy.context.scene
    obj.ikd.live_preview = True
    scene.frame_set(54)
    from ikd.operators.curves import channels

    fc = channels.find_fcurve(
        obj.animation_data.action, obj, channels.bone_path("Chain0.1", "rotation_euler"), 0
    )
    point = fc.keyframe_points[EDITED_KEY]
    assert point.co[0] == EDITED_KEY * KEY_EVERY
    for attr in ("co", "handle_left", "handle_right"):
        getattr(point, attr)[1] += 0.3
    bpy.context.view_layer.update()
    return obj


def shown(obj) -> np.ndarray:
    return np.array([tuple(pb.rotation_euler) for pb in obj.pose.bones if pb.ikd.dynamic])


def baked(obj, frames) -> np.ndarray:
    from ikd.operators.reading.kd_pose import kd_frames

    return np.stack(kd_frames(obj, np.array(frames, float)).values, axis=1)


def test_an_edit_marks_only_the_frames_it_reaches(edited):
    from ikd.operators.preview import bones as preview

    cache = preview._caches[edited.name]
    window = edited.ikd.window
    frames = np.arange(cache.frame_start, cache.frame_end + 1)
    expected = (frames >= 40) & (frames <= 60 + window)
    expected[frames == 54] = False  # the visible frame is already computed
    assert list(frames[cache.dirty]) == list(frames[expected])


def test_the_visible_frame_shows_the_edit_at_once(edited):
    np.testing.assert_allclose(shown(edited), baked(edited, [54])[0], atol=1e-6)


def test_no_frame_is_ever_stale(edited):
    scene = bpy.context.scene
    after = baked(edited, range(scene.frame_start, scene.frame_end + 1))
    for frame in (40, 61, 30, 67, 45, 119, 0):
        scene.frame_set(frame)
        np.testing.assert_allclose(shown(edited), after[frame - scene.frame_start], atol=1e-6)


def refilled(obj, cost) -> int:
    """Timer steps until no frame is dirty, from the batch costs ``cost`` (seconds per size)."""
    from ikd.ikd_addon.motion.refill_batches import RefillCost
    from ikd.operators.preview import bones as preview

    preview._caches[obj.name].refill_cost = RefillCost(dict(cost))
    steps = 0
    while preview.refill_step() is not None:
        steps += 1
    assert not preview._caches[obj.name].dirty.any()
    return steps


def same_as_a_rebuild(obj) -> None:
    from ikd.operators.preview import bones as preview

    cache = preview._caches[obj.name]
    preview.invalidate(obj.name)
    bpy.context.scene.frame_set(54)
    fresh = preview._caches[obj.name]
    for a, b in zip(cache.frames.values, fresh.frames.values, strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_refill_is_one_batch_when_it_fits_and_gives_the_full_rebuild_bit_for_bit(edited):
    # 45 ms a batch plus 5 ms a frame: the 28 dirty frames fit the budget at once.
    assert refilled(edited, {1: 0.05, 120: 0.045 + 120 * 0.005}) == 1
    same_as_a_rebuild(edited)


def test_a_refill_too_dear_for_the_budget_runs_in_batches_that_fit(edited):
    from ikd.operators.preview import engine

    # 60 ms a batch plus 40 ms a frame: 11 frames fit half a second, so 28 take three batches.
    assert engine.REFILL_BUDGET_S == 0.5
    assert refilled(edited, {1: 0.1, 120: 0.06 + 120 * 0.04}) == 3
    same_as_a_rebuild(edited)
