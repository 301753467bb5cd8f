"""Armature and action to the core's rig and kinematic trajectory, and back to frames.

Keys are read once in bulk and evaluated with the numpy model of Blender's F-curve evaluation,
so sampling every substep of every window costs a few array operations per channel. Curves the
model cannot represent (modifiers) fall back to ``FCurve.evaluate``.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ..ikd_addon import rotation_modes
from ..ikd_addon.errors import IKDError
from ..ikd_addon.fcurves import FCurveKeys, cropped, evaluate
from ..ikd_addon.rig import Rig
from ..ikd_addon.trajectory import PoseSamples
from . import channels
from .channels import Channel
from .fcurve_io import evaluate_channels, read_keys


def scene_fps(scene: bpy.types.Scene) -> float:
    return scene.render.fps / scene.render.fps_base


class ChannelCurve:
    """One channel: its keys (or constant value), and the live F-curve if there is one.

    ``keys`` None: Blender evaluates the curve (``use_blender``) and its keys are read only if
    asked for (a solve writes few channels; a long capture is then never read in full).
    ``span`` (frames) limits sampling to the keys around that range (``sampled_keys``); ``keys``
    stay complete for writing. ``keyed``: the F-curve has keys.
    """

    def __init__(self, channel: Channel, keys: FCurveKeys | None, fcurve: object | None,
                 use_blender: bool = False, span: tuple[float, float] | None = None,
                 default: float = 0.0) -> None:
        self.channel = channel
        self.fcurve = fcurve
        self.use_blender = use_blender or keys is None
        self.span = span
        self.default = default
        self._keys = keys
        self._sampled: FCurveKeys | None = None
        self.keyed = fcurve is not None and (keys is None or len(keys) > 0)

    @property
    def keys(self) -> FCurveKeys:
        if self._keys is None:
            self._keys = checked_keys(self.fcurve, self.channel, self.default)
        return self._keys

    @property
    def sampled_keys(self) -> FCurveKeys:
        if self._sampled is None:
            self._sampled = self.keys if self.span is None else cropped(self.keys, *self.span)
        return self._sampled

    def evaluate(self, frames: np.ndarray) -> np.ndarray:
        if self.use_blender and self.fcurve is not None:
            flat = frames.ravel()
            ev = self.fcurve.evaluate
            return np.fromiter((ev(float(f)) for f in flat), float, len(flat)).reshape(
                frames.shape)
        return evaluate(self.sampled_keys, frames)


def checked_keys(fcurve, channel: Channel, default: float) -> FCurveKeys:
    """The curve's keys, refused with a clear message if any is NaN or infinite."""
    keys = read_keys(fcurve, default)
    if not (np.all(np.isfinite(keys.co)) and np.all(np.isfinite(keys.handle_left))
            and np.all(np.isfinite(keys.handle_right))):
        raise IKDError(f"Keys of '{channel.bone}' ({channel.prop}) contain NaN or infinite values")
    return keys


@dataclass
class BoneCurves:
    name: str
    mode: str
    rotation: list[ChannelCurve]
    location: list[ChannelCurve]

    @property
    def keyed(self) -> bool:
        return any(c.keyed for c in self.rotation)


