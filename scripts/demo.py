"""The main job (``make demo``): a punch scene built in Blender, solved, baked, saved.

Writes into ``--output`` (default ``out/``): ``punch.blend`` (solved action, baked ``.KD``
action, target Empty), ``report.json`` (every constraint's result, as the batch command writes
it), ``punch_trajectory.png`` and ``punch_convergence.png``; prints the convergence table.
Then ``face.blend`` and ``tension.blend`` (``scripts/face_scenes.py``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CONTACT = 12
TARGET_OFFSET = (0.02, -0.01, -0.03)


def hand_path(obj, frames: range) -> np.ndarray:
    import bpy

    from scripts.scenes import world_tail

    out = []
    for frame in frames:
        bpy.context.scene.frame_set(frame)
        out.append(world_tail(obj, "Hand"))
    return np.array(out)


def pictures(output: Path, frames: range, paths: dict[str, np.ndarray], target: np.ndarray,
             history: list[float]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (side, dist) = plt.subplots(1, 2, figsize=(11, 4.5))
    for label, path in paths.items():
        side.plot(path[:, 1], path[:, 2], marker=".", label=label)
        dist.plot(list(frames), np.linalg.norm(path - target, axis=1) * 100, label=label)
    side.plot(target[1], target[2], "k*", markersize=14, label="target")
    side.set_xlabel("y (m, forward)")
    side.set_ylabel("z (m, up)")
    side.set_title("Hand tail, side view")
    side.axis("equal")
    side.legend()
    dist.axvline(CONTACT, color="k", linestyle=":")
    dist.set_xlabel("frame")
    dist.set_ylabel("distance to target (cm)")
    dist.set_title("Distance to the target (contact at frame 12)")
    dist.legend()
    fig.tight_layout()
    trajectory_png = output / "punch_trajectory.png"
    fig.savefig(trajectory_png, dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.semilogy(range(len(history)), np.array(history) * 100, marker="o")
    ax.axhline(1e-3, color="k", linestyle=":", label="1e-3 cm")
    ax.set_xlabel("iteration")
    ax.set_ylabel("error (cm)")
    ax.set_title("IKD solve (width 8 frames)")
    ax.legend()
    fig.tight_layout()
    convergence_png = output / "punch_convergence.png"
    fig.savefig(convergence_png, dpi=110)
    plt.close(fig)
    return [trajectory_png, convergence_png]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--output", type=Path, default=ROOT / "out")
    args = parser.parse_args()
    output = args.output.resolve()
    output.mkdir(parents=True, exist_ok=True)

    from bench.run import convergence_table

    convergence_table(dampings=(1.0,))

    import bpy

    from scripts.batch import armature_report, ensure_extension
    from scripts.scenes import add_empty, assign_action, punch_scene, world_tail

    ensure_extension()
    obj = punch_scene()
    scene = bpy.context.scene
    frames = range(scene.frame_start, scene.frame_end + 1)
    keyed_path = hand_path(obj, frames)
    scene.frame_set(CONTACT)
    target = add_empty("PunchTarget", world_tail(obj, "Hand") + np.array(TARGET_OFFSET))
    target.empty_display_type = "SPHERE"
    target.empty_display_size = 0.02
    item = obj.ikd.constraints.add()
    item.name = "Hand hits the target"
    item.bone, item.kind, item.frame, item.width, item.chain_length = (
        "Hand", "LOCATION", float(CONTACT), 8.0, 2)
    item.target = target
    bpy.context.view_layer.objects.active = obj

    from scripts.batch import _solving

    solving, baking = _solving()
    source = obj.animation_data.action
    unsolved = baking.bake_armature(obj, scene, name=source.name + ".KD_unsolved")
    outcome = solving.solve_armature(obj, bpy.context)
    print(outcome.summary())
    baked = baking.bake_armature(obj, scene)

    paths = {"keyed": keyed_path}
    for label, action in (("KD without IKD", unsolved), ("KD with IKD (baked)", baked)):
        assign_action(obj, action)
        paths[label] = hand_path(obj, frames)
    assign_action(obj, source)
    target_pos = np.array(target.matrix_world.translation)
    baked_miss = float(np.linalg.norm(paths["KD with IKD (baked)"][CONTACT] - target_pos))
    unsolved_miss = float(np.linalg.norm(paths["KD without IKD"][CONTACT] - target_pos))
    print(f"hand at contact, read back through Blender: {unsolved_miss * 100:.2f} cm from the "
          f"target without IKD, {baked_miss * 1e3:.4f} mm with IKD (baked action)")

    blend = output / "punch.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    report = {
        "file": str(blend),
        "armatures": [armature_report(obj, outcome, baked)],
        "check": {"frame": CONTACT, "target": target_pos.tolist(),
                  "baked_miss_m": baked_miss, "unsolved_miss_m": unsolved_miss},
    }
    (output / "report.json").write_text(json.dumps(report, indent=2))
    images = pictures(output, frames, paths, target_pos, outcome.report.error_history)
    for path in (blend, output / "report.json", *images):
        print(f"wrote {path}")
    from scripts.face_scenes import write_demos

    faces_met = write_demos(output)
    if outcome.status != "CONVERGED" or baked_miss > 1e-4 or not faces_met:
        raise SystemExit("the demo solve did not meet its target")


if __name__ == "__main__":
    main()
