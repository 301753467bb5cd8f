"""Blender-side timings for ``make bench`` (needs the bpy module)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.timing import best_time  # noqa: E402


def main() -> None:
    import bpy

    from scripts.batch import ensure_extension
    from scripts.scenes import aim_hand, chain_scene, punch_scene

    ensure_extension()
    ops_pkg = bpy.types.IKD_OT_solve.__module__.split(".operators.")[0] + ".operators"
    scene_data = sys.modules[ops_pkg + ".reading.scene_data"]
    preview = sys.modules[ops_pkg + ".preview.bones"]
    rows = []

    obj = chain_scene(10, 10)
    action = obj.animation_data.action
    frames = np.arange(250, dtype=float)
    read = best_time(3, lambda: scene_data.read_trajectory(obj, action).sample(frames / 24.0))
    rows.append(
        ("F-curve read, 101 bones x 250 frames (keys in bulk + numpy evaluation)", read, "")
    )
    bpy.context.view_layer.objects.active = obj
    bake = best_time(3, lambda: bpy.ops.ikd.bake())
    rows.append(("ikd.bake, 100 dynamic bones x 250 frames, window 8", bake, ""))
    obj.ikd.window = 24
    bake = best_time(3, lambda: bpy.ops.ikd.bake())
    rows.append(("ikd.bake, 100 dynamic bones x 250 frames, window 24", bake, "target < 500 ms"))

    obj = chain_scene(6, 10)
    bpy.context.view_layer.objects.active = obj
    scene = bpy.context.scene
    plain = best_time(3, lambda: [scene.frame_set(f) for f in range(50, 150)]) / 100
    start = time.perf_counter()
    obj.ikd.live_preview = True  # computes the whole scene range once
    first = time.perf_counter() - start
    with_preview = best_time(3, lambda: [scene.frame_set(f) for f in range(50, 150)]) / 100
    handler = best_time(3, lambda: [preview.on_frame_change(scene) for _ in range(100)]) / 100
    obj.ikd.live_preview = False
    rows.append(("live preview, 60 dynamic bones x 250 frames: switching on (cache)", first, ""))
    rows.append(("live preview: IKD handler per frame change", handler, "target < 2 ms"))
    rows.append(
        (
            "live preview: whole frame_set with preview",
            with_preview,
            f"{plain * 1e3:.2f} ms without",
        )
    )

    obj = punch_scene()
    aim_hand(obj, [0.02, -0.01, -0.03])
    solve = best_time(3, lambda: bpy.ops.ikd.solve())
    rows.append(("ikd.solve, punch (3 bones, width 8): read, solve, write, re-read", solve, ""))

    data = ROOT / "tests" / "data" / "cmu_131_01.bvh"
    if data.exists():
        for copies in (1, 3):
            seconds, frames = long_capture_solve(str(data), copies)
            rows.append(
                (
                    f"ikd.solve, CMU walk x{copies} ({frames} frames at 120 fps), relaxed arm",
                    seconds,
                    "read and sampled: the windows' span only",
                )
            )

    print("\n## Blender side (bpy 5.0.1, best of 3)")
    print(f"{'what':<72} {'ms':>9}  note")
    for what, seconds, note in rows:
        print(f"{what:<72} {seconds * 1e3:>9.2f}  {note}")


def long_capture_solve(path: str, copies: int) -> tuple[float, int]:
    """Best-of-3 ``ikd.solve`` of one hand constraint on a capture tiled ``copies`` times,
    at the same moment of the walk in the last copy (so the work is the same)."""
    import bpy

    from scripts.scenes import tiled_capture

    obj = tiled_capture(path, copies)
    for name in ("RightShoulder", "RightElbow", "RightWrist", "rhand"):
        ikd = obj.pose.bones[name].ikd
        ikd.dynamic, ikd.frequency, ikd.damping_ratio, ikd.gravity_factor = True, 2.0, 0.4, 0.0
    obj.ikd.window = 72
    item = obj.ikd.constraints.add()
    item.bone, item.width, item.chain_length = "rhand", 36.0, 3
    item.frame = 283.0 + (copies - 1) * 994
    bpy.context.view_layer.objects.active = obj
    scene = bpy.context.scene
    return best_time(3, lambda: bpy.ops.ikd.solve()), scene.frame_end - scene.frame_start + 1


if __name__ == "__main__":
    main()
