"""Parts of a curve: the keys that decide it on a frame range, slices, and joins.

Why: a long capture has thousands of keys per curve, but a solve samples and corrects a few
windows. Every segment (Bezier, linear or eased) depends on its two end keys only, so the
keys inside a range plus one on each side give the curve's values there bit for bit, and a
correction built on them can be spliced back into the whole curve.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .keys import KEY_ARRAYS, FCurveKeys


def key_range(
    keys: FCurveKeys, start: int, stop: int, extrapolation: str | None = None
) -> FCurveKeys:
    """Keys ``start:stop`` of a curve (views, not copies), with its extrapolation or the one
    given (``'CONSTANT'`` for a piece cut out of the middle: it has no ends of its own)."""
    pick = slice(start, stop)
    return FCurveKeys.unchecked(
        *(getattr(keys, name)[pick] for name in KEY_ARRAYS),
        extrapolation=extrapolation or keys.extrapolation,
        default_value=keys.default_value,
    )


def joined(parts: Sequence[FCurveKeys]) -> FCurveKeys:
    """Consecutive key ranges of one curve as one curve (the first part's extrapolation)."""
    arrays = [np.concatenate([getattr(p, name) for p in parts]) for name in KEY_ARRAYS]
    return FCurveKeys.unchecked(
        *arrays, extrapolation=parts[0].extrapolation, default_value=parts[0].default_value
    )


def deciding_keys(keys: FCurveKeys, first: float, last: float) -> tuple[int, int]:
    """Index range ``[start, stop)`` of the keys that decide a curve on ``[first, last]``
    (frames): those inside and one on each side. Where the range passes an end of the curve,
    the two end keys stay: linear extrapolation takes its slope from them."""
    n = len(keys)
    if n == 0:
        return 0, 0
    frames = keys.co[:, 0]
    lo = max(int(np.searchsorted(frames, first, side="right")) - 1, 0)
    hi = min(int(np.searchsorted(frames, last, side="left")), n - 1)
    if last > frames[-1]:
        lo = min(lo, max(n - 2, 0))
    if first < frames[0]:
        hi = max(hi, min(1, n - 1))
    return lo, max(hi, lo) + 1


def cropped(keys: FCurveKeys, first: float, last: float) -> FCurveKeys:
    """The curve reduced to the keys that decide it on ``[first, last]``."""
    if len(keys) < 3:
        return keys
    start, stop = deciding_keys(keys, first, last)
    return keys if (start, stop) == (0, len(keys)) else key_range(keys, start, stop)
