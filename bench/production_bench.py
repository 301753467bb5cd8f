"""The production rig of issue 18 for ``make bench`` (needs bpy): what a frame change costs on
the 754-bone Rigify rig with the live preview off and on (cached), per dynamic chain, and the
arm's solve beside a stiff dynamic braid."""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

FRAMES = range(0, 37)


def frame_change_ms(scene, repeats: int = 5) -> float:
    """The best, over ``repeats`` passes, of the mean time of one ``frame_set`` over the shot."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for frame in FRAMES:
            scene.frame_set(frame)
        best = min(best, (time.perf_counter() - start) / len(FRAMES))
    return best * 1e3


def open_rig(path: str):
    import bpy

    bpy.ops.wm.open_mainfile(filepath=path)
    rig = bpy.data.objects["rig"]
    bpy.context.view_layer.objects.active = rig
    return rig


def preview_rows(path: str) -> list[tuple[str, float, float]]:
    """Per chain made dynamic alone: the frame change without and with the cached preview."""
    import bpy

    from scripts import production_rig as pr

    rows = []
    for chain in ("braid", "ponytail", "tail"):
        rig = open_rig(path)
        scene = bpy.context.scene
        pr.make_dynamic(rig, pr.CONTROLS[chain])
        off = frame_change_ms(scene)
        try:
            rig.ikd.live_preview = True
            scene.frame_set(0)  # builds the cache
            on = frame_change_ms(scene)
        except RuntimeError:
            on = float("nan")
        rig.ikd.live_preview = False
        rows.append((f"{chain} ({pr.CHAIN_BONES} controls dynamic)", off, on))
    return rows


def solve_row(path: str) -> tuple[str, str, float]:
    """The arm's solve with a 40 Hz braid dynamic beside it."""
    import bpy
    import numpy as np

    from scripts import production_rig as pr
    from scripts.scenes import add_empty

    rig = open_rig(path)
    pr.make_dynamic(rig, ["forearm_fk.L", "hand_fk.L"], 4.0, 0.5)
    pr.make_dynamic(rig, pr.CONTROLS["braid"], 40.0, 0.05)
    bpy.context.scene.frame_set(12)
    tip, elbow = pr.world_tail(rig, "hand_fk.L"), pr.world_head(rig, "forearm_fk.L")
    target = add_empty("Target", tip + 0.02 * (elbow - tip) / np.linalg.norm(elbow - tip))
    bpy.context.view_layer.objects.active = rig
    item = rig.ikd.constraints.add()
    item.name, item.bone, item.kind, item.frame = "Hand", "hand_fk.L", "LOCATION", 12
    item.width, item.chain_length, item.target = 8.0, 2, target
    start = time.perf_counter()
    try:
        bpy.ops.ikd.solve()
        status = item.status
    except RuntimeError as exc:
        status = "refused: " + str(exc).strip()[7:60]
    return "arm solve beside a 40 Hz braid", status, time.perf_counter() - start


def main() -> None:
    from scripts import production_rig as pr
    from scripts.batch import ensure_extension

    ensure_extension()
    path = str(Path(tempfile.mkdtemp(prefix="ikd-production-")) / "production.blend")
    pr.production_file(path)
    print("\n## The production rig (issue 18: Rigify, 754 bones), frame change")
    print(f"{'dynamic':<34} {'preview off ms':>14} {'on ms':>9} {'added ms':>9}")
    for what, off, on in preview_rows(path):
        print(f"{what:<34} {off:>14.2f} {on:>9.2f} {on - off:>9.2f}")
    what, status, seconds = solve_row(path)
    print(f"\n{what}: {status}, {seconds:.1f} s")


if __name__ == "__main__":
    main()
