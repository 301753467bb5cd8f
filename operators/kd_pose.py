"""The KD pose of an armature's dynamic bones over frames: shared by bake and live preview,
so both show exactly the same numbers."""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ..ikd_addon import rotation_modes
from .scene_data import ActionTrajectory, read_trajectory
from .solving import animated_action, simulator


@dataclass
class KDFrames:
    """Rotation channel values per dynamic bone per frame, in each bone's rotation mode."""

    frames: np.ndarray
    bones: list[str]
    modes: list[str]
    values: list[np.ndarray]  # per bone [F, n]


def kd_frames(obj: bpy.types.Object, frames: np.ndarray,
              trajectory: ActionTrajectory | None = None) -> KDFrames:
    """KD local rotations of the dynamic bones at ``frames`` as channel values."""
    action = animated_action(obj)
    trajectory = trajectory or read_trajectory(obj, action)
    sim = simulator(obj, trajectory)
    frames = np.asarray(frames, float)
    pose = sim.evaluate(trajectory, frames / trajectory.fps)
    dynamic = [int(b) for b in np.flatnonzero(sim.rig.dynamic)]
    references = trajectory.rotation_values(dynamic, frames)
    values: list[np.ndarray] = [np.empty(0)] * len(dynamic)
    by_mode: dict[str, list[int]] = {}
    for k, b in enumerate(dynamic):
        by_mode.setdefault(trajectory.bones[b].mode, []).append(k)
    for mode, ks in by_mode.items():  # one conversion per rotation mode, not per bone
        rows = [dynamic[k] for k in ks]
        converted = rotation_modes.quaternion_to_channels(
            mode, pose.local_rotation[:, rows], np.stack([references[k] for k in ks], axis=1))
        for col, k in enumerate(ks):
            values[k] = np.ascontiguousarray(converted[:, col])
    bones = [trajectory.bones[b].name for b in dynamic]
    modes = [trajectory.bones[b].mode for b in dynamic]
    return KDFrames(frames, bones, modes, values)