class ActionTrajectory:
    """The kinematic trajectory an action gives an armature, as Blender evaluates it."""

    def __init__(self, bones: list[BoneCurves], fps: float,
                 span: tuple[float, float] | None = None) -> None:
        self.bones = bones
        self.fps = fps
        self.span = span

    @property
    def bone_count(self) -> int:
        return len(self.bones)

    @property
    def thread_safe(self) -> bool:
        """Sampling runs in numpy only (no curve is evaluated through Blender's API)."""
        return not any(c.use_blender and c.fcurve is not None
                       for bone in self.bones for c in (*bone.rotation, *bone.location))

    def sample(self, times: np.ndarray) -> PoseSamples:
        """Keyed local poses at ``times`` (seconds): all channels in one model evaluation."""
        frames = np.asarray(times, float) * self.fps
        bones = self.bones
        curves = [c for bone in bones for c in (*bone.rotation, *bone.location)]
        values = evaluate_channels(curves, frames)  # [channels, *frames.shape], bone by bone
        values = np.moveaxis(values, 0, -1)
        rot = np.empty((*frames.shape, len(bones), 4))
        loc = np.empty((*frames.shape, len(bones), 3))
        # Bones of one rotation mode are converted together (the conversion is per element).
        modes: dict[str, tuple[list[int], list[int], list[int]]] = {}
        row = 0
        for b, bone in enumerate(bones):
            idx, rot_rows, loc_rows = modes.setdefault(bone.mode, ([], [], []))
            idx.append(b)
            rot_rows.extend(range(row, row + len(bone.rotation)))
            row += len(bone.rotation)
            loc_rows.extend(range(row, row + len(bone.location)))
            row += len(bone.location)
        for mode, (idx, rot_rows, loc_rows) in modes.items():
            chans = values[..., rot_rows].reshape(*frames.shape, len(idx), -1)
            q = rotation_modes.channels_to_quaternion(mode, chans)
            t = values[..., loc_rows].reshape(*frames.shape, len(idx), 3)
            # Runs of consecutive bones go in as slices (a list index on this axis is slow).
            run = 0
            for i in range(1, len(idx) + 1):
                if i == len(idx) or idx[i] != idx[i - 1] + 1:
                    rot[..., idx[run] : idx[i - 1] + 1, :] = q[..., run:i, :]
                    loc[..., idx[run] : idx[i - 1] + 1, :] = t[..., run:i, :]
                    run = i
        return PoseSamples(rot, loc)

    def channel_values(self, bone: int, frames: np.ndarray) -> np.ndarray:
        """Rotation channel values ``[..., n]`` of one bone at ``frames``."""
        return self.rotation_values([bone], frames)[0]

    def rotation_values(self, bones: list[int], frames: np.ndarray) -> list[np.ndarray]:
        """Rotation channel values ``[..., n]`` of several bones, in one evaluation."""
        curves = [c for b in bones for c in self.bones[b].rotation]
        values = np.moveaxis(evaluate_channels(curves, np.asarray(frames, float)), 0, -1)
        out, start = [], 0
        for b in bones:
            n = len(self.bones[b].rotation)
            out.append(np.ascontiguousarray(values[..., start:start + n]))
            start += n
        return out

    def with_keys(self, replaced: dict[tuple[str, int], FCurveKeys | object]
                  ) -> ActionTrajectory:
        """The same trajectory with some rotation channels replaced, (data path, index) to
        new keys or to another F-curve (evaluated by Blender, keys read if asked for)."""
        bones = []
        for bone in self.bones:
            rotation = []
            for c in bone.rotation:
                new = replaced.get((c.channel.data_path, c.channel.index))
                if new is None:
                    rotation.append(c)
                elif isinstance(new, FCurveKeys):
                    rotation.append(ChannelCurve(c.channel, new, c.fcurve, span=self.span))
                else:
                    rotation.append(ChannelCurve(c.channel, None, new, True, self.span,
                                                 c.default))
            bones.append(BoneCurves(bone.name, bone.mode, rotation, bone.location))
        return ActionTrajectory(bones, self.fps, self.span)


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


def _curve(curves: dict, channel: Channel, default: float, use_blender: bool,
           span: tuple[float, float] | None) -> ChannelCurve:
    fcurve = curves.get((channel.data_path, channel.index))
    if fcurve is None or len(fcurve.keyframe_points) == 0:
        return ChannelCurve(channel, FCurveKeys.empty(default), None)
    if use_blender:  # Blender evaluates it: its keys are read only if asked for
        return ChannelCurve(channel, None, fcurve, True, span, default)
    return ChannelCurve(channel, checked_keys(fcurve, channel, default), fcurve,
                        len(fcurve.modifiers) > 0, span)


def read_trajectory(obj: bpy.types.Object, action: bpy.types.Action | None,
                    use_blender: bool = False, bones: set[str] | None = None,
                    span: tuple[float, float] | None = None) -> ActionTrajectory:
    """Kinematic trajectory of the bones of ``obj`` from ``action`` (bulk key reads).

    ``bones``: only these are read (the others hold their current pose, which is right for
    anything that does not depend on them); ``span`` (frames): sampling uses only the keys
    around it. ``use_blender``: every keyed channel is evaluated by Blender itself, and its
    keys are read only if asked for.
    """
    fps = scene_fps(bpy.context.scene)
    collection = channels.fcurve_collection(action, obj) if action is not None else None
    # One pass over the curves: looking each channel up with find() is linear per call.
    curves = {(fc.data_path, fc.array_index): fc for fc in collection or []}
    out = []
    for bone in ordered_bones(obj):
        pb = obj.pose.bones[bone.name]
        source = curves if bones is None or bone.name in bones else {}
        rot = [_curve(source, ch, channels.current_value(pb, ch), use_blender, span)
               for ch in channels.rotation_channels(pb)]
        loc = [_curve(source, ch, channels.current_value(pb, ch), use_blender, span)
               for ch in channels.location_channels(pb)]
        out.append(BoneCurves(bone.name, pb.rotation_mode, rot, loc))
    return ActionTrajectory(out, fps, span)


def influencing_bones(obj: bpy.types.Object, bones: list[str]) -> set[str]:
    """``bones``, every dynamic bone, and all their ancestors: the bones whose keys a solve
    for constraints on ``bones`` can depend on."""
    out: set[str] = set()
    wanted = [*bones, *(pb.name for pb in obj.pose.bones if pb.ikd.dynamic)]
    for name in wanted:
        bone = obj.data.bones.get(name)
        while bone is not None and bone.name not in out:
            out.add(bone.name)
            bone = bone.parent
    return out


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
