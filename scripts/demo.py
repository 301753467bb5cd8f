"""The main job (``make demo``): the paper's examples built in Blender, solved, baked, saved.

Each scene of ``scripts/showcase`` is built procedurally, its uncorrected KD motion baked
(``<action>.KD_unsolved``), solved and baked again (``<action>.KD``), and saved as
``<scene>.blend`` with the extension's settings in place. Writes into ``--output`` (default
``out/``): the blends, ``report.json`` (every constraint's result, as the batch command writes
it), and the pictures: ``convergence.png`` (the paper's performance figure), and per scene
``<scene>_path.png`` (end effector over time) and ``<scene>_still.png`` (960 x 540 Workbench
still of the contact frame: keyed, KD without IKD and KD with IKD side by side, with a legend).
``punch_widths``, ``hat``, the Rigify ``braid`` (pictured only, no blend), the Rigify
``collisions`` scene and the face get an animated GIF of the whole shot (``<name>.gif``).
Prints one summary table. ``--images DIR`` also copies the README's pictures there
(``docs/images``).
Without ``--scenes``, also ``face.blend`` and ``tension.blend`` (``scripts/face_scenes.py``:
shape keys and keyed dynamics settings).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

README_IMAGES = (
    "convergence.png",
    "punch_widths.gif",
    "punch_widths_path.png",
    "hat.gif",
    "braid.gif",
    "collisions.gif",
    "face.gif",
    "punch_widths_still.png",
    "hat_still.png",
    "control_panel_still.png",
    "ymca_c_still.png",
    "grasp_still.png",
    "robot_punch_still.png",
)
# scenes that also get a GIF (and the face)
ANIMATED = ("punch_widths", "hat", "braid", "collisions")
PICTURED_ONLY = ("braid",)  # scenes the demo solves and pictures but does not save


def shot_pictures(output: Path, result) -> list[Path]:
    """The path plot, the still and (for ``ANIMATED`` scenes) the animation of one shot."""
    import bpy

    from scripts import animation, pictures
    from scripts.comparisons import shot_comparison

    shot = result.shot
    scene = bpy.context.scene
    arm_name, bone = shot.effector
    obj = bpy.data.objects[arm_name]
    frames = np.arange(scene.frame_start, scene.frame_end + 1)
    actions = {
        "kinematic": pictures.animator_action(obj),
        "KD before": result.unsolved[arm_name],
        "KD after": result.baked[arm_name],
    }
    paths = pictures.effector_paths(obj, bone, frames, actions)
    target = effector_target(
        obj, bone, shot.contact, paths["kinematic"][shot.contact - scene.frame_start]
    )
    written = [
        pictures.path_plot(
            output / f"{shot.name}_path.png",
            frames,
            paths,
            target,
            shot.contact,
            f"{shot.name}: {bone}",
        )
    ]
    comparison = shot_comparison(result)
    written.append(animation.still(output / f"{shot.name}_still.png", comparison))
    if shot.name in ANIMATED:
        written.append(animation.animation(output / f"{shot.name}.gif", comparison))
    return written


def effector_target(obj, bone: str, frame: int, keyed: np.ndarray) -> np.ndarray:
    """The LOCATION target of the effector at ``frame`` if it has one, else its keyed
    position (what POSE and default LOCATION constraints aim for)."""
    import bpy

    for item in obj.ikd.constraints:
        if item.bone == bone and item.kind == "LOCATION" and abs(item.frame - frame) < 0.5:
            if item.target is not None:
                bpy.context.scene.frame_set(frame)
                return np.array(item.target.matrix_world.translation)
            if item.use_target_location:
                return np.array(item.target_location)
    return keyed


def face_animation(output: Path) -> Path:
    """``face.gif`` from the face.blend the demo wrote (opened here: the open file changes)."""
    from scripts import animation
    from scripts.comparisons import face_comparison

    return animation.animation(output / "face.gif", face_comparison(output / "face.blend"))


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--output", type=Path, default=ROOT / "out")
    parser.add_argument("--scenes", nargs="*", help="only these scenes (default: all)")
    parser.add_argument("--images", type=Path, help="copy the README's pictures here")
    args = parser.parse_args()
    begun = time.perf_counter()
    output = args.output.resolve()
    output.mkdir(parents=True, exist_ok=True)

    import bpy

    from scripts import pictures
    from scripts.batch import armature_report, ensure_extension
    from scripts.showcase import SCENES, braid, collisions
    from scripts.showcase.common import TABLE_HEADER, solve_shot, table_row

    ensure_extension()
    builders = {**SCENES, "braid": braid.build, "collisions": collisions.build}
    names = args.scenes or list(builders)
    unknown = sorted(set(names) - set(builders))
    if unknown:
        raise SystemExit(f"unknown scene(s) {unknown}; the scenes are {list(builders)}")
    written = [pictures.convergence_figure(output / "convergence.png")]
    rows, reports, failed = [], [], []
    for name in names:
        started = time.perf_counter()
        shot = builders[name]()
        result = solve_shot(shot)
        blend = None
        if name not in PICTURED_ONLY:
            blend = output / f"{name}.blend"
            bpy.ops.wm.save_as_mainfile(filepath=str(blend))
            written.append(blend)
        reports.append(
            {
                "scene": name,
                "file": str(blend) if blend else None,
                "armatures": [
                    armature_report(
                        o, result.outcomes[o.name], bpy.data.actions[result.baked[o.name]]
                    )
                    for o in shot.armatures
                ],
            }
        )
        written += shot_pictures(output, result)
        rows.append(table_row(result))
        print(
            f"{name}: built, solved, baked, saved and pictured in "
            f"{time.perf_counter() - started:.1f} s",
            flush=True,
        )
        if not result.converged:
            failed.append(name)
    report = output / "report.json"
    report.write_text(json.dumps({"scenes": reports}, indent=2))
    written.append(report)
    for path in written:
        print(f"wrote {path}")
    print("\n## Showcase scenes (errors as Blender plays the solved keys)")
    print(TABLE_HEADER)
    print("\n".join(rows))
    if not args.scenes:
        from scripts.face_scenes import write_demos

        if not write_demos(output):
            failed.append("face/tension")
        print(f"wrote {face_animation(output)}")
    if args.images:
        args.images.mkdir(parents=True, exist_ok=True)
        for image in README_IMAGES:
            if (output / image).exists():
                shutil.copyfile(output / image, args.images / image)
    print(f"demo done in {time.perf_counter() - begun:.0f} s", flush=True)
    if failed:
        raise SystemExit(f"scene(s) not converged: {', '.join(failed)}")


if __name__ == "__main__":
    main()
