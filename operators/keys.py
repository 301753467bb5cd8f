"""Writing IKD corrections into an action, and putting the animator's keys back.

The first solve keeps a copy of the untouched action (fake user, ``Action.ikd.original``);
every solve starts from it, so re-solving replaces the previous correction and ``ikd.clear``
restores the animator's keys bit for bit. Corrections are written as keys inside each bell's
support only: outside it the curves are the original ones, and the animator's own keys are
never moved or deleted.
"""

from __future__ import annotations

import json
import math

import bpy
import numpy as np

from ..ikd_addon import rotation_modes
from ..ikd_addon.correction import Correction
from ..ikd_addon.errors import IKDError
from ..ikd_addon.fcurves import FCurveKeys, deciding_keys, joined, key_range, with_offset
from ..ikd_addon.rotations import quat_from_rotvec, quat_multiply
from . import channels
from .fcurve_io import read_keys, write_keys
from .scene_data import ActionTrajectory, read_trajectory

ORIGINAL_SUFFIX = ".IKD_original"
_SLOPE_STEP = 1e-3  # frames


def merged_intervals(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[list[float]] = []
    for start, end in sorted(intervals):
        if out and start <= out[-1][1]:
            out[-1][1] = max(out[-1][1], end)
        else:
            out.append([start, end])
    return [(a, b) for a, b in out]


def corrected_keys(trajectory: ActionTrajectory, correction: Correction
                   ) -> dict[tuple[str, int], FCurveKeys]:
    """New keys for every rotation channel the correction touches, keyed by (path, index)."""
    fps = trajectory.fps
    count = trajectory.bone_count
    out: dict[tuple[str, int], FCurveKeys] = {}
    for bone in correction.bones:
        curves = trajectory.bones[bone]
        mode = curves.mode

        memo: dict[bytes, np.ndarray] = {}

        def channel_values(frames: np.ndarray, b: int = bone, m: str = mode,
                           memo: dict = memo) -> np.ndarray:
            """Corrected minus original channel values; every channel of a bone asks for the
            same frames, so each set is computed once."""
            key = frames.tobytes()
            if key not in memo:
                original = trajectory.channel_values(b, frames)
                rv = correction.rotvec(frames / fps, count)[..., b, :]
                q = quat_multiply(rotation_modes.channels_to_quaternion(m, original),
                                  quat_from_rotvec(rv))
                memo[key] = rotation_modes.quaternion_to_channels(m, q, original) - original
            return memo[key]

        spans = merged_intervals([(a * fps, b * fps) for a, b in correction.bone_support(bone)])
        for i, curve in enumerate(curves.rotation):
            if curve.fcurve is not None and len(curve.fcurve.modifiers):
                raise IKDError(f"'{curves.name}' {curve.channel.prop}[{i}] has F-curve modifiers;"
                               " IKD cannot correct it (apply or remove the modifiers)")
            keys = curve.keys
            for start, end in spans:
                f0, f1 = math.floor(start), math.ceil(end)
                existing = set(np.round(keys.co[:, 0], 6)) if len(keys) else set()
                frames = np.array([f for f in range(f0 + 1, f1) if round(f, 6) not in existing],
                                  float)

                def offset(x: np.ndarray, k: int = i) -> np.ndarray:
                    return channel_values(np.asarray(x, float))[..., k]

                def offset_slope(x: np.ndarray, k: int = i) -> np.ndarray:
                    x = np.asarray(x, float)
                    return (channel_values(x + _SLOPE_STEP)[..., k]
                            - channel_values(x - _SLOPE_STEP)[..., k]) / (2 * _SLOPE_STEP)

                label = f"'{curves.name}' {curve.channel.prop}[{i}]"
                # Only the keys deciding [f0, f1] go through with_offset and are spliced
                # back: a long capture costs the span of the bell.
                first, stop = deciding_keys(keys, f0, f1)
                part = with_offset(key_range(keys, first, stop), f0, f1, offset, offset_slope,
                                   frames, label=label)
                keys = joined([key_range(keys, 0, first), part,
                               key_range(keys, stop, len(keys))])
            out[(curve.channel.data_path, curve.channel.index)] = keys
    return out


def written_channels(action: bpy.types.Action) -> list[tuple[str, int, bool]]:
    return [tuple(x) for x in json.loads(action.ikd.written or "[]")]


def animator_trajectory(obj: bpy.types.Object, action: bpy.types.Action,
                        bones: set[str] | None = None,
                        span: tuple[float, float] | None = None) -> ActionTrajectory:
    """The animator's motion: the action as it is now, with IKD's channels as they were.

    Edits made after a solve on other channels count; channels IKD wrote are read from the kept
    original. ``bones`` and ``span`` limit what is read and sampled (see
    ``read_trajectory``); Blender evaluates every curve, and reads the keys of only the
    channels a correction writes.
    """
    trajectory = read_trajectory(obj, action, use_blender=True, bones=bones, span=span)
    original = action.ikd.original
    if original is None:
        return trajectory
    # The channels IKD wrote come from the kept original, evaluated the same way (a channel
    # IKD created held the constant its boundary keys carry).
    replaced: dict[tuple[str, int], FCurveKeys | object] = {}
    for path, index, created in written_channels(action):
        source = None if created else channels.find_fcurve(original, obj, path, index)
        if source is not None:
            replaced[(path, index)] = source
            continue
        current = channels.find_fcurve(action, obj, path, index)
        points = current.keyframe_points if current is not None else []
        replaced[(path, index)] = FCurveKeys.empty(points[0].co[1] if len(points) else 0.0)
    return trajectory.with_keys(replaced)


def ensure_original(action: bpy.types.Action) -> bpy.types.Action:
    """The untouched copy of ``action``, made on the first solve."""
    original = action.ikd.original
    if original is None:
        original = action.copy()
        original.name = action.name + ORIGINAL_SUFFIX
        original.use_fake_user = True
        original.ikd.original = None
        original.ikd.written = "[]"
        action.ikd.original = original
    return original


def restore(action: bpy.types.Action, obj: bpy.types.Object) -> int:
    """Put the animator's keys back on every channel IKD wrote. Returns channels restored."""
    original = action.ikd.original
    if original is None:
        return 0
    curves = channels.fcurve_collection(action, obj)
    count = 0
    for path, index, created in written_channels(action):
        fcurve = curves.find(path, index=index) if curves is not None else None
        if fcurve is None:
            continue
        source = channels.find_fcurve(original, obj, path, index)
        if created or source is None:
            curves.remove(fcurve)
        else:
            write_keys(fcurve, read_keys(source))
        count += 1
    action.ikd.written = "[]"
    return count


def clear(action: bpy.types.Action, obj: bpy.types.Object) -> int:
    """Remove every IKD correction and the kept copy: the keys are the animator's again."""
    count = restore(action, obj)
    original = action.ikd.original
    if original is not None:
        action.ikd.original = None
        bpy.data.actions.remove(original)
    return count


def write_correction(action: bpy.types.Action, obj: bpy.types.Object,
                     new_keys: dict[tuple[str, int], FCurveKeys]) -> dict:
    """Replace the previous correction with ``new_keys``; on any failure nothing changes.
    Returns the channels as they were (for :func:`restore_snapshot`)."""
    if not channels.action_editable(action):
        raise IKDError(f"Action '{action.name}' is linked from a library and cannot be edited")
    ensure_original(action)
    saved = snapshot(action, obj, new_keys)
    try:
        restore(action, obj)
        curves = channels.fcurve_collection(action, obj, create=True)
        written = []
        for (path, index), keys in new_keys.items():
            fcurve = curves.find(path, index=index)
            created = fcurve is None
            if created:
                group = path.split('"')[1] if '"' in path else ""
                fcurve = curves.new(path, index=index, group_name=group)
            write_keys(fcurve, keys)
            written.append((path, index, created))
        action.ikd.written = json.dumps(written)
    except Exception:
        restore_snapshot(action, obj, saved)
        raise
    return saved


def snapshot(action: bpy.types.Action, obj: bpy.types.Object,
             new_keys: dict[tuple[str, int], FCurveKeys] | None = None) -> dict:
    """The keys of every channel a correction can touch: those IKD wrote before and those
    in ``new_keys`` (all channels when None), to put back with :func:`restore_snapshot`."""
    curves = channels.fcurve_collection(action, obj)
    data: dict[tuple[str, int], FCurveKeys | None] = {}
    if curves is not None:
        if new_keys is None:
            wanted = [(fc.data_path, fc.array_index) for fc in curves]
        else:
            wanted = list(dict.fromkeys([*new_keys,
                                         *((p, i) for p, i, _ in written_channels(action))]))
        for path, index in wanted:
            fc = curves.find(path, index=index)
            data[(path, index)] = read_keys(fc) if fc is not None else None
    return {"curves": data, "written": action.ikd.written, "all": new_keys is None}


def restore_snapshot(action: bpy.types.Action, obj: bpy.types.Object, saved: dict) -> None:
    """Put the channels of a :func:`snapshot` back exactly (curves it did not have removed)."""
    curves = channels.fcurve_collection(action, obj, create=True)
    if saved["all"]:
        for fc in list(curves):
            if (fc.data_path, fc.array_index) not in saved["curves"]:
                curves.remove(fc)
    for (path, index), keys in saved["curves"].items():
        fc = curves.find(path, index=index)
        if keys is None:
            if fc is not None:
                curves.remove(fc)
            continue
        fc = fc or curves.new(path, index=index)
        write_keys(fc, keys)
    action.ikd.written = saved["written"]
