"""Writing IKD corrections into an action, and putting the animator's keys back.

The first solve keeps a copy of the untouched action (fake user, ``Action.ikd.original``);
every solve starts from it, so re-solving replaces the previous correction and ``ikd.clear``
restores the animator's keys bit for bit. Corrections are written as keys inside each bell's
support only: outside it the curves are the original ones, and the animator's own keys are
never moved or deleted.
"""

from __future__ import annotations

import json

import bpy

from ..ikd_addon.fcurves import FCurveKeys
from . import channels
from .checks import require_editable
from .fcurve_io import read_keys, write_keys
from .scene_data import ActionTrajectory, read_trajectory

ORIGINAL_SUFFIX = ".IKD_original"


def written_channels(action: bpy.types.Action) -> list[tuple[str, int, bool]]:
    return [tuple(x) for x in json.loads(action.ikd.written or "[]")]


def animator_trajectory(obj: bpy.types.Object, action: bpy.types.Action) -> ActionTrajectory:
    """The animator's motion: the action as it is now, with IKD's channels as they were.

    Edits made after a solve on other channels count; channels IKD wrote are read from the kept
    original (a channel IKD created held the constant its boundary keys carry).
    """
    trajectory = read_trajectory(obj, action)
    original = action.ikd.original
    if original is None:
        return trajectory
    replaced = {}
    for path, index, created in written_channels(action):
        source = None if created else channels.find_fcurve(original, obj, path, index)
        if source is not None:
            replaced[(path, index)] = read_keys(source)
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
                     new_keys: dict[tuple[str, int], FCurveKeys]) -> None:
    """Replace the previous correction with ``new_keys``; on any failure nothing changes."""
    require_editable(action)
    ensure_original(action)
    snapshot = _snapshot(action, obj)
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
        _restore_snapshot(action, obj, snapshot)
        raise


def _snapshot(action: bpy.types.Action, obj: bpy.types.Object) -> dict:
    curves = channels.fcurve_collection(action, obj)
    data = {}
    if curves is not None:
        for fc in curves:
            data[(fc.data_path, fc.array_index)] = read_keys(fc)
    return {"curves": data, "written": action.ikd.written}


def _restore_snapshot(action: bpy.types.Action, obj: bpy.types.Object, snapshot: dict) -> None:
    curves = channels.fcurve_collection(action, obj, create=True)
    for fc in list(curves):
        key = (fc.data_path, fc.array_index)
        if key not in snapshot["curves"]:
            curves.remove(fc)
    for (path, index), keys in snapshot["curves"].items():
        fc = curves.find(path, index=index) or curves.new(path, index=index)
        write_keys(fc, keys)
    action.ikd.written = snapshot["written"]
