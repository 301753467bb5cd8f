"""The KD pose of an armature's dynamic bones over frames: shared by bake and live preview,
so both show exactly the same numbers."""

from __future__ import annotations

from dataclasses import dataclass, field

import bpy
import numpy as np

from ...ikd_addon.dynamics.simulation import KDSimulator
from ...ikd_addon.numerics import rotation_modes
from ..checks import limits
from ..checks.context import animated_action
from ..layer.deltas import LayerFrames, check_not_in_ik, layer_bones, static_of
from ..layer.deltas import compute as compute_layer
from . import static_pose
from .kd_setup import longest_window, simulator
from .played import check_followers, check_not_editing, play_report, played
from .scene_data import ActionTrajectory, influencing_bones, read_trajectory


@dataclass
class KDFrames:
    """Rotation channel values per dynamic bone per frame, in each bone's rotation mode."""

    frames: np.ndarray
    bones: list[str]
    modes: list[str]
    values: list[np.ndarray]  # per bone [F, n]
    keyed: list[np.ndarray]  # per bone [n]: which rotation channels a key sets
    # The dynamic bones shown through the IKD layer instead of their channels, and their
    # deltas (None: not computed, e.g. a subframe, which the layer's keys interpolate).
    layer_bones: list[str] = field(default_factory=list)
    layer: LayerFrames | None = None


def kd_trajectory(obj: bpy.types.Object, frames: np.ndarray) -> ActionTrajectory:
    """The kinematic input of ``frames``' windows as Blender plays it (keys and the rest)."""
    check_not_editing(obj)
    # The animator's static pose, not what IKD left; a previewed object shows the preview's
    # pose meanwhile (readers take the kept value, so only the pose shown is spared).
    static_pose.settle(obj, keep=True, restore=not obj.ikd.live_preview)
    report = play_report(obj)
    on_layer = layer_bones(obj, report)
    check_not_in_ik(obj, on_layer)
    check_followers(obj, influencing_bones(obj, []) - set(on_layer))
    trajectory = read_trajectory(obj, animated_action(obj))
    reach = longest_window(obj, trajectory.fps) * trajectory.fps
    result = played(
        obj, trajectory, float(np.min(frames)) - reach, float(np.max(frames)), report=report
    )
    return result.trajectory


def kd_frames(
    obj: bpy.types.Object,
    frames: np.ndarray,
    trajectory: ActionTrajectory | None = None,
    sim: KDSimulator | None = None,
    continuous: bool = True,
    with_layer: bool = True,
    every_chain: bool = False,
) -> KDFrames:
    """KD local rotations of the dynamic bones at ``frames`` as channel values, and the
    layer's deltas of the bones shown through it (``sim``: a simulator of this rig and its
    settings made before, which the keys do not change; ``with_layer`` False: the layer's
    bones are named but their deltas not computed; ``every_chain``: every chain through the
    layer, as the preview of a rig with constraints shows it).

    ``continuous`` (what a bake writes): each frame's values are the equivalent nearest the
    frame before (an Euler filter, a continuous quaternion sign), so keys a frame apart
    interpolate the short way. Otherwise (the preview, which computes frames one by one)
    each frame is nearest the animator's channels at that frame: the same rotation, but
    where they differ by a whole branch the triples do (compare poses, not triples)."""
    frames = np.asarray(frames, float)
    trajectory = trajectory or kd_trajectory(obj, frames)
    sim = sim or simulator(obj, trajectory)
    local, world = limits.kd_rotations(obj, sim, trajectory, frames)
    report = play_report(obj)
    names = sim.rig.names
    simulated = {names[int(b)] for b in np.flatnonzero(sim.rig.dynamic)}
    on_layer = layer_bones(obj, report, simulated, every_chain)
    layer = None
    if on_layer and with_layer:
        rows = [names.index(name) for name in on_layer]
        layer = compute_layer(obj, frames, on_layer, world[:, rows], report)
        layer.static = static_of(
            obj,
            on_layer,
            [[c.keyed for c in trajectory.bones[b].rotation] for b in rows],
            [rotation_modes.data_path(trajectory.bones[b].mode) for b in rows],
        )
    dynamic = [
        int(b) for b in np.flatnonzero(sim.rig.dynamic) if names[int(b)] not in set(on_layer)
    ]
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
    return KDFrames(frames, bones, modes, values, keyed, on_layer, layer)
