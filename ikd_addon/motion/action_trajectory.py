"""The kinematic trajectory an action's F-curves give a rig, sampled as Blender evaluates them.

Keys are evaluated with the numpy model of Blender's F-curves (``fcurves.evaluate_many``), all
channels of a rig in one call, then converted to poses one rotation mode at a time. A channel the
model cannot represent (F-curve modifiers) carries its live curve, any object with Blender's
``evaluate(frame)``, and is evaluated through it. The Blender side (``operators/scene_data.py``)
only reads the keys; everything here is numpy.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..fcurves import FCurveKeys, cropped, evaluate, evaluate_many
from ..numerics import rotation_modes
from .played import PlayedOffsets
from .trajectory import PoseSamples


class ChannelRef(Protocol):
    """Which animated scalar a curve drives (``operators.channels.Channel``)."""

    bone: str
    prop: str
    index: int

    @property
    def data_path(self) -> str: ...


class ChannelCurve:
    """One channel: its keys (or constant value), and the live curve if there is one.

    ``use_blender``: evaluate through ``fcurve.evaluate`` (modifiers, or to check the model
    against Blender). ``has_modifiers``: the curve has F-curve modifiers, so IKD cannot write a
    correction into its keys. ``keys`` None: Blender evaluates the curve and its keys are read
    by ``reader`` only if asked for (a solve writes few channels, so a long capture is never
    read in full). ``span`` (frames) limits model sampling to the keys deciding that range
    (``sampled_keys``); ``keys`` stay whole for writing. ``keyed``: the curve has keys.
    """

    def __init__(
        self,
        channel: ChannelRef | None,
        keys: FCurveKeys | None,
        fcurve: object | None,
        use_blender: bool = False,
        has_modifiers: bool = False,
        span: tuple[float, float] | None = None,
        reader: Callable[[], FCurveKeys] | None = None,
    ) -> None:
        if keys is None and reader is None:
            raise ValueError("a channel without keys needs a reader for them")
        self.channel = channel
        self.fcurve = fcurve
        self.use_blender = use_blender or keys is None
        self.has_modifiers = has_modifiers
        self.span = span
        self.reader = reader
        self._keys = keys
        self._sampled: FCurveKeys | None = None
        self.keyed = fcurve is not None and (keys is None or len(keys) > 0)

    @property
    def keys(self) -> FCurveKeys:
        if self._keys is None:
            self._keys = self.reader()
        return self._keys

    @property
    def sampled_keys(self) -> FCurveKeys:
        """The keys model sampling uses: those deciding ``span``, or all of them."""
        if self._sampled is None:
            self._sampled = self.keys if self.span is None else cropped(self.keys, *self.span)
        return self._sampled

    def evaluate(self, frames: np.ndarray) -> np.ndarray:
        if self.use_blender and self.fcurve is not None:
            flat = frames.ravel()
            ev = self.fcurve.evaluate
            return np.fromiter((ev(float(f)) for f in flat), float, len(flat)).reshape(frames.shape)
        return evaluate(self.sampled_keys, frames)


def evaluate_channels(curves: Sequence[ChannelCurve], frames: np.ndarray) -> np.ndarray:
    """Values ``[len(curves), *frames.shape]`` of channels at ``frames``.

    Why: one ``evaluate_many`` call for every channel the model can evaluate (the bulk of the
    cost of sampling a trajectory); a channel flagged ``use_blender`` still goes through its own
    ``evaluate``, i.e. ``FCurve.evaluate``.
    """
    frames = np.asarray(frames, dtype=np.float64)
    blender = [i for i, c in enumerate(curves) if c.use_blender and c.fcurve is not None]
    if not blender:
        return evaluate_many([c.sampled_keys for c in curves], frames)
    out = np.empty((len(curves), *frames.shape))
    own = set(blender)
    model = [i for i in range(len(curves)) if i not in own]
    if model:
        out[model] = evaluate_many([curves[i].sampled_keys for i in model], frames)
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
        return any(c.keyed for c in self.rotation)


class ActionTrajectory:
    """The kinematic trajectory an action gives an armature, as Blender evaluates it.

    ``offsets``: what Blender plays besides the keys (constraints, drivers, NLA...), composed
    onto the keyed local poses; corrections of the keys pass through them unchanged.
    """

    def __init__(
        self,
        bones: list[BoneCurves],
        fps: float,
        span: tuple[float, float] | None = None,
        offsets: PlayedOffsets | None = None,
        cycle: tuple[float, float] | None = None,
        *,
        dynamics: list[list[ChannelCurve]] | None = None,
    ) -> None:
        self.bones = bones
        self.fps = fps
        self.span = span  # frames: model sampling uses only the keys deciding it
        self.offsets = offsets
        # A loop (frames): times outside it are read from inside, so the window before the
        # first frame reaches into the end of the cycle.
        self.cycle = cycle
        # Per bone: frequency, damping ratio and gravity factor curves, when any is keyed.
        self.dynamics = dynamics

    def wrapped(self, frames: np.ndarray) -> np.ndarray:
        """``frames`` brought into the cycle ``[start, end)`` (unchanged without one)."""
        if self.cycle is None:
            return frames
        start, end = self.cycle
        return start + np.mod(frames - start, end - start)

    @property
    def bone_count(self) -> int:
        return len(self.bones)

    @property
    def thread_safe(self) -> bool:
        """Sampling runs in numpy only (no curve is evaluated through Blender's API)."""
        settings = [c for bone in self.dynamics or [] for c in bone]
        return not any(
            c.use_blender and c.fcurve is not None
            for c in (
                *(c for bone in self.bones for c in (*bone.rotation, *bone.location)),
                *settings,
            )
        )

    def sample(self, times: np.ndarray) -> PoseSamples:
        """Keyed local poses at ``times`` (seconds): all channels in one model evaluation."""
        frames = self.wrapped(np.asarray(times, float) * self.fps)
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
        dynamics = self.sample_dynamics(frames)
        if self.offsets is None:
            return PoseSamples(rot, loc, dynamics=dynamics)
        self.offsets.apply(frames / self.fps, rot, loc)
        placement = self.offsets.placement(frames / self.fps)
        if placement is None:
            return PoseSamples(rot, loc, dynamics=dynamics)
        return PoseSamples(rot, loc, *placement, dynamics=dynamics)

    def sample_dynamics(self, frames: np.ndarray) -> np.ndarray | None:
        """Keyed dynamics settings ``[..., B, 3]`` at ``frames`` (None when none is keyed)."""
        if self.dynamics is None:
            return None
        curves = [c for bone in self.dynamics for c in bone]
        values = np.moveaxis(evaluate_channels(curves, frames), 0, -1)
        return values.reshape(*frames.shape, len(self.dynamics), 3)

    def channel_values(self, bone: int, frames: np.ndarray) -> np.ndarray:
        """Rotation channel values ``[..., n]`` of one bone at ``frames``."""
        return self.rotation_values([bone], frames)[0]

    def rotation_values(self, bones: list[int], frames: np.ndarray) -> list[np.ndarray]:
        """Rotation channel values ``[..., n]`` of several bones, in one evaluation."""
        curves = [c for b in bones for c in self.bones[b].rotation]
        values = np.moveaxis(
            evaluate_channels(curves, self.wrapped(np.asarray(frames, float))), 0, -1
        )
        out, start = [], 0
        for b in bones:
            n = len(self.bones[b].rotation)
            out.append(np.ascontiguousarray(values[..., start : start + n]))
            start += n
        return out

    def with_keys(
        self, replaced: dict[tuple[str, int], FCurveKeys | ChannelCurve]
    ) -> ActionTrajectory:
        """The same trajectory with some rotation channels replaced, (data path, index) to
        new keys or to another curve (a ``ChannelCurve``, e.g. a kept original)."""
        bones = []
        for bone in self.bones:
            rotation = []
            for c in bone.rotation:
                new = replaced.get((c.channel.data_path, c.channel.index))
                if new is None:
                    rotation.append(c)
                elif isinstance(new, ChannelCurve):
                    rotation.append(new)
                else:
                    rotation.append(
                        ChannelCurve(
                            c.channel, new, c.fcurve, has_modifiers=c.has_modifiers, span=self.span
                        )
                    )
            bones.append(BoneCurves(bone.name, bone.mode, rotation, bone.location))
        return ActionTrajectory(
            bones, self.fps, self.span, self.offsets, self.cycle, dynamics=self.dynamics
        )

    def with_offsets(self, offsets: PlayedOffsets | None) -> ActionTrajectory:
        """The same keys with what Blender plays besides them (None: the keys alone)."""
        return ActionTrajectory(
            self.bones, self.fps, self.span, offsets, self.cycle, dynamics=self.dynamics
        )
