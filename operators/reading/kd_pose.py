"""The KD pose of an armature's dynamic bones over frames: shared by bake and live preview,
so both show exactly the same numbers."""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ...ikd_addon.dynamics.simulation import KDSimulator
from ...ikd_addon.numerics import rotation_modes
from ..checks import limits
from ..checks.context import animated_action
from . import static_pose
from .kd_setup import longest_window, simulator
from .played import check_dynamic_bones, check_followers, check_not_editing, play_report, played
from .scene_data import ActionTrajectory, influencing_bones, read_trajectory


@dataclass
class KDFrames:
    """Rotation channel values per dynamic bone per frame, in each bone's rotation mode."""

    frames: np.ndarray
    bones: list[str]
    modes: list[str]
    values: list[np.ndarray]  # per bone [F, n]
    keyed: list[np.ndarray]  # per bone [n]: which rotation channels a key sets


def kd_trajectory(obj: bpy.types.Object, frames: np.ndarray) -> ActionTrajectory:
    """The kinematic input of ``frames``' windows as Blender plays it (keys and the rest)."""
    check_not_editing(obj)
    # The animator's static pose, not what IKD left; a previewed object shows the preview's
    # pose meanwhile (readers take the kept value, so only the pose shown is spared).
    static_pose.settle(obj, keep=True, restore=not obj.ikd.live_preview)
    report = play_report(obj)
    check_dynamic_bones(obj, report)
    check_followers(obj, influencing_bones(obj, []))
    trajectory = read_trajectory(obj, animated_action(obj))
    reach = longest_window(obj, trajectory.fps) * trajectory.fps
    result = played(
        obj, trajectory, float(np.min(frames)) - reach, float(np.max(frames)), report=report
    )
    result.refuse_scaled([pb.name for pb in obj.pose.bones if pb.ikd.dynamic], "Dynamic bone")
    return result.trajectory


def kd_frames(
    obj: bpy.types.Object,
    frames: np.ndarray,
    trajectory: ActionTrajectory | None = None,
    sim: KDSimulator | None = None,
    continuous: bool = True,
) -> KDFrames:
    """KD local rotations of the dynamic bones at ``frames`` as channel values (``sim``: a
    simulator of this rig and its settings made before, which the keys do not change).

    ``continuous`` (what a bake writes): each frame's values are the equivalent nearest the
    frame before (an Euler filter, a continuous quaternion sign), so keys a frame apart
    interpolate the short way. Otherwise (the preview, which computes frames one by one)
    each frame is nearest the animator's channels at that frame: the same rotation, but
    where they differ by a whole branch the triples do (compare poses, not triples)."""
    frames = np.asarray(frames, float)
    trajectory = trajectory or kd_trajectory(obj, frames)
    sim = sim or simulator(obj, trajectory)
    local = limits.local_rotations(obj, sim, trajectory, frames)
    dynamic = [int(b) for b in np.flatnonzero(sim.rig.dynamic)]
    modes = [trajectory.bones[b].mode for b in dynamic]
    references = trajectory.rotation_values(dynamic, frames)
    convert = (
        rotation_modes.continuous_bone_channels
        if continuous
        else rotation_modes.quaternions_to_bone_channels
    )
    values = convert(modes, local[:, dynamic], references)
    bones = [trajectory.bones[b].name for b in dynamic]
    keyed = [np.array([c.keyed for c in trajectory.bones[b].rotation]) for b in dynamic]
    return KDFrames(frames, bones, modes, values, keyed)
