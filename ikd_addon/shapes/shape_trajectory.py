"""The keyed trajectory of a mesh's dynamic shape keys, as Blender evaluates it.

Values come from the shape-key action's ``key_blocks["..."].value`` curves (the F-curve model,
or Blender's own ``FCurve.evaluate`` for a channel flagged so), the inertia bones' world motion
from samples of Blender's evaluated pose (one per frame, interpolated like
``trajectory.SampledTrajectory``), and keyed frequency and damping from their curves. The
Blender side (``operators/shape_io.py``) only reads; everything here is numpy.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..fcurves import FCurveKeys
from ..motion.action_trajectory import ChannelCurve, evaluate_channels
from ..motion.trajectory import SampledTrajectory
from .scalar_kd import ScalarSamples


class ShapeKeyTrajectory:
    """Keyed values of ``curves`` (one per dynamic shape key) and what drives them.

    ``inertia``: per channel the inertia bone's world head (``location [K, C, 3]``) and
    rotation (``rotation [K, C, 4]``), or None when no channel has one. ``settings``: per
    channel its frequency and damping curves, or None when none is keyed.
    """

    def __init__(
        self,
        curves: Sequence[ChannelCurve],
        fps: float,
        inertia: SampledTrajectory | None = None,
        settings: Sequence[Sequence[ChannelCurve]] | None = None,
    ) -> None:
        self.curves = list(curves)
        self.fps = float(fps)
        self.inertia = inertia
        self.settings = None if settings is None else [list(row) for row in settings]

    @property
    def channel_count(self) -> int:
        return len(self.curves)

    def sample(self, times: np.ndarray) -> ScalarSamples:
        frames = np.asarray(times, float) * self.fps
        value = np.moveaxis(evaluate_channels(self.curves, frames), 0, -1)
        head = rotation = dynamics = None
        if self.inertia is not None:
            motion = self.inertia.sample(np.asarray(times, float))
            head, rotation = motion.location, motion.rotation
        if self.settings is not None:
            flat = [c for row in self.settings for c in row]
            dynamics = np.moveaxis(evaluate_channels(flat, frames), 0, -1).reshape(
                *frames.shape, self.channel_count, 2
            )
        return ScalarSamples(value, head, rotation, dynamics)

    def values(self, frames: np.ndarray) -> np.ndarray:
        """Keyed values ``[..., C]`` at ``frames``."""
        return np.moveaxis(evaluate_channels(self.curves, np.asarray(frames, float)), 0, -1)

    def with_keys(self, replaced: dict[int, FCurveKeys | ChannelCurve]) -> ShapeKeyTrajectory:
        """The same trajectory with some channels' value curves replaced (channel index to new
        keys, or to another curve such as a kept original)."""
        curves = []
        for k, curve in enumerate(self.curves):
            new = replaced.get(k)
            if new is None:
                curves.append(curve)
            elif isinstance(new, ChannelCurve):
                curves.append(new)
            else:
                curves.append(
                    ChannelCurve(
                        curve.channel, new, curve.fcurve, has_modifiers=curve.has_modifiers
                    )
                )
        return ShapeKeyTrajectory(curves, self.fps, self.inertia, self.settings)


def inertia_motion(
    first_frame: float, fps: float, heads: np.ndarray, rotations: np.ndarray
) -> SampledTrajectory:
    """Per-frame samples ``heads [K, C, 3]`` and ``rotations [K, C, 4]`` (w, x, y, z) from
    ``first_frame`` on, interpolated between frames and held beyond the ends."""
    return SampledTrajectory(first_frame / fps, 1.0 / fps, rotations, heads)
