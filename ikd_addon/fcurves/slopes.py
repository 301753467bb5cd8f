"""Slopes of F-curves (d value / d frame) as the curves Blender evaluates have them."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import FCurveError
from .bezier import _bez_d1, _bez_d2, _bez_d3, _flat_segments, _segment_controls, _segment_u
from .codes import BEZIER, CONSTANT, LINEAR
from .easing import _eval_easing
from .evaluate import _extrapolation_slope
from .keys import FCurveKeys


def _bezier_slope(ctrl: np.ndarray, u: np.ndarray) -> np.ndarray:
    """dy/dx of Bezier segments at u; at a zero-length handle, the limit (next derivative)."""
    cx = ctrl[:, :, 0]
    cy = ctrl[:, :, 1]
    dx = _bez_d1(cx, u)
    dy = _bez_d1(cy, u)
    scale = np.maximum(np.abs(cx[:, 3] - cx[:, 0]), 1e-300)
    tiny = np.abs(dx) <= 1e-12 * scale
    if tiny.any():
        dx2 = _bez_d2(cx, u)
        dy2 = _bez_d2(cy, u)
        use2 = tiny & (np.abs(dx2) > 1e-12 * scale)
        dx = np.where(use2, dx2, dx)
        dy = np.where(use2, dy2, dy)
        use3 = tiny & ~use2
        if use3.any():
            dx = np.where(use3, _bez_d3(cx), dx)
            dy = np.where(use3, _bez_d3(cy), dy)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = dy / dx
    return np.where(np.isfinite(s), s, 0.0)


def slope(
    keys: FCurveKeys, frames: np.ndarray | Sequence[float] | float, side: str = "right"
) -> np.ndarray:
    """Derivative dvalue/dframe of the evaluated curve, one-sided at keys.

    ``side='right'`` is the slope just after each frame, ``'left'`` just before (they differ at
    keys with broken handles or changing interpolation). Continuous curve (no 1e-4 key snap).
    """
    if side not in ("left", "right"):
        raise FCurveError("side must be 'left' or 'right'")
    f_in = np.asarray(frames, dtype=np.float64)
    f = f_in.reshape(-1)
    n = len(keys)
    out = np.zeros(f.shape)
    if n == 0:
        return out.reshape(f_in.shape)
    x = keys.co[:, 0]
    if side == "right":
        before = f < x[0]
        after = f >= x[-1]
    else:
        before = f <= x[0]
        after = f > x[-1]
    out[before] = _extrapolation_slope(keys, 0)
    out[after] = _extrapolation_slope(keys, -1)
    inside = ~(before | after)
    if inside.any() and n > 1:
        fi = f[inside]
        search = "right" if side == "right" else "left"
        seg = np.clip(np.searchsorted(x, fi, side=search) - 1, 0, n - 2)
        out[inside] = _segment_slopes(keys, seg, fi)
    return out.reshape(f_in.shape)


def _segment_slopes(keys: FCurveKeys, seg: np.ndarray, f: np.ndarray) -> np.ndarray:
    out = np.zeros(f.shape)
    ipo = keys.interpolation[seg]
    x0 = keys.co[seg, 0]
    x1 = keys.co[seg + 1, 0]
    dur = x1 - x0
    const = (ipo == CONSTANT) | (dur == 0)
    lin = ~const & (ipo == LINEAR)
    out[lin] = (keys.co[seg[lin] + 1, 1] - keys.co[seg[lin], 1]) / dur[lin]
    bez = ~const & (ipo == BEZIER)
    if bez.any():
        sb = seg[bez]
        vals = np.zeros(sb.shape)
        curved = ~_flat_segments(keys, sb)
        if curved.any():
            ctrl = _segment_controls(keys, sb[curved])
            u, _ = _segment_u(ctrl[:, :, 0], f[bez][curved])
            vals[curved] = _bezier_slope(ctrl, u)
        out[bez] = vals
    ease = ~const & ~lin & ~bez
    if ease.any():
        se = seg[ease]
        fe = f[ease]
        h = 1e-5 * dur[ease]
        lo = np.maximum(fe - h, x0[ease])
        hi = np.minimum(fe + h, x1[ease])
        out[ease] = (_eval_easing(keys, se, hi) - _eval_easing(keys, se, lo)) / (hi - lo)
    return out
