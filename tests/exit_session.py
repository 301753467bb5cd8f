"""A whole session run as its own process, for the exit test: the extension loaded as the
tests load it, the live preview on, key edits, a re-solve and a save; then the script ends
and the bpy module shuts Blender down (the exit status is the test's)."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]

import bpy  # noqa: E402
from conftest import load_extension  # noqa: E402

from scripts import rig_cases  # noqa: E402


def session() -> None:
    load_extension()
    from ikd.operators.curves import channels

    obj, _ = rig_cases.case_scene("plain", tail=True)
    bpy.context.view_layer.objects.active = obj
    obj.ikd.live_preview = True
    scene = bpy.context.scene
    for frame in (3, 12, 20):
        scene.frame_set(frame)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    path = channels.bone_path("Forearm", "rotation_quaternion")
    fc = channels.find_fcurve(obj.animation_data.action, obj, path, 1)
    fc.keyframe_points[2].co[1] += 0.05
    fc.update()
    bpy.context.view_layer.update()
    scene.frame_set(14)
    assert bpy.ops.ikd.solve() == {"FINISHED"}
    scene.frame_set(15)
    folder = tempfile.mkdtemp(prefix="ikd-exit-")
    bpy.ops.wm.save_as_mainfile(filepath=str(Path(folder) / "session.blend"))
    print("session done", flush=True)


if __name__ == "__main__":
    session()
