"""The keys that make Blender play a corrected trajectory.

For each rotation channel a correction touches: the animator's curve plus a smooth bump (the
corrected minus the original channel values, in the bone's rotation mode) over each bell's
support, written with ``fcurves.with_offset``. Outside the supports the curve is exactly the
original one, and the animator's own keys are never moved or deleted.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import FCurveError
from ..fcurves import FCurveKeys, deciding_keys, joined, key_range, with_offset
from ..motion.action_trajectory import ActionTrajectory
from ..numerics import rotation_modes
from ..numerics.rotations import quat_from_rotvec, quat_multiply
from ..solver.correction import Correction

_SLOPE_STEP = 1e-3  # frames


def merged_intervals(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Sorted intervals with overlapping ones merged: overlapping bells are one written span."""
    out: list[list[float]] = []
    for start, end in sorted(intervals):
        if out and start <= out[-1][1]:
            out[-1][1] = max(out[-1][1], end)
        else:
            out.append([start, end])
    return [(a, b) for a, b in out]


def corrected_keys(
    trajectory: ActionTrajectory, correction: Correction
) -> dict[tuple[str, int], FCurveKeys]:
    """New keys for every rotation channel the correction touches, keyed by (path, index)."""
    fps = trajectory.fps
    count = trajectory.bone_count
    out: dict[tuple[str, int], FCurveKeys] = {}
    for bone in correction.bones:
        curves = trajectory.bones[bone]
        mode = curves.mode

        memo: dict[bytes, np.ndarray] = {}

        def channel_values(
            frames: np.ndarray, b: int = bone, m: str = mode, memo: dict = memo
        ) -> np.ndarray:
            """Corrected minus original channel values; every channel of a bone asks for the
            same frames, so each set is computed once."""
            key = frames.tobytes()
            if key not in memo:
                original = trajectory.channel_values(b, frames)
                rv = correction.rotvec(frames / fps, count)[..., b, :]
                q = quat_multiply(
                    rotation_modes.channels_to_quaternion(m, original), quat_from_rotvec(rv)
                )
                memo[key] = rotation_modes.quaternion_to_channels(m, q, original) - original
            return memo[key]

        spans = merged_intervals([(a * fps, b * fps) for a, b in correction.bone_support(bone)])
        for i, curve in enumerate(curves.rotation):
            if curve.has_modifiers:
                raise FCurveError(
                    f"'{curves.name}' {curve.channel.prop}[{i}] has F-curve"
                    " modifiers; IKD cannot correct it (apply or remove them)"
                )
            keys = curve.keys
            for start, end in spans:
                f0, f1 = math.floor(start), math.ceil(end)
                existing = set(np.round(keys.co[:, 0], 6)) if len(keys) else set()
                frames = np.array(
                    [f for f in range(f0 + 1, f1) if round(f, 6) not in existing], float
                )

                def offset(x: np.ndarray, k: int = i) -> np.ndarray:
                    return channel_values(np.asarray(x, float))[..., k]

                def offset_slope(x: np.ndarray, k: int = i) -> np.ndarray:
                    x = np.asarray(x, float)
                    return (
                        channel_values(x + _SLOPE_STEP)[..., k]
                        - channel_values(x - _SLOPE_STEP)[..., k]
                    ) / (2 * _SLOPE_STEP)

                label = f"'{curves.name}' {curve.channel.prop}[{i}]"
                keys = offset_span(keys, f0, f1, offset, offset_slope, frames, label)
            out[(curve.channel.data_path, curve.channel.index)] = keys
    return out


def offset_span(
    keys: FCurveKeys, f0: float, f1: float, offset, offset_slope, frames: np.ndarray, label: str
) -> FCurveKeys:
    """``with_offset`` on the keys deciding [f0, f1] only, spliced back into the curve: a long
    capture costs the span of the bell. A span reaching an end of the curve goes through
    whole (the correction keeps the curve's extrapolation there); a piece cut out of the
    middle has no ends of its own, so it goes in without extrapolation."""
    start, stop = deciding_keys(keys, f0, f1)
    if start == 0 or stop == len(keys):
        return with_offset(keys, f0, f1, offset, offset_slope, frames, label=label)
    part = with_offset(
        key_range(keys, start, stop, "CONSTANT"), f0, f1, offset, offset_slope, frames, label=label
    )
    return joined([key_range(keys, 0, start), part, key_range(keys, stop, len(keys))])
