"""Armature and action to the core's rig and kinematic trajectory, and back to frames.

Keys are read once in bulk and evaluated with the numpy model of Blender's F-curve evaluation,
so sampling every substep of every window costs a few array operations per channel. Curves the
model cannot represent (modifiers) fall back to ``FCurve.evaluate``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import bpy
import numpy as np

from ..ikd_addon import rotation_modes
from ..ikd_addon.fcurves import FCurveKeys, evaluate
from ..ikd_addon.rig import Rig
from ..ikd_addon.trajectory import PoseSamples
from . import channels
from .channels import Channel
from .fcurve_io import read_keys


class IKDError(ValueError):
    """Bad input: the operator reports the message and changes nothing."""


def scene_fps(scene: bpy.types.Scene) -> float:
    return scene.render.fps / scene.render.fps_base


@dataclass
class ChannelCurve:
    """One channel: its keys (or constant value), and the live F-curve if there is one."""

    channel: Channel
    keys: FCurveKeys
    fcurve: object | None
    use_blender: bool = False

    def evaluate(self, frames: np.ndarray) -> np.ndarray:
        if self.use_blender and self.fcurve is not None:
            flat = frames.ravel()
            ev = self.fcurve.evaluate
            return np.fromiter((ev(float(f)) for f in flat), float, len(flat)).reshape(
                frames.shape)
        return evaluate(self.keys, frames)


@dataclass
class BoneCurves:
    name: str
    mode: str
    rotation: list[ChannelCurve]
    location: list[ChannelCurve]

    @property
    def keyed(self) -> bool:
        return any(c.fcurve is not None and len(c.keys) for c in self.rotation)


class ActionTrajectory:
    """The kinematic trajectory an action gives an armature, as Blender evaluates it."""

    def __init__(self, bones: list[BoneCurves], fps: float) -> None:
        self.bones = bones
        self.fps = fps

    @property
    def bone_count(self) -> int:
        return len(self.bones)

    def sample(self, times: np.ndarray) -> PoseSamples:
        frames = np.asarray(times, float) * self.fps
        rot = np.empty((*frames.shape, len(self.bones), 4))
        loc = np.empty((*frames.shape, len(self.bones), 3))
        for b, bone in enumerate(self.bones):
            values = np.stack([c.evaluate(frames) for c in bone.rotation], axis=-1)
            rot[..., b, :] = rotation_modes.channels_to_quaternion(bone.mode, values)
            loc[..., b, :] = np.stack([c.evaluate(frames) for c in bone.location], axis=-1)
        return PoseSamples(rot, loc)

    def channel_values(self, bone: int, frames: np.ndarray) -> np.ndarray:
        """Rotation channel values ``[..., n]`` of one bone at ``frames``."""
        return np.stack([c.evaluate(frames) for c in self.bones[bone].rotation], axis=-1)

    def with_keys(self, replaced: dict[tuple[str, int], FCurveKeys]) -> ActionTrajectory:
        """The same trajectory with some channels' keys replaced (data path, index) -> keys."""
        bones = []
        for bone in self.bones:
            rotation = [
                ChannelCurve(c.channel, replaced.get((c.channel.data_path, c.channel.index),
                                                     c.keys), c.fcurve)
                for c in bone.rotation
            ]
            bones.append(BoneCurves(bone.name, bone.mode, rotation, bone.location))
        return ActionTrajectory(bones, self.fps)


def ordered_bones(obj: bpy.types.Object) -> list[bpy.types.Bone]:
    """Armature bones, parents first."""
    out: list[bpy.types.Bone] = []

    def visit(bone: bpy.types.Bone) -> None:
        out.append(bone)
        for child in bone.children:
            visit(child)

    for bone in obj.data.bones:
        if bone.parent is None:
            visit(bone)
    return out


def _curve(action: bpy.types.Action | None, obj: bpy.types.Object, channel: Channel,
           default: float, use_blender: bool) -> ChannelCurve:
    fcurve = channels.find_fcurve(action, obj, channel.data_path, channel.index) if action else None
    if fcurve is None or len(fcurve.keyframe_points) == 0:
        return ChannelCurve(channel, FCurveKeys.empty(default), None)
    keys = read_keys(fcurve, default)
    if not (np.all(np.isfinite(keys.co)) and np.all(np.isfinite(keys.handle_left))
            and np.all(np.isfinite(keys.handle_right))):
        raise IKDError(f"Keys of '{channel.bone}' ({channel.prop}) contain NaN or infinite values")
    return ChannelCurve(channel, keys, fcurve, use_blender or len(fcurve.modifiers) > 0)


def read_trajectory(obj: bpy.types.Object, action: bpy.types.Action | None,
                    use_blender: bool = False) -> ActionTrajectory:
    """Kinematic trajectory of every bone of ``obj`` from ``action`` (bulk key reads)."""
    fps = scene_fps(bpy.context.scene)
    bones = []
    for bone in ordered_bones(obj):
        pb = obj.pose.bones[bone.name]
        rot = [_curve(action, obj, ch, channels.current_value(pb, ch), use_blender)
               for ch in channels.rotation_channels(pb)]
        loc = [_curve(action, obj, ch, channels.current_value(pb, ch), use_blender)
               for ch in channels.location_channels(pb)]
        bones.append(BoneCurves(bone.name, pb.rotation_mode, rot, loc))
    return ActionTrajectory(bones, fps)


def build_rig(obj: bpy.types.Object, trajectory: ActionTrajectory) -> Rig:
    """The core rig of an armature object: rest frames, dynamics settings, world placement."""
    bones = ordered_bones(obj)
    index = {b.name: i for i, b in enumerate(bones)}
    loc, rot, scale = obj.matrix_world.decompose()
    if max(scale) - min(scale) > 1e-4 * max(abs(max(scale)), 1e-12):
        raise IKDError(f"'{obj.name}' has non-uniform scale {tuple(round(s, 4) for s in scale)};"
                       " apply the scale first")
    if min(scale) <= 0.0:
        raise IKDError(f"'{obj.name}' has a zero or negative scale")
    pose = obj.pose.bones
    settings = [pose[b.name].ikd for b in bones]
    scene = bpy.context.scene
    gravity = np.array(scene.gravity) if scene.use_gravity else np.zeros(3)
    return Rig.from_rest_matrices(
        rod_length=[rod_length(b) for b in bones],
        names=[b.name for b in bones],
        parents=[index[b.parent.name] if b.parent else -1 for b in bones],
        rest_matrices=np.array([np.array(b.matrix_local) for b in bones]),
        length=[b.length for b in bones],
        dynamic=[s.dynamic for s in settings],
        keyed=[bc.keyed for bc in trajectory.bones],
        frequency=[s.frequency for s in settings],
        damping_ratio=[s.damping_ratio for s in settings],
        gravity_factor=[s.gravity_factor for s in settings],
        world_rotation=np.array(rot),
        world_translation=np.array(loc),
        world_scale=float(sum(scale) / 3.0),
        gravity=gravity,
    )


def rod_length(bone: bpy.types.Bone) -> float:
    """The swinging length of a bone: to its tail, or to its farthest child's head if longer."""
    head = bone.head_local
    reach = [(child.head_local - head).length for child in bone.children]
    return max([bone.length, *reach])


def window_seconds(obj: bpy.types.Object, fps: float) -> float:
    return obj.ikd.window / fps


def frame_to_time(frame: float, fps: float) -> float:
    return frame / fps


def check_finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise IKDError(f"{name} is not a finite number")
