"""Viewport overlay cost at 60 dynamic bones (``make bench``, or run this file alone).

A redraw binds two shaders and draws the cached batches; the figure is the CPU time of
``draw_batches`` into a GPUOffScreen (llvmpipe here, no GPU), best of many. Building the
geometry (KD paths over the scene range) happens once per edit and is timed apart."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.timing import best_time  # noqa: E402


def main() -> None:
    import bpy
    import gpu

    from scripts.batch import ensure_extension
    from scripts.scenes import chain_scene, start_gpu

    ensure_extension()
    start_gpu(bpy.context.scene)
    obj = chain_scene(chains=6, depth=10, frames=120)
    scene = bpy.context.scene
    for c in range(6):
        item = obj.ikd.constraints.add()
        item.bone, item.kind, item.frame, item.width = f"Chain{c}.9", "LOCATION", 40.0, 8.0
    bpy.context.view_layer.objects.active = obj
    from ikd.operators.preview.overlay_data import overlay_geometry
    from ikd.ui import overlay

    dynamic = sum(pb.ikd.dynamic for pb in obj.pose.bones)
    build = best_time(3, lambda: overlay_geometry(obj, scene))
    geometry = overlay_geometry(obj, scene)
    batches = overlay.make_batches(geometry)
    offscreen = gpu.types.GPUOffScreen(640, 480)
    # The same draw calls on one segment per layer: what a redraw costs the CPU (Python,
    # state changes, submission) without llvmpipe's software rasterisation.
    tiny = type(geometry)(
        {k: v[:2] for k, v in geometry.lines.items()},
        {k: v[:1] for k, v in geometry.points.items()},
    )
    tiny_batches = overlay.make_batches(tiny)
    with offscreen.bind():
        redraw = best_time(200, lambda: overlay.draw_batches(batches, (640.0, 480.0)))
        calls = best_time(200, lambda: overlay.draw_batches(tiny_batches, (640.0, 480.0)))
    offscreen.free()
    print(
        f"\n## Viewport overlay ({dynamic} dynamic bones, 6 constrained tips, "
        f"{scene.frame_end - scene.frame_start + 1} frames, {geometry.segment_count} "
        "segments)"
    )
    print(f"{'what':<60} {'ms':>8}  target")
    print(
        f"{'redraw, llvmpipe software rasteriser (best of 200)':<60} {redraw * 1e3:>8.3f}"
        "  < 0.2 ms"
    )
    print(
        f"{'redraw, same draw calls on one segment each (CPU cost)':<60} {calls * 1e3:>8.3f}"
        "  < 0.2 ms"
    )
    print(
        f"{'geometry after an edit (KD paths, once per edit, best of 3)':<60} "
        f"{build * 1e3:>8.1f}  -"
    )


if __name__ == "__main__":
    main()
