"""Keys of a bake written over part of a curve: one linear key per baked frame, and the
curve's own keys outside the baked range kept as they are (an in-place bake of frames 40-80
leaves the animator's keys before and after untouched)."""

from __future__ import annotations

import numpy as np

from ..fcurves import FCurveKeys, joined, key_range


def sample_keys(frames: np.ndarray, values: np.ndarray) -> FCurveKeys:
    """Linear keys at ``frames`` (handles a third of the way to the neighbours, FREE)."""
    return FCurveKeys.from_points(frames, values, interpolation="LINEAR")


def spliced_keys(kept: FCurveKeys | None, frames: np.ndarray, values: np.ndarray) -> FCurveKeys:
    """Baked ``values`` at ``frames`` (increasing) with the keys of ``kept`` that lie outside
    ``[frames[0], frames[-1]]``; the curve keeps ``kept``'s extrapolation when it has keys."""
    baked = sample_keys(frames, values)
    if kept is None or len(kept) == 0:
        return baked
    first, last = float(frames[0]), float(frames[-1])
    before = kept.frames < first - 1e-4
    after = kept.frames > last + 1e-4
    # Keys are sorted: those before the range are a prefix, those after it a suffix.
    n = len(kept)
    return joined(
        [key_range(kept, 0, int(before.sum())), baked, key_range(kept, n - int(after.sum()), n)]
    )
