"""Real rigs for ``make bench`` (needs bpy): for every case of issue 9, the status and error a
solve reports, the miss Blender shows with the live preview at the contact frame, and the
solve time; then a longer run of the stateful key-safety test than CI's."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

KEY_SAFETY_STEPS = int(os.environ.get("IKD_KEY_SAFETY_STEPS", "1000"))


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


def main() -> None:
    rows = case_rows()
    print("\n## Real rigs: the reported error against what Blender shows (issue 9)")
    print(f"{'what also moves the arm':<34} {'status':<48} {'reported mm':>11}"
          f" {'shown mm':>9} {'solve ms':>9}")
    for label, status, error, shown, seconds in rows:
        print(f"{label:<34} {status:<48} {error * 1e3:>11.4f} {shown * 1e3:>9.4f}"
              f" {seconds * 1e3:>9.0f}")
    from test_blender_key_safety import run_machine

    start = time.perf_counter()
    steps = run_machine(KEY_SAFETY_STEPS, 20261217)
    print(f"\nkey safety: {steps} random steps (solve, edit, rename, width, Clear, bake,"
          f" preview, jump, save and reload) held every check, {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
