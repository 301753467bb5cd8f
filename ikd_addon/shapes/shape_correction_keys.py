"""The keys that make Blender play a corrected shape key.

For each shape key a SHAPE correction touches: the animator's ``value`` curve plus the sum of
its bells, written with ``fcurves.with_offset`` over each merged bell support. Outside the
supports the curve is exactly the original one; the animator's own keys are never moved or
deleted.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import FCurveError
from ..fcurves import FCurveKeys
from ..keys.correction_keys import merged_intervals, offset_span
from .shape_solver import ShapeCorrection
from .shape_trajectory import ShapeKeyTrajectory

_SLOPE_STEP = 1e-3  # frames


def corrected_shape_keys(
    trajectory: ShapeKeyTrajectory, correction: ShapeCorrection
) -> dict[tuple[str, int], FCurveKeys]:
    """New keys for every shape key the correction touches, keyed by (data path, index)."""
    fps = trajectory.fps
    out: dict[tuple[str, int], FCurveKeys] = {}
    for channel in sorted({term[0] for term in correction.terms}):
        bells = [
            (bell, amplitude)
            for c, bell, amplitude in correction.terms
            if c == channel and amplitude != 0.0
        ]
        if not bells:
            continue
        curve = trajectory.curves[channel]
        label = f"shape key '{curve.channel.bone}'"
        if curve.has_modifiers:
            raise FCurveError(
                f"The {label} has F-curve modifiers; IKD cannot correct it"
                " (apply or remove them)"
            )

        def offset(x: np.ndarray, bells: list = bells) -> np.ndarray:
            t = np.asarray(x, float) / fps
            return sum(amplitude * bell(t) for bell, amplitude in bells)

        def offset_slope(x: np.ndarray) -> np.ndarray:
            x = np.asarray(x, float)
            return (offset(x + _SLOPE_STEP) - offset(x - _SLOPE_STEP)) / (2.0 * _SLOPE_STEP)

        keys = curve.keys
        spans = merged_intervals([(b.support[0] * fps, b.support[1] * fps) for b, _ in bells])
        for start, end in spans:
            f0, f1 = math.floor(start), math.ceil(end)
            existing = set(np.round(keys.co[:, 0], 6)) if len(keys) else set()
            frames = np.array([f for f in range(f0 + 1, f1) if round(f, 6) not in existing], float)
            keys = offset_span(keys, f0, f1, offset, offset_slope, frames, label)
        out[(curve.channel.data_path, curve.channel.index)] = keys
    return out
