"""Tier 2: the one preview engine, through both of its adapters (dynamic bones and dynamic
shape keys): what every kind of previewed channel must do alike."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import bpy
import numpy as np
import pytest

from scripts.face_scenes import face_scene
from scripts.scenes import chain_scene

pytestmark = pytest.mark.blender


@dataclass
class Previewed:
    obj: bpy.types.Object
    shown: Callable[[], np.ndarray]  # what the viewport shows now
    kd: Callable[[list[float]], np.ndarray]  # a fresh evaluation at frames (what a bake writes)
    edit: Callable[[], None]  # an animator's key edit
    atol: float


def _bones() -> Previewed:
    from ikd.operators.curves import channels
    from ikd.operators.reading.kd_pose import kd_frames

    obj = chain_scene(2, 3, frames=60, key_every=10)
    bpy.context.view_layer.objects.active = obj

    def shown() -> np.ndarray:
        return np.array([tuple(pb.rotation_euler) for pb in obj.pose.bones if pb.ikd.dynamic])

    def kd(frames) -> np.ndarray:
        return np.stack(kd_frames(obj, np.array(frames, float)).values, axis=1)

    def edit() -> None:
        path = channels.bone_path("Chain0.1", "rotation_euler")
        fc = channels.find_fcurve(obj.animation_data.action, obj, path, 0)
        point = fc.keyframe_points[3]
        for attr in ("co", "handle_left", "handle_right"):
            getattr(point, attr)[1] += 0.3
        bpy.context.view_layer.update()

    return Previewed(obj, shown, lambda f: kd(f), edit, 1e-6)


def _shapes() -> Previewed:
    from ikd.operators.reading.shape_kd import shape_kd_frames

    obj, _ = face_scene()
    bpy.context.view_layer.objects.active = obj
    names = [item.name for item in obj.ikd.shape_keys if item.dynamic]

    def shown() -> np.ndarray:
        blocks = obj.data.shape_keys.key_blocks
        return np.array([blocks[n].value for n in names])

    def kd(frames) -> np.ndarray:
        result = shape_kd_frames(obj, np.array(frames, float))
        return result.values[:, [result.names.index(n) for n in names]]

    def edit() -> None:
        action = obj.data.shape_keys.animation_data.action
        from ikd.operators.curves import channels

        curves = channels.fcurve_collection(action, obj.data.shape_keys)
        fc = next(c for c in curves if "Smile" in c.data_path)
        point = fc.keyframe_points[1]
        for attr in ("co", "handle_left", "handle_right"):
            getattr(point, attr)[1] -= 0.4
        bpy.context.view_layer.update()

    # Key block values are float32.
    return Previewed(obj, shown, kd, edit, 1e-6)


@pytest.fixture(params=["bones", "shapes"])
def previewed(request, ikd) -> Previewed:
    made = _bones() if request.param == "bones" else _shapes()
    made.obj.ikd.live_preview = True
    yield made
    made.obj.ikd.live_preview = False


def _visit(frame: float) -> None:
    whole = int(np.floor(frame))
    bpy.context.scene.frame_set(whole, subframe=float(frame - whole))


def test_any_frame_reached_any_way_shows_its_kd_values(previewed):
    frames = [30, 5, 48, 18, 29, 30]
    expected = previewed.kd(frames)
    for frame, want in zip(frames, expected, strict=True):
        _visit(frame)
        np.testing.assert_allclose(previewed.shown(), want, atol=previewed.atol)


def test_a_subframe_shows_the_one_frame_evaluation_at_that_time(previewed):
    for frame in (12.5, 30.25, 7.75):
        _visit(frame)
        np.testing.assert_allclose(previewed.shown(), previewed.kd([frame])[0], atol=1e-6)
    _visit(12)
    whole = previewed.shown()
    _visit(12.5)
    assert np.max(np.abs(previewed.shown() - whole)) > 1e-5, "a subframe is not its frame"


def test_no_frame_is_stale_after_a_key_edit(previewed):
    _visit(24)
    before = previewed.kd(range(0, 60))
    previewed.edit()
    after = previewed.kd(range(0, 60))
    change = np.abs(after - before).reshape(len(after), -1).max(axis=1)
    changed = np.flatnonzero(change > 1e-4)
    assert changed.size > 3, "the edit must change several frames for this test to bite"
    for frame in [*changed[::-1], 0, 59, 24]:
        _visit(float(frame))
        np.testing.assert_allclose(previewed.shown(), after[frame], atol=previewed.atol)


def test_sampling_what_blender_plays_holds_every_preview(previewed):
    from ikd.operators.preview import engine

    previewed.obj.ikd.live_preview = False
    _visit(20)
    keyed = previewed.shown()
    previewed.obj.ikd.live_preview = True
    _visit(20)
    assert np.max(np.abs(previewed.shown() - keyed)) > 1e-4, "KD differs from the keys here"
    with engine.visiting_frames(bpy.context.scene):
        _visit(3)
        _visit(20)
        np.testing.assert_allclose(previewed.shown(), keyed, atol=1e-7)
    assert bpy.context.scene.frame_current == 20
    engine.refresh()
    np.testing.assert_allclose(previewed.shown(), previewed.kd([20])[0], atol=previewed.atol)


def test_a_failed_save_leaves_the_preview_running(previewed, tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where the save wants a folder")
    with pytest.raises(RuntimeError):
        bpy.ops.wm.save_as_mainfile(filepath=str(blocker / "shot.blend"), copy=True)
    for frame in (33, 9):
        _visit(frame)
        np.testing.assert_allclose(previewed.shown(), previewed.kd([frame])[0], atol=previewed.atol)


def test_a_rotation_mode_change_is_shown_at_once(ikd):
    made = _bones()
    obj = made.obj
    obj.ikd.live_preview = True
    try:
        _visit(20)
        pb = obj.pose.bones["Chain1.2"]
        pb.rotation_mode = "ZYX"
        bpy.context.view_layer.update()
        _visit(21)
        from ikd.operators.reading.kd_pose import kd_frames

        fresh = kd_frames(obj, np.array([21.0]))
        index = fresh.bones.index("Chain1.2")
        assert fresh.modes[index] == "ZYX"
        np.testing.assert_allclose(tuple(pb.rotation_euler), fresh.values[index][0], atol=1e-6)
    finally:
        obj.ikd.live_preview = False


def test_a_new_parent_is_shown_at_once(ikd):
    from ikd.operators.reading.kd_pose import kd_frames

    made = _bones()
    obj = made.obj
    obj.ikd.live_preview = True
    try:
        _visit(20)
        before = made.shown()
        bpy.ops.object.mode_set(mode="EDIT")
        edit = obj.data.edit_bones
        edit["Chain0.2"].use_connect = False
        edit["Chain0.2"].parent = edit["Chain1.0"]
        bpy.ops.object.mode_set(mode="POSE")
        _visit(20)
        fresh = np.stack(kd_frames(obj, np.array([20.0])).values, axis=1)[0]
        assert np.max(np.abs(fresh - before)) > 1e-4, "the new parent changes the dynamics"
        np.testing.assert_allclose(made.shown(), fresh, atol=1e-6)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        obj.ikd.live_preview = False
