"""Move F-curve keyframes between Blender and the numpy model (``ikd_addon.fcurves``).

Why bulk access: ``foreach_get``/``foreach_set`` copy every key attribute of a curve in one call
(enum attributes move as their int codes), which is much faster than touching keys one by one.
``write_keys`` never calls ``fcurve.update()`` (nor sets anything with an RNA update after the
keys): that would recalculate auto handles and swap handles lying on the wrong side, so written
data would no longer read back bit for bit.
"""

from __future__ import annotations

import numpy as np

from ...ikd_addon.fcurves import HANDLE_TYPES, INTERPOLATIONS, FCurveKeys

_FLOAT2 = ("co", "handle_left", "handle_right")
_FLOAT1 = ("back", "amplitude", "period")
_ENUMS = ("interpolation", "easing", "handle_left_type", "handle_right_type", "type")


def read_keys(fcurve, default_value: float = 0.0) -> FCurveKeys:
    """The curve's keyframes as an ``FCurveKeys`` (values exactly as Blender stores them).

    ``default_value`` is what the model returns for a curve without keys (Blender then leaves
    the property at its static value). F-curve modifiers (Cycles, Noise...) are not read: the
    model evaluates the keys alone, so check ``fcurve.modifiers`` before relying on it.
    """
    kp = fcurve.keyframe_points
    n = len(kp)
    data: dict[str, np.ndarray] = {}
    for name in _FLOAT2:
        buf = np.empty(2 * n, dtype=np.float32)
        kp.foreach_get(name, buf)
        data[name] = buf.reshape(n, 2).astype(np.float64)
    for name in _FLOAT1:
        buf = np.empty(n, dtype=np.float32)
        kp.foreach_get(name, buf)
        data[name] = buf.astype(np.float64)
    for name in _ENUMS:
        buf = np.empty(n, dtype=np.int32)
        kp.foreach_get(name, buf)
        data[name] = buf.astype(np.int8)
    # Blender's own arrays are valid by construction: no copies, no checks.
    return FCurveKeys.unchecked(
        data["co"],
        data["handle_left"],
        data["handle_right"],
        data["interpolation"],
        data["easing"],
        data["back"],
        data["amplitude"],
        data["period"],
        data["handle_left_type"],
        data["handle_right_type"],
        data["type"],
        extrapolation=fcurve.extrapolation,
        default_value=default_value,
    )


def write_keys(fcurve, keys: FCurveKeys) -> None:
    """Replace the curve's keyframes with exactly ``keys`` (and set its extrapolation).

    Floats are rounded to float32 as Blender stores them; reading back gives identical data.
    Handles are not recalculated, so explicit (FREE/ALIGNED) handles stay where they are put.
    F-curve modifiers, drivers, selection and the curve's other settings are left alone.
    """
    # Assigning extrapolation runs an RNA update that recalculates every handle of the curve,
    # so it must come before the key data.
    if fcurve.extrapolation != keys.extrapolation:
        fcurve.extrapolation = keys.extrapolation
    kp = fcurve.keyframe_points
    n = len(keys)
    if len(kp) != n:
        kp.clear()
        if n:
            kp.add(n)
    if n:
        for name in _FLOAT2:
            kp.foreach_set(
                name, np.ascontiguousarray(getattr(keys, name), dtype=np.float32).ravel()
            )
        for name in _FLOAT1:
            kp.foreach_set(name, np.ascontiguousarray(getattr(keys, name), dtype=np.float32))
        for name in _ENUMS:
            kp.foreach_set(name, np.ascontiguousarray(getattr(keys, name), dtype=np.int32))


def write_samples(fcurve, frames: np.ndarray, values: np.ndarray) -> None:
    """Replace the curve's keys with linear keys at ``frames`` (a bake: one key per frame).

    Only what linear keys need is written (frames, values, interpolation and handles a third
    of the way to the neighbours, FREE), which is a third of the bulk calls of ``write_keys``.
    """
    frames = np.asarray(frames, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    n = len(frames)
    if fcurve.extrapolation != "CONSTANT":
        fcurve.extrapolation = "CONSTANT"
    kp = fcurve.keyframe_points
    if len(kp) != n:
        kp.clear()
        kp.add(n)
    gap = np.diff(frames) / 3.0
    left = np.stack((frames - np.concatenate(([gap[0] if n > 1 else 1.0], gap)), values), -1)
    right = np.stack((frames + np.concatenate((gap, [gap[-1] if n > 1 else 1.0])), values), -1)
    kp.foreach_set("co", np.stack((frames, values), -1).astype(np.float32).ravel())
    kp.foreach_set("handle_left", left.astype(np.float32).ravel())
    kp.foreach_set("handle_right", right.astype(np.float32).ravel())
    kp.foreach_set("interpolation", np.full(n, INTERPOLATIONS["LINEAR"], np.int32))
    free = np.full(n, HANDLE_TYPES["FREE"], np.int32)
    kp.foreach_set("handle_left_type", free)
    kp.foreach_set("handle_right_type", free)
