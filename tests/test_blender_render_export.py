"""Tier 2: render and export without surprises.

With the live preview on, a render shows each frame's KD pose, whatever order the frames are
rendered in (a farm renders them in any order, each in its own process): every frame is its
own window simulation, so the pictures equal, pixel for pixel, renders of the baked action.
The baked action goes through Blender's glTF exporter and comes back with the same poses.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

from scripts.scenes import punch_scene

pytestmark = pytest.mark.blender

ROOT = Path(__file__).resolve().parents[1]


def render_scene() -> bpy.types.Object:
    """The punch arm with a box on every bone, a camera and a tiny Workbench render."""
    import bmesh  # importable once bpy is
    from mathutils import Vector

    obj = punch_scene()
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.display.render_aa = "OFF"
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    scene.camera = camera
    camera.location = (1.6, 0.35, 1.4)
    aim = Vector((0.0, 0.35, 1.4)) - camera.location
    camera.rotation_euler = aim.to_track_quat("-Z", "Y").to_euler()
    for pb in obj.pose.bones:
        mesh = bpy.data.meshes.new(pb.name)
        bm = bmesh.new()
        bmesh.ops.create_cube(bm, size=0.06)
        bm.to_mesh(mesh)
        bm.free()
        box = bpy.data.objects.new(pb.name + "Box", mesh)
        scene.collection.objects.link(box)
        box.parent, box.parent_type, box.parent_bone = obj, "BONE", pb.name
    bpy.context.view_layer.objects.active = obj
    return obj


def pixels(path: Path) -> np.ndarray:
    image = bpy.data.images.load(str(path))
    try:
        return np.array(image.pixels[:])
    finally:
        bpy.data.images.remove(image)


def render_frames(frames, folder: Path, tag: str) -> dict[int, np.ndarray]:
    """Render each frame (F12 after a jump there), in the order given."""
    scene = bpy.context.scene
    out = {}
    for frame in frames:
        scene.frame_set(frame)
        scene.render.filepath = str(folder / f"{tag}_{frame:03d}.png")
        bpy.ops.render.render(write_still=True)
        out[frame] = pixels(Path(scene.render.filepath))
    return out


def baked_renders(obj, frames, folder: Path) -> dict[int, np.ndarray]:
    """Renders of the baked action, preview off, in frame order."""
    obj.ikd.live_preview = False
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    return render_frames(sorted(frames), folder, "baked")


FRAMES = (30, 5, 17, 12, 6)


@pytest.fixture
def rendered(ikd, tmp_path):
    obj = render_scene()
    keyed = render_frames(FRAMES, tmp_path, "keyed")
    return obj, keyed


def test_a_render_with_the_preview_shows_the_bake_in_any_frame_order(rendered, tmp_path):
    obj, keyed = rendered
    obj.ikd.live_preview = True
    preview = render_frames(FRAMES, tmp_path, "preview")
    baked = baked_renders(obj, FRAMES, tmp_path)
    for frame in FRAMES:
        np.testing.assert_array_equal(preview[frame], baked[frame], err_msg=f"frame {frame}")
    assert (
        sum(not np.array_equal(preview[f], keyed[f]) for f in FRAMES) >= 3
    ), "the renders must show the dynamics, not the keys"


def test_render_animation_with_the_preview_equals_the_bake(rendered, tmp_path):
    """Render Animation (``blender -b -a``): Blender steps the frames itself."""
    obj, keyed = rendered
    scene = bpy.context.scene
    scene.frame_set(3)
    scene.frame_start, scene.frame_end, scene.frame_step = 14, 20, 3
    obj.ikd.live_preview = True
    scene.render.filepath = str(tmp_path / "anim_")
    bpy.ops.render.render(animation=True)
    shown = {f: pixels(tmp_path / f"anim_{f:04d}.png") for f in (14, 17, 20)}
    baked = baked_renders(obj, shown, tmp_path)
    for frame, image in shown.items():
        np.testing.assert_array_equal(image, baked[frame], err_msg=f"frame {frame}")
    assert not np.array_equal(shown[17], keyed[17]), "the render must show the dynamics"


FARM_SCRIPT = """
import sys
sys.path.insert(0, {root!r})
import bpy
from scripts.batch import ensure_extension
ensure_extension()
bpy.ops.wm.open_mainfile(filepath={blend!r})
scene = bpy.context.scene
for frame in {frames!r}:
    scene.frame_set(frame)
    scene.render.filepath = {folder!r} + f"/farm_{{frame:03d}}.png"
    bpy.ops.render.render(write_still=True)
"""


def test_frames_rendered_in_fresh_processes_in_any_order_equal_the_bake(rendered, tmp_path):
    """A render farm: the saved file, the preview on, one process per chunk of frames."""
    obj, keyed = rendered
    obj.ikd.live_preview = True
    blend = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    chunks = ((30, 5), (17,))
    for chunk in chunks:
        script = FARM_SCRIPT.format(
            root=str(ROOT), blend=str(blend), frames=chunk, folder=str(tmp_path)
        )
        run = subprocess.run(
            [sys.executable, "-c", script], capture_output=True, text=True, timeout=600, check=False
        )
        assert run.returncode == 0, run.stderr[-2000:]
    frames = [f for chunk in chunks for f in chunk]
    baked = baked_renders(obj, frames, tmp_path)
    farm = {f: pixels(tmp_path / f"farm_{f:03d}.png") for f in frames}
    for frame in frames:
        np.testing.assert_array_equal(farm[frame], baked[frame], err_msg=f"frame {frame}")
    assert sum(not np.array_equal(farm[f], keyed[f]) for f in frames) >= 2


def world_pose(obj, frame: int) -> dict[str, np.ndarray]:
    bpy.context.scene.frame_set(frame)
    bpy.context.view_layer.update()
    return {pb.name: np.array(obj.matrix_world @ pb.matrix) for pb in obj.pose.bones}


def test_the_bake_exports_to_gltf_and_back_with_the_same_poses(ikd, tmp_path):
    import addon_utils  # importable once bpy is

    obj = punch_scene()
    bpy.context.view_layer.objects.active = obj
    frames = range(0, 37)
    keyed = {f: world_pose(obj, f) for f in frames}
    assert bpy.ops.ikd.bake(assign=True) == {"FINISHED"}
    baked = {f: world_pose(obj, f) for f in frames}
    moved = max(np.abs(baked[f]["Hand"] - keyed[f]["Hand"]).max() for f in frames)
    assert moved > 1e-2, "the bake must hold the dynamics"
    addon_utils.enable("io_scene_gltf2", default_set=True)
    try:
        bpy.ops.object.select_all(action="DESELECT")
        obj.select_set(True)
        path = tmp_path / "kd.glb"
        # What the scene plays (the bake); "ACTIVE_ACTIONS" does the same from Blender 4.4 on
        # but exports the source action on 4.2 (docs/blender_api.md).
        bpy.ops.export_scene.gltf(
            filepath=str(path), use_selection=True, export_animation_mode="SCENE"
        )
        bpy.ops.wm.read_factory_settings(use_empty=True)
        addon_utils.enable("io_scene_gltf2", default_set=True)
        bpy.ops.import_scene.gltf(filepath=str(path))
        imported = next(o for o in bpy.data.objects if o.type == "ARMATURE")
        assert imported.animation_data.action is not None
        worst = 0.0
        for frame in frames:
            pose = world_pose(imported, frame)
            for name, matrix in baked[frame].items():
                worst = max(worst, float(np.abs(pose[name] - matrix).max()))
        assert worst < 1e-4, worst
    finally:
        addon_utils.disable("io_scene_gltf2", default_set=True)
