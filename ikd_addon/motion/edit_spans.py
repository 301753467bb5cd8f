"""Which frames a key edit can change: the frames a live preview must compute again.

A curve's value between two keys depends on those two keys only (and past an end, on the end
keys), so an edit of keys ``i..j`` changes the curve from the key before ``i`` to the key after
``j``; a KD frame reads the keys of its window, so the KD changes from there to a window after.
"""

from __future__ import annotations

import numpy as np

# Past the first or last key a curve extrapolates: an edit there reaches the shot's end.
_FOREVER = 1e9


def changed_span(
    old_x: np.ndarray, old: np.ndarray, new_x: np.ndarray, new: np.ndarray
) -> tuple[float, float] | None:
    """Frames where a curve with keys at ``old_x`` (per-key data rows ``old``) may differ from
    the same curve with keys ``new_x``/``new``; None if the keys are identical."""
    if len(old_x) == len(new_x) and np.array_equal(old, new):
        return None
    if len(old_x) != len(new_x) or not np.array_equal(old_x, new_x):
        xs = np.concatenate([old_x, new_x])
        if not xs.size:
            return None
        low, high = _bounds(np.sort(np.unique(xs)), old_x, new_x)
        return low, high
    rows = np.flatnonzero(np.any(old != new, axis=1))
    first, last = int(rows[0]), int(rows[-1])
    low = float(old_x[first - 1]) if first > 0 else -_FOREVER
    high = float(old_x[last + 1]) if last + 1 < len(old_x) else _FOREVER
    return low, high


def _bounds(all_x: np.ndarray, old_x: np.ndarray, new_x: np.ndarray) -> tuple[float, float]:
    """Keys added, removed or moved: from the key before the first difference to the key
    after the last one, over both versions of the curve."""
    old_set, new_set = set(old_x.tolist()), set(new_x.tolist())
    differ = [x for x in all_x.tolist() if (x in old_set) != (x in new_set)]
    if not differ:
        return -_FOREVER, _FOREVER
    before = all_x[all_x < min(differ)]
    after = all_x[all_x > max(differ)]
    return (
        float(before[-1]) if before.size else -_FOREVER,
        float(after[0]) if after.size else _FOREVER,
    )


def frames_to_refill(
    spans: list[tuple[float, float]], window_frames: float, first: int, last: int
) -> np.ndarray:
    """Mask over frames ``first..last`` whose KD an edit changing ``spans`` can reach."""
    frames = np.arange(first, last + 1, dtype=float)
    mask = np.zeros(frames.size, dtype=bool)
    for low, high in spans:
        mask |= (frames > low - 1e-9) & (frames < high + window_frames + 1e-9)
    return mask
