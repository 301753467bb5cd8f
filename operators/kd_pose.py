"""The KD pose of an armature's dynamic bones over frames: shared by bake and live preview,
so both show exactly the same numbers."""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ..ikd_addon import rotation_modes
from . import limits
from .checks import animated_action
from .scene_data import ActionTrajectory, read_trajectory
from .solving import simulator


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
    local = limits.local_rotations(obj, sim, trajectory, frames)
    dynamic = [int(b) for b in np.flatnonzero(sim.rig.dynamic)]
    modes = [trajectory.bones[b].mode for b in dynamic]
    references = trajectory.rotation_values(dynamic, frames)
    values = rotation_modes.quaternions_to_bone_channels(
        modes, local[:, dynamic], references)
    bones = [trajectory.bones[b].name for b in dynamic]
    return KDFrames(frames, bones, modes, values)
