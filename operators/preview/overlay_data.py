"""The numbers behind the viewport overlay: each constrained bone's tail over the scene range,
keyed, KD before the solve (the animator's keys) and KD after it (the current keys)."""

from __future__ import annotations

import bpy
import numpy as np

from ...ikd_addon.dynamics.simulation import KDSettings, KDSimulator
from ...ikd_addon.overlay_geometry import OverlayConstraint, OverlayGeometry, viewport_geometry
from ..checks.context import animated_action
from ..reading.kd_setup import simulator
from ..reading.scene_data import build_rig, read_trajectory


def overlay_constraints(obj: bpy.types.Object, scene: bpy.types.Scene) -> list[OverlayConstraint]:
    """The enabled constraints on existing bones; a LOCATION target is the target object's
    current world position or the stored location."""
    out = []
    active = obj.ikd.active_constraint_index
    for k, item in enumerate(obj.ikd.constraints):
        if not item.enabled or item.bone not in obj.pose.bones:
            continue
        target = None
        if item.kind == "LOCATION":
            if item.target is not None and item.target.name in scene.objects:
                target = tuple(item.target.matrix_world.translation)
            elif item.use_target_location:
                target = tuple(item.target_location)
        out.append(
            OverlayConstraint(
                item.bone, item.frame, item.width, item.width_after, target, k == active
            )
        )
    return out


def _tails(
    obj, action, names: list[str], frames: np.ndarray, kinematic: bool
) -> dict[str, np.ndarray]:
    trajectory = read_trajectory(obj, action)
    if kinematic:
        sim = KDSimulator(build_rig(obj, trajectory), KDSettings(0.0))
    else:
        sim = simulator(obj, trajectory)
    pose = sim.evaluate(trajectory, frames / trajectory.fps)
    index = [sim.rig.index(name) for name in names]
    world = sim.rig.to_world(pose.tail[:, index])
    return {name: world[:, k] for k, name in enumerate(names)}


def overlay_geometry(obj: bpy.types.Object, scene: bpy.types.Scene) -> OverlayGeometry:
    """The overlay of ``obj`` over the scene range (nothing to draw: empty layers)."""
    constraints = overlay_constraints(obj, scene)
    frames = np.arange(scene.frame_start, scene.frame_end + 1, dtype=float)
    if not constraints or obj.animation_data is None or obj.animation_data.action is None:
        return viewport_geometry(frames, {}, [])
    action = animated_action(obj)
    names = sorted({c.bone for c in constraints})
    original = action.ikd.original or action
    after = _tails(obj, action, names, frames, kinematic=False)
    tails = {
        "kinematic": _tails(obj, original, names, frames, kinematic=True),
        "before": (
            after if original is action else _tails(obj, original, names, frames, kinematic=False)
        ),
        "after": after,
    }
    return viewport_geometry(frames, tails, constraints)
