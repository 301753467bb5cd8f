"""Real rigs for ``make bench`` (needs bpy): for every case of issue 9, the status and error a
solve reports, the miss Blender shows with the live preview at the contact frame, and the
solve time; then longer runs of the stateful key-safety and WYSIWYG tests than CI's."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

KEY_SAFETY_STEPS = int(os.environ.get("IKD_KEY_SAFETY_STEPS", "2000"))
WYSIWYG_STEPS = int(os.environ.get("IKD_WYSIWYG_STEPS", "1000"))


def case_rows() -> list[tuple[str, str, float, float, float]]:
    import bpy

    from scripts import rig_cases
    from scripts.batch import ensure_extension

    rows = []
    for case, (label, _) in rig_cases.CASES.items():
        if case == "plain":
            continue
        ensure_extension()
        obj, target = rig_cases.case_scene(case)
        start = time.perf_counter()
        try:
            bpy.ops.ikd.solve()
            item = obj.ikd.constraints[0]
            status, error = item.status, item.error
        except RuntimeError as exc:
            status, error = "refused: " + str(exc).strip().splitlines()[-1][7:60], float("nan")
        seconds = time.perf_counter() - start
        rows.append((label, status, error, rig_cases.viewport_miss(obj, target), seconds))
    return rows


def edit_rows() -> list[tuple[str, float]]:
    """After a key edit under the preview (60 dynamic bones, 250 frames, a 24-frame window):
    the visible frame, the whole refill in the timer's batches (sized from their measured
    cost), the same refill in 16-frame chunks (the former fixed size), and the whole cache
    rebuilt (best of 3)."""
    import bpy

    from scripts.batch import ensure_extension
    from scripts.scenes import chain_scene

    ensure_extension()
    obj = chain_scene(6, 10)
    obj.ikd.window = 24
    bpy.context.view_layer.objects.active = obj
    scene = bpy.context.scene
    ops_pkg = bpy.types.IKD_OT_solve.__module__.split(".operators.")[0] + ".operators"
    preview = sys.modules[ops_pkg + ".preview.bones"]
    channels = sys.modules[ops_pkg + ".curves.channels"]
    obj.ikd.live_preview = True
    scene.frame_set(120)
    fc = channels.find_fcurve(
        obj.animation_data.action, obj, channels.bone_path("Chain0.3", "rotation_euler"), 0
    )
    first, refill, chunked, whole = [], [], [], []

    def edit(sign: float) -> float:
        point = fc.keyframe_points[12]
        for attr in ("co", "handle_left", "handle_right"):
            getattr(point, attr)[1] += 0.05 * sign
        start = time.perf_counter()
        bpy.context.view_layer.update()  # the edit: marks frames, shows the visible one
        return time.perf_counter() - start

    for _ in range(3):
        first.append(edit(1.0))
        start = time.perf_counter()
        while preview.refill_step() is not None:
            pass
        refill.append(time.perf_counter() - start)
        edit(-1.0)
        cache = preview._caches[obj.name]
        start = time.perf_counter()
        while cache.dirty.any():
            preview.PREVIEW.fill(obj, cache, np.flatnonzero(cache.dirty)[:16])
        chunked.append(time.perf_counter() - start)
        preview.invalidate(obj.name)
        start = time.perf_counter()
        scene.frame_set(120)
        whole.append(time.perf_counter() - start)
    obj.ikd.live_preview = False
    dirty = 10 + 10 + 24 + 1
    return [
        ("live preview after a key edit: the visible frame (60 bones, window 24)", min(first)),
        (f"  the rest of the {dirty} frames it reaches, timer batches sized by cost", min(refill)),
        ("  the same in 16-frame chunks (the former fixed size)", min(chunked)),
        ("  the whole 250-frame cache, rebuilt (before: every edit)", min(whole)),
    ]


def main() -> None:
    print("\n## Live preview under editing (issue 10, item 1)")
    print(f"{'what':<72} {'ms':>9}")
    for what, seconds in edit_rows():
        print(f"{what:<72} {seconds * 1e3:>9.1f}")
    rows = case_rows()
    print("\n## Real rigs: the reported error against what Blender shows (issue 9)")
    print(
        f"{'what also moves the arm':<34} {'status':<48} {'reported mm':>11}"
        f" {'shown mm':>9} {'solve ms':>9}"
    )
    for label, status, error, shown, seconds in rows:
        print(
            f"{label:<34} {status:<48} {error * 1e3:>11.4f} {shown * 1e3:>9.4f}"
            f" {seconds * 1e3:>9.0f}"
        )
    from bench import production_bench

    production_bench.main()
    from test_blender_key_safety import run_machine

    start = time.perf_counter()
    steps, runs = run_machine(KEY_SAFETY_STEPS, 20261217)
    print(
        f"\nkey safety: {steps} random steps held every check (faults injected included),"
        f" {time.perf_counter() - start:.0f} s"
    )
    print(f"{'rule':<28} {'runs':>6}")
    for rule, count in sorted(runs.items()):
        print(f"{rule:<28} {count:>6}")
    wysiwyg_rows()


def wysiwyg_rows() -> None:
    """The WYSIWYG machine at ``WYSIWYG_STEPS`` steps: what ran and how many poses held."""
    from test_blender_wysiwyg_machine import run_machine as run_wysiwyg

    start = time.perf_counter()
    steps, poses, runs = run_wysiwyg(WYSIWYG_STEPS, 20261223)
    print(
        f"\nWYSIWYG: {steps} random steps, {poses} shown poses equal to a fresh one-frame"
        f" evaluation, {time.perf_counter() - start:.0f} s"
    )
    print(f"{'kind of step':<28} {'runs':>6}")
    for kind, count in sorted(runs.items()):
        print(f"{kind:<28} {count:>6}")


if __name__ == "__main__":
    main()
