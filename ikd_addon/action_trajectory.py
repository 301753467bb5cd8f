"""The kinematic trajectory an action's F-curves give a rig, sampled as Blender evaluates them.

Keys are evaluated with the numpy model of Blender's F-curves (``fcurves.evaluate_many``), all
channels of a rig in one call, then converted to poses one rotation mode at a time. A channel the
model cannot represent (F-curve modifiers) carries its live curve, any object with Blender's
``evaluate(frame)``, and is evaluated through it. The Blender side (``operators/scene_data.py``)
only reads the keys; everything here is numpy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from . import rotation_modes
from .fcurves import FCurveKeys, evaluate, evaluate_many
from .trajectory import PoseSamples


class ChannelRef(Protocol):
    """Which animated scalar a curve drives (``operators.channels.Channel``)."""

    bone: str
    prop: str
    index: int

    @property
    def data_path(self) -> str: ...


@dataclass
class ChannelCurve:
    """One channel: its keys (or constant value), and the live curve if there is one.

    ``use_blender``: evaluate through ``fcurve.evaluate`` (modifiers, or to check the model
    against Blender). ``has_modifiers``: the curve has F-curve modifiers, so IKD cannot write a
    correction into its keys.
    """

    channel: ChannelRef
    keys: FCurveKeys
    fcurve: object | None
    use_blender: bool = False
    has_modifiers: bool = False

    def evaluate(self, frames: np.ndarray) -> np.ndarray:
        if self.use_blender and self.fcurve is not None:
            flat = frames.ravel()
            ev = self.fcurve.evaluate
            return np.fromiter((ev(float(f)) for f in flat), float, len(flat)).reshape(
                frames.shape)
        return evaluate(self.keys, frames)


def evaluate_channels(curves: Sequence[ChannelCurve], frames: np.ndarray) -> np.ndarray:
    """Values ``[len(curves), *frames.shape]`` of channels at ``frames``.

    Why: one ``evaluate_many`` call for every channel the model can evaluate (the bulk of the
    cost of sampling a trajectory); a channel flagged ``use_blender`` still goes through its own
    ``evaluate``, i.e. ``FCurve.evaluate``.
    """
    frames = np.asarray(frames, dtype=np.float64)
    blender = [i for i, c in enumerate(curves) if c.use_blender and c.fcurve is not None]
    if not blender:
        return evaluate_many([c.keys for c in curves], frames)
    out = np.empty((len(curves), *frames.shape))
    own = set(blender)
    model = [i for i in range(len(curves)) if i not in own]
    if model:
        out[model] = evaluate_many([curves[i].keys for i in model], frames)
    for i in blender:
        out[i] = curves[i].evaluate(frames)
    return out


@dataclass
class BoneCurves:
    """A bone's rotation channels (in its rotation mode) and location channels."""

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

    def with_keys(self, replaced: dict[tuple[str, int], FCurveKeys]) -> ActionTrajectory:
        """The same trajectory with some channels' keys replaced (data path, index) -> keys."""
        bones = []
        for bone in self.bones:
            rotation = []
            for c in bone.rotation:
                new = replaced.get((c.channel.data_path, c.channel.index))
                rotation.append(c if new is None else ChannelCurve(
                    c.channel, new, c.fcurve, has_modifiers=c.has_modifiers))
            bones.append(BoneCurves(bone.name, bone.mode, rotation, bone.location))
        return ActionTrajectory(bones, self.fps)
