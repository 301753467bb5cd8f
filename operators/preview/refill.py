"""A preview that keeps up with editing: after a key edit only the frames the edit can reach
are computed again, the visible one first and the rest in small chunks from a timer.

The keys of the previewed action are kept as they were when the cache was filled; an Action
update compares them with the keys now (``ikd_addon.edit_spans``) and marks the reached frames
dirty. A dirty frame is computed when it is shown, so a stale one never is.
"""

from __future__ import annotations

import bpy
import numpy as np

from ...ikd_addon.motion.edit_spans import changed_span, frames_to_refill
from ..curves import channels

_FLOATS = (
    ("co", 2),
    ("handle_left", 2),
    ("handle_right", 2),
    ("back", 1),
    ("amplitude", 1),
    ("period", 1),
)
_ENUMS = ("interpolation", "easing", "handle_left_type", "handle_right_type")

KeySnapshot = dict[tuple[str, int], tuple[np.ndarray, np.ndarray, str]]


def key_snapshot(obj: bpy.types.Object) -> KeySnapshot:
    """Every key of the armature's slot: frames, all key data as rows, and extrapolation."""
    out: KeySnapshot = {}
    action = obj.animation_data.action if obj.animation_data else None
    for fc in (channels.fcurve_collection(action, obj) or []) if action else []:
        points = fc.keyframe_points
        n = len(points)
        parts = []
        for name, width in _FLOATS:
            buf = np.empty(n * width, np.float32)
            points.foreach_get(name, buf)
            parts.append(buf.reshape(n, width))
        for name in _ENUMS:
            buf = np.empty(n, np.int32)
            points.foreach_get(name, buf)
            parts.append(buf.reshape(n, 1).astype(np.float32))
        rows = np.concatenate(parts, axis=1) if n else np.zeros((0, 13), np.float32)
        out[(fc.data_path, fc.array_index)] = (rows[:, 0].copy(), rows, fc.extrapolation)
    return out


def edited_frames(
    before: KeySnapshot, after: KeySnapshot, window_frames: float, first: int, last: int
) -> np.ndarray | None:
    """Mask of frames ``first..last`` an edit from ``before`` to ``after`` can change; None
    when curves were added or removed or an extrapolation changed (refill everything)."""
    if before.keys() != after.keys():
        return None
    spans = []
    for key, (old_x, old, old_ext) in before.items():
        new_x, new, new_ext = after[key]
        if old_ext != new_ext:
            return None
        span = changed_span(old_x, old, new_x, new)
        if span is not None:
            spans.append(span)
    return frames_to_refill(spans, window_frames, first, last)
