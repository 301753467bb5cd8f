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

from ..ikd_addon.action_trajectory import ChannelCurve
from ..ikd_addon.fcurves import FCurveKeys
from . import channels
from .checks import require_editable
from .fcurve_io import read_keys, write_keys
from .scene_data import ActionTrajectory, live_curve, read_trajectory

ORIGINAL_SUFFIX = ".IKD_original"


def written_channels(action: bpy.types.Action) -> list[tuple[str, int, bool]]:
    return [tuple(x) for x in json.loads(action.ikd.written or "[]")]


def animator_trajectory(obj: bpy.types.Object, action: bpy.types.Action,
                        bones: set[str] | None = None,
                        span: tuple[float, float] | None = None) -> ActionTrajectory:
    """The animator's motion: the action as it is now, with IKD's channels as they were.

    Edits made after a solve on other channels count; channels IKD wrote come from the kept
    original (a channel IKD created held the constant its boundary keys carry). ``bones`` and
    ``span`` limit what is read and sampled (see ``read_trajectory``); Blender evaluates every
    curve, and the keys of only the channels a correction writes are read.
    """
    trajectory = read_trajectory(obj, action, use_blender=True, bones=bones, span=span)
    original = action.ikd.original
    if original is None:
        return trajectory
    by_path = {(c.channel.data_path, c.channel.index): c
               for bone in trajectory.bones for c in bone.rotation}
    replaced: dict[tuple[str, int], FCurveKeys | ChannelCurve] = {}
    for path, index, created in written_channels(action):
        source = None if created else channels.find_fcurve(original, obj, path, index)
        here = by_path.get((path, index))
        if source is not None and here is not None:
            replaced[(path, index)] = live_curve(source, here.channel, 0.0, span)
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
    require_editable(action)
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
                fcurve = channels.new_fcurve(curves, path, index, group)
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
