"""The plots of the demo and of ``batch.py --pictures`` (the convergence plot, the end
effector's path over time), and the batch command's Workbench still of the contact frame (the
kinematic pose as wireframe over the KD poses before and after the solve; the demo's
side-by-side stills and animations are ``scripts/animation.py``'s). Plots need matplotlib
(dev venv); stills need bpy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

PLOT_SIZE = (640, 360)  # pixels
STILL_SIZE = (360, 270)
_DPI = 80

COLOURS = {
    "kinematic": (0.35, 0.35, 0.35, 1.0),
    "KD before": (0.92, 0.45, 0.12, 1.0),
    "KD after": (0.12, 0.42, 0.85, 1.0),
}


def _figure(size: tuple[int, int], columns: int = 1):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, columns, figsize=(size[0] / _DPI, size[1] / _DPI), dpi=_DPI)
    return plt, fig, axes


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)  # no bbox_inches: the PNG keeps the stated pixel size
    plt.close(fig)
    return path


def history_plot(
    path: Path,
    histories: dict[str, list[float]],
    title: str,
    unit_scale: float,
    unit: str,
    tolerance: float | None = None,
    size: tuple[int, int] = PLOT_SIZE,
) -> Path:
    """Log error per iteration, one line per solve."""
    plt, fig, ax = _figure(size)
    for label, history in histories.items():
        values = np.maximum(np.asarray(history, float) * unit_scale, 1e-12)
        style = "--" if "damping 0.8" in label else "-"
        ax.semilogy(range(len(values)), values, style, marker="o", markersize=3, label=label)
    if tolerance is not None:
        ax.axhline(tolerance * unit_scale, color="k", linestyle=":", linewidth=1, label="tolerance")
    ax.set_xlabel("iteration")
    ax.set_ylabel(f"error ({unit})")
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2)
    return _save(plt, fig, path)


def convergence_figure(
    path: Path, widths=(4, 8, 16, 24), dampings=(1.0, 0.8), size: tuple[int, int] = PLOT_SIZE
) -> Path:
    """The paper's performance figure on the core punch: one line per width, with (0.8) and
    without (1.0) step damping."""
    from ikd_addon.dynamics.simulation import KDSettings, KDSimulator
    from ikd_addon.solver.constraints import Constraint
    from ikd_addon.solver.solve import SolverSettings, solve
    from scripts.demo_rigs import PUNCH_FPS, punch_arm

    scene = punch_arm()
    sim = KDSimulator(scene.rig, KDSettings(5.0 / PUNCH_FPS))
    histories = {}
    for damping in dampings:
        settings = SolverSettings(tolerance_location=1e-5, step_damping=damping, max_iterations=12)
        for width in widths:
            con = Constraint(
                "Hand", "LOCATION", scene.contact_time, width / PUNCH_FPS, chain_length=2
            )
            report = solve(sim, scene.trajectory, [con], settings)
            histories[f"width {width}, damping {damping:g}"] = report.error_history
    return history_plot(
        path, histories, "IKD punch: error per iteration", 100.0, "cm", tolerance=1e-5, size=size
    )


def path_plot(
    path: Path,
    frames: np.ndarray,
    paths: dict[str, np.ndarray],
    target: np.ndarray,
    contact: float,
    title: str,
    size: tuple[int, int] = PLOT_SIZE,
) -> Path:
    """The end effector over time: its side-view path, and its distance to the target with
    the contact frame marked."""
    plt, fig, (side, dist) = _figure(size, columns=2)
    for label, points in paths.items():
        colour = COLOURS.get(label, (0.0, 0.0, 0.0, 1.0))
        side.plot(points[:, 1], points[:, 2], color=colour, marker=".", markersize=3, label=label)
        dist.plot(
            frames, np.linalg.norm(points - target, axis=1) * 100.0, color=colour, label=label
        )
    side.plot(target[1], target[2], "k*", markersize=10, label="target")
    side.set_xlabel("y (m)")
    side.set_ylabel("z (m)")
    side.set_title("side view")
    side.axis("equal")
    side.legend(fontsize=7)
    dist.axvline(contact, color="k", linestyle=":", linewidth=1)
    dist.set_xlabel("frame")
    dist.set_ylabel("distance to target (cm)")
    dist.set_title(f"{title} (contact at {contact:g})", fontsize=9)
    return _save(plt, fig, path)


def effector_paths(
    obj, bone: str, frames: np.ndarray, actions: dict[str, str]
) -> dict[str, np.ndarray]:
    """World positions of ``bone``'s tail over ``frames`` with each named action playing,
    read through Blender's evaluation; the armature's action is put back."""
    import bpy

    from scripts.scenes import assign_action, world_tail

    scene = bpy.context.scene
    source = obj.animation_data.action
    out = {}
    try:
        for label, name in actions.items():
            assign_action(obj, bpy.data.actions[name])
            points = []
            for frame in frames:
                scene.frame_set(int(frame))
                points.append(world_tail(obj, bone))
            out[label] = np.array(points)
    finally:
        assign_action(obj, source)
    return out


def animator_action(obj) -> str:
    """The name of the animator's own keys: the untouched copy a solve keeps, or the action
    itself before any solve (the corrected action is not the kinematic input)."""
    action = obj.animation_data.action
    return (action.ikd.original or action).name


def still(
    path: Path,
    armatures: list,
    frame: int,
    view,
    props: list = (),
    size: tuple[int, int] = STILL_SIZE,
    focus: tuple[str, ...] = (),
) -> Path:
    """A Workbench render of ``frame``: each armature's kinematic pose as grey wireframe, its
    KD pose before the solve in orange and after it in blue; framed on the ``focus`` bones
    (all bones and objects when empty).

    ``armatures``: (object, {"kinematic": action, "KD before": action, "KD after": action})
    pairs (action names). Everything added for the render is removed again."""
    import bpy

    from scripts.panels import copy_rig, ortho_camera, world_corners
    from scripts.scenes import assign_action

    scene = bpy.context.scene
    added, hidden = [], []
    saved = (scene.render.engine, scene.camera, scene.frame_current, scene.world)
    try:
        points = []
        for obj, actions in armatures:
            for label, action in actions.items():
                arm, parts = copy_rig(obj, f".{label}", own_shapes=False)
                added += [arm, *parts]
                assign_action(arm, bpy.data.actions[action])
                arm.ikd.live_preview = False
                for part in parts:
                    part.color = COLOURS[label]
                    if label == "kinematic":
                        wire = part.modifiers.new("IKDWire", "WIREFRAME")
                        wire.thickness = 0.006 / max(part.matrix_world.to_scale())
            for child in [obj, *obj.children]:
                if not child.hide_render:
                    child.hide_render = True
                    hidden.append(child)
        scene.frame_set(frame)
        bpy.context.view_layer.update()
        for obj in added:
            if obj.type == "ARMATURE":
                for pb in obj.pose.bones:
                    if not focus or pb.name in focus:
                        points += [
                            np.array(obj.matrix_world @ pb.head),
                            np.array(obj.matrix_world @ pb.tail),
                        ]
            elif not focus:
                points += world_corners(obj)
        for prop in props:
            points += world_corners(prop)
        added.append(ortho_camera(scene, np.array(points), view, size, 1.15, "IKDStillCamera"))
        world = bpy.data.worlds.new("IKDStillWorld")
        world.color = (0.92, 0.92, 0.9)
        scene.world = world
        scene.render.engine = "BLENDER_WORKBENCH"
        shading = scene.display.shading
        shading.light, shading.color_type = "STUDIO", "OBJECT"
        scene.render.resolution_x, scene.render.resolution_y = size
        scene.render.resolution_percentage = 100
        scene.render.film_transparent = False
        scene.render.image_settings.file_format = "PNG"
        scene.render.image_settings.color_mode = "RGB"
        scene.render.image_settings.compression = 100
        scene.render.dither_intensity = 0.0
        scene.render.filepath = str(path)
        bpy.ops.render.render(write_still=True)
    finally:
        for obj in hidden:
            obj.hide_render = False
        for obj in reversed(added):
            data = obj.data
            bpy.data.objects.remove(obj)
            if isinstance(data, bpy.types.Camera):
                bpy.data.cameras.remove(data)
        engine, camera, current, world = saved
        if scene.world is not world:
            created = scene.world
            scene.world = world
            bpy.data.worlds.remove(created)
        scene.render.engine, scene.camera = engine, camera
        scene.frame_set(current)
    return path
