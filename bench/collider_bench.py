"""The live preview with colliders against without (``make bench``, needs the bpy module).

The bench's preview rig (6 chains of 10 dynamic bones on a swinging, travelling root) with a
capsule radius on every dynamic bone, and 4 Empty spheres around the root that the chains swing
into; the preview's first fill of the scene range, and a whole frame_set with the preview on.
A last row parents one of the spheres to a dynamic bone (the top of the first chain): its
place comes from a first simulation of that chain (docs/physics.md, "Contacts").
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.timing import best_time  # noqa: E402

# Where the spheres sit (metres from the root's rest place, in the chains' plane): the
# chains sweep through them, their tips reach them now and then, or nothing reaches them.
RINGS = {0.6: "swept (0.6 m)", 1.5: "at the tips (1.5 m)", 2.2: "out of reach (2.2 m)"}


def _colliders(obj, thickness: float, ring: float = 0.6) -> None:
    import bpy

    from scripts.scenes import add_empty

    collection = bpy.data.collections.new("Colliders")
    bpy.context.scene.collection.children.link(collection)
    for k in range(4):
        angle = 2.0 * np.pi * (k + 0.5) / 4
        ball = add_empty(f"Ball{k}", (ring * np.cos(angle), ring * np.sin(angle), 0.95))
        ball.empty_display_type = "SPHERE"
        ball.empty_display_size = 0.15
        ball.ikd.collision_thickness = thickness
        bpy.context.scene.collection.objects.unlink(ball)
        collection.objects.link(ball)
    for pb in obj.pose.bones[1:]:
        pb.ikd.collision_radius = 0.02
    obj.ikd.collision_collection = collection
    bpy.context.view_layer.update()  # the spheres' world matrices, as the colliders are read


def _carry(obj, ball_name: str, bone: str) -> None:
    """Parent the ball to ``bone``, kept where it is at the current frame."""
    import bpy

    ball = bpy.data.objects[ball_name]
    bpy.context.view_layer.update()
    world = ball.matrix_world.copy()
    ball.parent, ball.parent_type, ball.parent_bone = obj, "BONE", bone
    bpy.context.view_layer.update()
    ball.matrix_world = world
    bpy.context.view_layer.update()


def _preview(obj) -> tuple[float, float, float]:
    """Seconds: switching the preview on (the scene range computed), a frame_set with it."""
    import bpy

    scene = bpy.context.scene
    bpy.context.view_layer.objects.active = obj
    start = time.perf_counter()
    obj.ikd.live_preview = True
    first = time.perf_counter() - start
    frame = best_time(3, lambda: [scene.frame_set(f) for f in range(50, 150)]) / 100
    obj.ikd.live_preview = False
    return first, frame, 0.0


def main() -> None:
    from scripts.batch import ensure_extension
    from scripts.scenes import chain_scene

    ensure_extension()
    rows = []
    obj = chain_scene(6, 10)
    plain = _preview(obj)
    rows.append(("no colliders", plain))
    for ring, thickness in ((0.6, 0.05), (0.6, 0.02), (1.5, 0.02), (2.2, 0.02)):
        obj = chain_scene(6, 10)
        _colliders(obj, thickness, ring)
        rows.append(
            (
                f"4 spheres {RINGS[ring]}, {thickness * 100:.0f} cm thick",
                _preview(obj),
            )
        )
    obj = chain_scene(6, 10)
    _colliders(obj, 0.05)
    _carry(obj, "Ball0", "Chain0.0")
    rows.append(("as 5 cm, one sphere on dynamic Chain0.0", _preview(obj)))
    print("\n## Live preview with colliders (60 dynamic bones x 250 frames, bpy)")
    print(f"{'colliders (capsules 2 cm)':<44} {'switch on ms':>13} {'x':>5} {'frame_set ms':>13}")
    for what, (first, frame, _) in rows:
        print(f"{what:<44} {first * 1e3:>13.1f} {first / plain[0]:>5.2f} {frame * 1e3:>13.2f}")


if __name__ == "__main__":
    main()
