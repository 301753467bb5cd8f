"""Tier 2: the viewport overlay and the timeline drawing (into a GPUOffScreen), their handlers,
the marker a constraint follows, jump to frame, and the error history in the sidebar."""

from __future__ import annotations

import json

import bpy
import numpy as np
import pytest

from scripts.scenes import add_empty, punch_scene, start_gpu, world_tail

pytestmark = pytest.mark.blender

SIZE = 96


@pytest.fixture(scope="module")
def gpu_ready(ikd):
    """A fresh file with a GPU context to draw into offscreen buffers."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    start_gpu(bpy.context.scene)
    return ikd


@pytest.fixture
def solved(ikd):
    obj = punch_scene(frequency=3.0, damping=0.4, window=10)
    scene = bpy.context.scene
    scene.frame_set(12)
    target = add_empty("Target", world_tail(obj, "Hand") + np.array([0.0, -0.02, -0.04]))
    item = obj.ikd.constraints.add()
    item.name, item.bone, item.frame, item.width, item.chain_length, item.target = (
        "hit",
        "Hand",
        12.0,
        8.0,
        2,
        target,
    )
    bpy.context.view_layer.objects.active = obj
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    return obj, target


def side_view(points: np.ndarray):
    """A view matrix putting the y-z extent of ``points`` into clip space (x, y)."""
    from mathutils import Matrix

    centre = (points.min(axis=0) + points.max(axis=0)) / 2.0
    half = float(np.max(np.ptp(points, axis=0)[1:])) / 2.0 * 1.2
    return Matrix(
        (
            (0.0, 1.0 / half, 0.0, -centre[1] / half),
            (0.0, 0.0, 1.0 / half, -centre[2] / half),
            (0.0, 0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0, 1.0),
        )
    )


def offscreen_draw(draw, view) -> np.ndarray:
    import gpu
    from mathutils import Matrix

    offscreen = gpu.types.GPUOffScreen(SIZE, SIZE)
    try:
        with offscreen.bind():
            framebuffer = gpu.state.active_framebuffer_get()
            framebuffer.clear(color=(0.0, 0.0, 0.0, 0.0))
            with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
                gpu.matrix.load_matrix(view)
                gpu.matrix.load_projection_matrix(Matrix.Identity(4))
                draw()
            pixels = framebuffer.read_color(0, 0, SIZE, SIZE, 4, 0, "UBYTE")
            pixels.dimensions = SIZE * SIZE * 4
            return np.array(pixels, np.uint8).reshape(SIZE, SIZE, 4)
    finally:
        offscreen.free()


def pixel_of(view, point) -> tuple[int, int]:
    from mathutils import Vector

    clip = view @ Vector((*point, 1.0))
    return (int((clip.y + 1.0) / 2.0 * SIZE), int((clip.x + 1.0) / 2.0 * SIZE))


def test_overlay_geometry_of_a_solved_punch(solved):
    from ikd.operators.preview.overlay_data import overlay_geometry

    obj, target = solved
    geometry = overlay_geometry(obj, bpy.context.scene)
    frames = bpy.context.scene.frame_end - bpy.context.scene.frame_start + 1
    for path in ("kinematic", "before", "after"):
        assert geometry.lines[path].shape == (2 * (frames - 1), 3)
    assert not np.allclose(geometry.lines["before"], geometry.lines["after"])
    np.testing.assert_allclose(geometry.points["target"], [target.matrix_world.translation])
    # The solved path meets the target at the constraint frame.
    np.testing.assert_allclose(
        geometry.points["contact"][0], target.matrix_world.translation, atol=2e-4
    )
    # The keyed path is Blender's own: the hand tail at frame 12 as Blender evaluates it.
    scene = bpy.context.scene
    scene.frame_set(12)
    keyed = geometry.lines["kinematic"][2 * (12 - scene.frame_start)]
    source = obj.animation_data.action
    obj.animation_data.action = source.ikd.original
    from scripts.scenes import assign_action

    assign_action(obj, source.ikd.original)
    scene.frame_set(12)
    np.testing.assert_allclose(keyed, world_tail(obj, "Hand"), atol=1e-5)
    assign_action(obj, source)


def test_overlay_draws_into_an_offscreen_buffer(gpu_ready, solved):
    from ikd.operators.preview.overlay_data import overlay_geometry
    from ikd.ui import overlay

    obj, target = solved
    geometry = overlay_geometry(obj, bpy.context.scene)
    view = side_view(np.concatenate(list(geometry.lines.values())))
    batches = overlay.make_batches(geometry)
    image = offscreen_draw(lambda: overlay.draw_batches(batches, (SIZE, SIZE)), view)
    drawn = image[..., 3] > 0
    assert drawn.sum() > 50, "the paths cover part of the buffer"
    rgb = image[..., :3].astype(int)
    assert ((rgb[..., 2] > rgb[..., 0] + 60) & drawn).sum() > 10, "the solved path (blue)"
    assert ((rgb[..., 0] > rgb[..., 2] + 60) & drawn).sum() > 5, "the unsolved path (orange)"
    row, col = pixel_of(view, target.matrix_world.translation)
    around = image[max(row - 2, 0) : row + 3, max(col - 2, 0) : col + 3]
    assert (around[..., 3] > 0).any(), "the target marker is drawn where the target is"
    empty = offscreen_draw(
        lambda: overlay.draw_batches(overlay.Batches({}, {}), (SIZE, SIZE)), view
    )
    assert not empty[..., 3].any()


def test_timeline_draws_spans_and_frames(gpu_ready, solved):
    from ikd.ikd_addon.overlay_geometry import timeline_geometry
    from ikd.operators.preview.overlay_data import overlay_constraints
    from ikd.ui import timeline
    from mathutils import Matrix

    obj, _ = solved
    geometry = timeline_geometry(overlay_constraints(obj, bpy.context.scene), 0.0, 1.0)
    # Frames 0..36 across the buffer, y 0..1 up it.
    view = Matrix(
        (
            (2.0 / 36.0, 0.0, 0.0, -1.0),
            (0.0, 2.0, 0.0, -1.0),
            (0.0, 0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0, 1.0),
        )
    )
    image = offscreen_draw(lambda: timeline.draw_geometry(geometry, (SIZE, SIZE)), view)
    columns = image[SIZE // 2, :, 3] > 0
    drawn = np.flatnonzero(columns) / SIZE * 36.0
    assert drawn.min() == pytest.approx(4.0, abs=1.0) and drawn.max() == pytest.approx(
        20.0, abs=1.0
    ), "the span runs from frame 12 - 8 to 12 + 8"
    line = image[SIZE // 2, int(12.0 / 36.0 * SIZE)]
    assert line[3] > image[SIZE // 2, int(6.0 / 36.0 * SIZE)][3], "the frame line is brighter"


def test_handlers_register_and_unregister_cleanly(ikd):
    from ikd.ui import overlay, timeline

    assert bpy.app.background and not overlay.handler_added() and not timeline.handler_added()
    before = len(bpy.app.handlers.depsgraph_update_post)
    for module in (overlay, timeline):
        module.add_handlers()
        module.add_handlers()  # twice: still one handler
        assert module.handler_added()
    assert len(bpy.app.handlers.depsgraph_update_post) == before + 1
    for module in (overlay, timeline):
        module.remove_handlers()
        assert not module.handler_added()
    assert len(bpy.app.handlers.depsgraph_update_post) == before


def test_overlay_cache_is_dropped_when_keys_change(solved):
    from ikd.ui import overlay

    overlay._cache["PunchRig"] = overlay.Batches({}, {})
    overlay.add_handlers()
    try:
        obj, _ = solved
        pb = obj.pose.bones["Hand"]
        pb.keyframe_insert("rotation_quaternion", frame=30)
        bpy.context.view_layer.update()
        assert "PunchRig" not in overlay._cache
    finally:
        overlay.remove_handlers()


def test_constraint_follows_its_marker(solved):
    obj, _ = solved
    scene = bpy.context.scene
    item = obj.ikd.constraints[0]
    assert bpy.ops.ikd.constraint_marker() == {"FINISHED"}
    marker = scene.timeline_markers[item.marker]
    assert marker.frame == 12 and item.frame == 12.0
    marker.frame = 14  # dragging the marker
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    assert item.frame == 14.0 and item.status == "CONVERGED"
    marker.frame = 13
    bpy.context.view_layer.update()
    from ikd.operators.settings import markers

    markers.on_depsgraph_update(scene)
    assert item.frame == 13.0
    item.marker = ""
    scene.timeline_markers.remove(marker)
    item.marker = "Gone"
    before = obj.animation_data.action.ikd.written
    with pytest.raises(RuntimeError, match="marker 'Gone' is not in the scene's timeline"):
        bpy.ops.ikd.solve()
    assert obj.animation_data.action.ikd.written == before


def test_jump_to_a_constraint_frame(solved):
    obj, _ = solved
    item = obj.ikd.constraints[0]
    item.frame = 17.5
    scene = bpy.context.scene
    scene.frame_set(3)
    assert bpy.ops.ikd.constraint_jump() == {"FINISHED"}
    assert scene.frame_current == 17 and scene.frame_subframe == pytest.approx(0.5)
    with pytest.raises(RuntimeError, match="No constraint selected"):
        bpy.ops.ikd.constraint_jump(index=5)


def test_error_history_is_stored_and_cleared(solved):
    from ikd.ui.panels import history_text

    obj, _ = solved
    item = obj.ikd.constraints[0]
    errors = json.loads(item.error_history)
    assert len(errors) == item.iterations + 1 and errors[0] > errors[-1]
    text = history_text(errors, 1e3, "mm")
    assert text.startswith("█") and text.split()[0][-1] == "▁"
    assert bpy.ops.ikd.clear() == {"FINISHED"}
    assert json.loads(item.error_history) == []
